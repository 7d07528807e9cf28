"""A generator of hostile swarm files: numbers, tags, structure, sizes and files.

Every case is a swarm file (or a special file) that the command line must refuse cleanly:
exit status 2 (bad input) or 1 (well-formed but infeasible), never a traceback, a hang or a
memory blow-up. :func:`swarm_cases` writes them into a directory and returns them; the
test ``tests/test_hostile_inputs.py`` runs every case through ``cm``, ``target`` and ``plan``.

Issue 18 lists what was seen with about 450 such files; the cases below cover each of its
causes, plus our own.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Case", "BASE", "NUMBER_FIELDS", "swarm_cases"]

# A valid base: a 3x2 with one dead unit, a custom unit type equal to mars_quad, a geofence
# and a mission, so that every numeric field of the schema is present once.
BASE = """\
name: hostile
unit_type: t
unit_types:
  t:
    mass: {mass}
    spacing: {spacing}
    arm_length: {arm_length}
    rotor_angles_deg: [{rotor_angle}, 135.0, 225.0, 315.0]
    rotor_spins: [1, -1, 1, -1]
    max_rotor_thrust: {max_rotor_thrust}
    yaw_torque_coeff: {yaw_torque_coeff}
    gravity: {gravity}
origin: [{origin}, 0.0, 0.0]
units:
  - {{id: u1, cell: [{cell}, 0], fault: unit}}
  - {{id: u2, cell: [1, 0], efficiency: [{efficiency}, 1.0, 1.0, 1.0]}}
  - {{id: u3, cell: [2, 0]}}
  - {{id: u4, cell: [0, 1]}}
  - {{id: u5, cell: [1, 1]}}
  - {{id: u6, cell: [2, 1]}}
planner: {{c1: {c1}, c2: {c2}, min_cm: {min_cm}}}
flight:
  altitude: {altitude}
  max_velocity: {max_velocity}
  max_acceleration: {max_acceleration}
  max_jerk: {max_jerk}
  clearance: {clearance}
  geofence: [[{geofence}, -5.0, 0.0], [5.0, 5.0, 3.0]]
mission:
  waypoints: [[{waypoint}, 0.5, 1.0]]
  speed: {speed}
  hover: {hover}
  faults: [{{t: {fault_time}, unit: u3, fault: [1]}}]
"""

NUMBER_FIELDS: dict[str, str] = {
    "mass": "0.925", "spacing": "0.53", "arm_length": "0.16975", "rotor_angle": "45.0",
    "max_rotor_thrust": "5.125", "yaw_torque_coeff": "0.1", "gravity": "9.8",
    "origin": "0.0", "cell": "0", "efficiency": "0.9", "c1": "2.0", "c2": "-0.1",
    "min_cm": "0.0", "altitude": "1.0", "max_velocity": "0.5", "max_acceleration": "1.0",
    "max_jerk": "2.0", "clearance": "0.05", "geofence": "-5.0", "waypoint": "0.5",
    "speed": "0.5", "hover": "1.0", "fault_time": "1.0",
}
"""The 23 numeric fields of :data:`BASE` and their valid values."""

# Out of range for every field (the cell is an integer field: floats there are refused too).
_BAD_NUMBERS: dict[str, str] = {
    "int-1e400": "1" + "0" * 400,
    "int-5000-digits": "7" * 5000,
    "float-tag-abc": "!!float abc",
    "int-tag-abc": "!!int abc",
    "int-tag-1.5": "!!int 1.5",
    "float-tag-empty": "!!float ''",
    "1e308": "1.0e308",
    "-1e308": "-1.0e308",
    "nan": ".nan",
    "inf": ".inf",
    "-inf": "-.inf",
    "bool": "true",
    "text": "'12'",
    "exponent-as-text": "1e3x",
    "null-list": "[]",
    "mapping": "{a: 1}",
}
# Fields whose range starts above zero: a tiny value is out of range there.
_POSITIVE = ("mass", "spacing", "arm_length", "max_rotor_thrust", "yaw_torque_coeff",
             "gravity", "altitude", "max_velocity", "max_acceleration", "max_jerk", "speed")
# Fields that may not be negative.
_NON_NEGATIVE = _POSITIVE + ("efficiency", "min_cm", "clearance", "hover", "fault_time")


@dataclass(frozen=True)
class Case:
    """One hostile input.

    Attributes
    ----------
    name : str
        ``category/what``.
    path : str
        The file to give the command line.
    exits : tuple of int
        The exit statuses allowed (2, or 1 for well-formed but infeasible input).
    """

    name: str
    path: str
    exits: tuple[int, ...] = (2,)


def base(**override: str) -> str:
    """:data:`BASE` with some numeric fields replaced by raw YAML text."""
    return BASE.format(**{**NUMBER_FIELDS, **override})


def _units(n: int, width: int = 10, fault: str = "unit", n_faulty: int = 1) -> str:
    rows = []
    for k in range(n):
        f = f", fault: {fault}" if k < n_faulty else ""
        rows.append(f"  - {{id: u{k}, cell: [{k % width}, {k // width}]{f}}}")
    return "unit_type: mars_quad\nunits:\n" + "\n".join(rows) + "\n"


def _number_cases() -> dict[str, str]:
    out = {}
    for field in NUMBER_FIELDS:
        for what, raw in _BAD_NUMBERS.items():
            out[f"numbers/{field}={what}"] = base(**{field: raw})
        if field in _POSITIVE:
            out[f"numbers/{field}=1e-300"] = base(**{field: "1.0e-300"})
            out[f"numbers/{field}=0"] = base(**{field: "0"})
        if field in _NON_NEGATIVE:
            out[f"numbers/{field}=-1"] = base(**{field: "-1"})
    out["numbers/cell=1e30"] = base(cell="1000000000000000000000000000000")
    out["numbers/cell=float"] = base(cell="1.0")
    out["numbers/cell=1001"] = base(cell="1001")
    out["numbers/origin=1e5"] = base(origin="1.0e5")
    out["numbers/hex-huge"] = base(mass="0x" + "f" * 300)
    out["numbers/sexagesimal-huge"] = base(altitude="1" + ":59" * 30)
    return out


def _tag_cases() -> dict[str, str]:
    return {
        "tags/binary": base().replace("name: hostile", "name: !!binary aGVsbG8="),
        "tags/set": base().replace("planner: {", "planner: !!set {"),
        "tags/omap": base().replace("origin: [", "origin: !!omap ["),
        "tags/python-object": base().replace("name: hostile",
                                             "name: !!python/object/apply:os.system [ls]"),
        "tags/custom": base().replace("unit_type: t", "unit_type: !mine t"),
        "tags/str-on-number": base(altitude="!!str 1.0"),
        "tags/timestamp-on-number": base(hover="!!timestamp 2001-12-14"),
        "tags/float-on-cell": base(cell="!!float 0"),
        "tags/bool-id": base().replace("id: u1,", "id: !!bool yes,"),
        "tags/int-id-huge": base().replace("id: u1,", "id: " + "9" * 5000 + ","),
    }


def _structure_cases() -> dict[str, str]:
    deep = 5000
    laughs = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    for k in range(1, 12):
        laughs.append(f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 10) + "]")
    merge = ["m0: &m0 {k0: 1, k1: 2}"]
    for k in range(1, 40):
        merge.append(f"m{k}: &m{k} {{<<: [*m{k - 1}, *m{k - 1}], z{k}: 1}}")
    return {
        "structure/flow-nested-5000": base().replace("name: hostile",
                                                     "name: " + "[" * deep + "]" * deep),
        "structure/block-nested-3000": "".join(f"{' ' * k}- \n" for k in range(0, 3000, 1)),
        "structure/mapping-nested-2000": "".join(f"{'  ' * k}k{k}:\n" for k in range(2000)),
        "structure/self-alias": base().replace("origin: [", "loop: &a [*a]\norigin: ["),
        "structure/self-alias-top": "&a [*a]\n",
        "structure/billion-laughs": "\n".join(laughs) + "\n" + base(),
        "structure/merge-chain": base().replace("planner: {c1", "\n".join(merge)
                                                + "\nplanner: {c1"),
        "structure/surrogate-name": base().replace("name: hostile", 'name: "\\ud800"'),
        "structure/surrogate-id": base().replace("id: u1,", 'id: "\\udfff",'),
        "structure/nul-byte": base().replace("name: hostile", 'name: "a\\0b"'),
        "structure/control-char": base().replace("name: hostile", "name: a\x07b"),
        "structure/long-name": base().replace("name: hostile", "name: " + "x" * 100_000),
        "structure/empty": "",
        "structure/only-comment": "# nothing\n",
        "structure/top-list": "- a\n- b\n",
        "structure/top-scalar": "hello\n",
        "structure/two-documents": base() + "---\n" + base(),
        "structure/undefined-alias": base().replace("units:\n", "units: *nothing\nx:\n"),
        "structure/merge-not-mapping": base().replace("planner: {c1", "planner: {<<: 5, c1"),
        "structure/key-is-list": base().replace("name: hostile", "[a, b]: hostile"),
        "structure/key-is-int": base().replace("name: hostile", "7: hostile"),
        "structure/duplicate-key": base().replace("name: hostile", "name: a\nname: b"),
        "structure/tab-indent": base().replace("  t:\n", "\tt:\n"),
        "structure/id-absolute-path": base().replace("id: u1,", "id: /abs/x,"),
        "structure/id-parent-path": base().replace("id: u1,", "id: ../../x,"),
        "structure/id-dot": base().replace("id: u1,", "id: ..,"),
        "structure/id-option": base().replace("id: u1,", "id: -rf,"),
        "structure/id-space": base().replace("id: u1,", "id: 'a b',"),
        "structure/id-long": base().replace("id: u1,", "id: " + "u" * 65 + ","),
        "structure/waypoint-outside-fence": base(waypoint="50.0"),
        "structure/fence-inverted": base(geofence="6.0"),
    }


def _size_cases() -> dict[str, str]:
    rotors = 3000
    angles = ", ".join(f"{360.0 * k / rotors:.4f}" for k in range(rotors))
    spins = ", ".join("1" if k % 2 else "-1" for k in range(rotors))
    big_type = base().replace(
        "rotor_angles_deg: [45.0, 135.0, 225.0, 315.0]", f"rotor_angles_deg: [{angles}]"
    ).replace("rotor_spins: [1, -1, 1, -1]", f"rotor_spins: [{spins}]")
    big_type = big_type.replace("efficiency: [0.9, 1.0, 1.0, 1.0]", "fault: none")
    thirteen = base().replace(
        "rotor_angles_deg: [45.0, 135.0, 225.0, 315.0]",
        "rotor_angles_deg: [" + ", ".join(f"{k * 27.0}" for k in range(13)) + "]",
    ).replace("rotor_spins: [1, -1, 1, -1]",
              "rotor_spins: [" + ", ".join("1" if k % 2 else "-1" for k in range(13)) + "]")
    far = _units(6, width=3) + "target: {cells: [[1000000, 0], [1000001, 0], [1000002, 0], " \
                               "[1000000, 1], [1000001, 1], [1000002, 1]]}\n"
    near_far = _units(6, width=3) + "target: {cells: [[30, 0], [31, 0], [32, 0], [30, 1], " \
                                    "[31, 1], [32, 1]]}\n"
    padded = base() + "# " + "x" * 300_000 + "\n"
    many_wp = base().replace("waypoints: [[0.5, 0.5, 1.0]]", "waypoints: ["
                             + ", ".join(["[0.5, 0.5, 1.0]"] * 101) + "]")
    many_faults = base().replace("faults: [{t: 1.0, unit: u3, fault: [1]}]", "faults: ["
                                 + ", ".join(["{t: 1.0, unit: u3, fault: [1]}"] * 101) + "]")
    return {
        "sizes/units-2000": _units(2000, width=50),
        "sizes/units-500": _units(500, width=25),
        "sizes/units-226": _units(226, width=15),
        "sizes/faulty-10": _units(20, n_faulty=10),
        "sizes/rotors-3000": big_type,
        "sizes/rotors-13": thirteen,
        "sizes/target-million-cells-away": far,
        "sizes/target-30-cells-away": near_far,
        "sizes/file-300KiB": padded,
        "sizes/waypoints-101": many_wp,
        "sizes/mission-faults-101": many_faults,
        "sizes/free-31-units": _units(31) + "target: free\n",
    }


def _infeasible_cases() -> dict[str, str]:
    """Well-formed files the planner must refuse with exit status 1."""
    return {
        "infeasible/all-dead": _units(4, width=2, n_faulty=4),
        "infeasible/too-weak-to-hover": base(max_rotor_thrust="0.01"),
        "infeasible/target-cannot-hover": _units(3, width=3, n_faulty=1)
        + "target: {cells: [[0, 0], [0, 1], [0, 2]]}\n",
    }


def swarm_cases(directory: str | os.PathLike) -> list[Case]:
    """Write every hostile swarm file into ``directory``; the cases, in a fixed order.

    Special files (a FIFO, /dev/zero, a directory, a dangling path, invalid UTF-8, binary
    garbage) are included as paths.
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    cases: list[Case] = []
    texts = {**_number_cases(), **_tag_cases(), **_structure_cases(), **_size_cases()}
    for k, (name, text) in enumerate(texts.items()):
        p = d / f"case{k:04d}.yaml"
        p.write_text(text, encoding="utf-8", errors="surrogatepass")
        cases.append(Case(name, str(p)))
    for k, (name, text) in enumerate(_infeasible_cases().items()):
        p = d / f"infeasible{k:02d}.yaml"
        p.write_text(text, encoding="utf-8")
        cases.append(Case(name, str(p), (1, 2)))
    fifo = d / "fifo.yaml"
    os.mkfifo(fifo)
    cases.append(Case("files/fifo", str(fifo)))
    cases.append(Case("files/dev-zero", "/dev/zero"))
    (d / "link.yaml").symlink_to("/dev/zero")
    cases.append(Case("files/symlink-to-dev-zero", str(d / "link.yaml")))
    (d / "adir.yaml").mkdir()
    cases.append(Case("files/directory", str(d / "adir.yaml")))
    cases.append(Case("files/missing", str(d / "missing.yaml")))
    (d / "latin1.yaml").write_bytes(base().replace("hostile", "h\xe9").encode("latin-1"))
    cases.append(Case("files/invalid-utf8", str(d / "latin1.yaml")))
    (d / "garbage.yaml").write_bytes(bytes(range(256)) * 64)
    cases.append(Case("files/binary-garbage", str(d / "garbage.yaml")))
    (d / "utf16.yaml").write_bytes(base().encode("utf-16"))
    cases.append(Case("files/utf16", str(d / "utf16.yaml")))
    return cases
