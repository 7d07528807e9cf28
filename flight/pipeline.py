"""One input, one set, one flight: what ``transformars fly`` runs (tests and benchmarks call it
directly).

* :func:`prepare` plans a swarm file, generates a plan (the defaults of ``transformars
  trajectories``) and dry-runs the set (:func:`trajectories.validate.validate`), or dry-runs
  a trajectory directory as it is on disk (every unit file must match the manifest's
  sha256); once each. The set and its SHA-256 are what flies; a failed dry run raises
  :class:`transformars.errors.VerificationError` naming the failed checks.
* :func:`open_flight` opens the transport of a backend with the SITL it needs.
* :func:`fly_prepared` flies exactly the prepared set with :func:`flight.driver.fly` (and the
  swarm file's mission), and closes everything, also on errors."""

from __future__ import annotations

import contextlib
import os
import tempfile
import time as _time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from flight.driver import GroundSet, fly
from flight.log import StateRecorder
from flight.mission import FaultSpec, Mission
from flight.params import DriverParams
from flight.report import FlightReport

__all__ = ["Prepared", "prepare", "fly_prepared", "open_flight", "fly_file",
           "swarm_from_plan", "swarm_from_manifest"]


@dataclass(frozen=True)
class Prepared:
    """Everything computed before a flight.

    Attributes
    ----------
    source : str
        The input: a swarm file, a PLAN.json or a trajectory directory.
    swarm : transformars.model.Swarm or None
        The swarm (loaded, or rebuilt from the plan or the manifest; None when the manifest's
        unit type is not a built-in one: the set flies, nothing is re-planned).
    plan_doc : dict or None
        The PLAN.json document (None for a directory).
    ground : flight.driver.GroundSet
        The validated set, its hash and the requested target.
    validation : trajectories.validate.ValidationReport
    timings : dict
        Wall seconds spent planning, generating and validating.
    """

    source: str
    swarm: Any
    plan_doc: dict | None
    ground: GroundSet
    validation: Any
    timings: dict

    @property
    def tset(self) -> Any:
        """The set that flies."""
        return self.ground.tset


def _fault(value: Any) -> Any:
    return value if isinstance(value, str) else tuple(int(r) for r in value)


def swarm_from_plan(doc: Mapping[str, Any]) -> Any:
    """The swarm a PLAN.json was made for (its ``target``: the plan's target cells)."""
    from transformars.model import FlightParams, PlannerParams, Swarm, Unit, UnitType

    ut = UnitType(**{k: (tuple(v) if isinstance(v, list) else v)
                     for k, v in doc["unit_type_params"].items()})
    units = tuple(Unit(str(u), tuple(e["cell"]), _fault(e["fault"]),
                       tuple(float(x) for x in e["efficiency"]), e.get("uri"))
                  for u, e in doc["units"].items())
    fl = dict(doc["flight"])
    if fl.get("geofence") is not None:
        fl["geofence"] = tuple(tuple(float(v) for v in p) for p in fl["geofence"])
    pl = doc.get("planner") or {}
    return Swarm(str(doc.get("swarm") or "plan"), ut, units, tuple(doc["origin"]),
                 tuple(tuple(c) for c in doc["target"].values()),
                 PlannerParams(pl.get("c1", 2.0), pl.get("c2", -0.1), pl.get("min_cm", 0.0)),
                 FlightParams(**fl))


def swarm_from_manifest(m: Mapping[str, Any]) -> Any:
    """The swarm a trajectory set was generated for, from its manifest (built-in unit types
    only; the declared rotor efficiencies below 1 are not in a manifest: faults only), or
    None for another unit type."""
    from transformars.model import (
        BUILTIN_UNIT_TYPES,
        FlightParams,
        PlannerParams,
        Swarm,
        Unit,
        effective_efficiency,
    )

    ut = BUILTIN_UNIT_TYPES.get(str(m.get("unit_type")))
    if ut is None:
        return None
    units = []
    for u, e in m["units"].items():
        f = _fault(e.get("fault", "none"))
        units.append(Unit(str(u), tuple(e["initial_cell"]), f,
                          effective_efficiency(f, None, ut.n_rotors)))
    lim = m["limits"]
    fence = m.get("geofence")
    fl = FlightParams(float(m["altitude"]), float(lim["max_velocity"]),
                      float(lim["max_acceleration"]), float(lim["max_jerk"]),
                      float(m["clearance"]),
                      None if fence is None else tuple(tuple(float(v) for v in p) for p in fence))
    return Swarm(Path(str(m.get("source", "trajectories"))).stem or "trajectories", ut,
                 tuple(units), tuple(float(v) for v in m["origin"]),
                 tuple(tuple(c) for c in m["target"].values()),
                 PlannerParams(min_cm=float(m.get("min_cm", 0.0))), fl)


def _refuse(source: str, report: Any) -> None:
    from transformars.errors import VerificationError

    fails = [f"{c.name}: {c.detail}" for c in report.checks if not c.ok] or ["(no check named)"]
    raise VerificationError(f"refusing to fly {source}: the trajectories failed validation: "
                            + "; ".join(fails))


def prepare(path: str, *, method: str = "transformars",
            memory_bytes: int | None = None) -> Prepared:
    """Plan (a swarm file), generate (a swarm file or a PLAN.json) and validate, once; or
    read and validate a trajectory directory as it is. Blocks.

    Parameters
    ----------
    path : str
        A swarm file (YAML), a PLAN.json or a directory of ``transformars trajectories``.
    method : str
        Planner method for a swarm file (``transformars`` or a baseline).
    memory_bytes : int or None
        Trajectory memory of the vehicles to validate the uploads against, bytes (default:
        the manifest's, 4096 as on a Crazyflie).

    Raises
    ------
    SwarmFileError
        For a bad swarm file, plan or directory.
    InfeasibleError
        When no plan exists.
    VerificationError
        When the trajectories fail the dry run (the message lists the failed checks).
    """
    from trajectories.generate import generate
    from trajectories.trajectory_set import directory_sha256, trajectory_set_sha256
    from trajectories.validate import validate, validate_directory

    timings: dict[str, float] = {}
    w = _time.perf_counter()
    if Path(path).is_dir():
        tset, report = validate_directory(path, memory_bytes=memory_bytes)
        timings["validate_s"] = _time.perf_counter() - w
        if not report.ok:
            _refuse(path, report)
        target = {u: tuple(c) for u, c in tset.manifest["target"].items()}
        swarm = swarm_from_manifest(tset.manifest)
        return Prepared(path, swarm, None, GroundSet(tset, directory_sha256(path), swarm,
                                                     target), report, timings)
    swarm, doc = _plan(path, method)
    timings["plan_s"] = _time.perf_counter() - w
    w = _time.perf_counter()
    tset = generate(doc, source=path)
    timings["generate_s"] = _time.perf_counter() - w
    w = _time.perf_counter()
    report = validate(tset, doc, memory_bytes=memory_bytes)
    timings["validate_s"] = _time.perf_counter() - w
    if not report.ok:
        _refuse(path, report)
    target = {u: tuple(c) for u, c in doc["target"].items()}
    ground = GroundSet(tset, trajectory_set_sha256(tset), swarm, target)
    return Prepared(path, swarm, doc, ground, report, timings)


def _plan(path: str, method: str) -> tuple[Any, dict]:
    """The swarm and the plan document of a swarm file (planned) or a PLAN.json."""
    from transformars.errors import SwarmFileError
    from transformars.plan_io import plan_document, read_plan
    from transformars.planner import plan_swarm
    from transformars.swarmfile import load_swarm

    if not Path(path).exists():
        raise SwarmFileError(os.fspath(path), None, "<file>", "no such file or directory")
    if Path(path).suffix.lower() == ".json":
        doc = read_plan(path)
        return swarm_from_plan(doc), doc
    swarm = load_swarm(path)
    return swarm, plan_document(swarm, plan_swarm(swarm, method=method))


def fly_prepared(
    prep: Prepared,
    *,
    mission: Mission | None = None,
    inject: Sequence[FaultSpec] = (),
    params: DriverParams | None = None,
    backend: str = "sim",
    sitl_args: Sequence[str] | None = None,
    on_progress: Callable[[str], None] | None = None,
    recorder: StateRecorder | None = None,
    on_connected: Callable[[Any], None] | None = None,
    **flight_options: Any,
) -> FlightReport:
    """Fly a prepared set (and a mission) on a backend; blocks until landed (or failed safe).

    Parameters
    ----------
    prep : Prepared
    mission : Mission or None
        Flown after the ground set's reconfiguration (None: land at once).
    inject : sequence of FaultSpec
        Faults the flight side injects at their mission times (``--inject``).
    params : DriverParams or None
    backend : str
        ``sim``, ``cflib`` or ``mavlink``; for ``cflib`` and ``mavlink`` a swarm whose units
        have no ``uri`` or loopback ones is flown against the SITL's CRTP or MAVLink endpoints
        started here; real addresses fly the vehicles (:mod:`flight.backends.embedded`).
    sitl_args : sequence of str or None
        Options of the embedded SITL. Default for ``sim``: ``--no-unit-states`` (the batch
        state only: half the messages to decode).
    on_progress : callable or None
        Receives the progress lines.
    recorder : StateRecorder or None
        Receives every measured state (for LOG.csv).
    on_connected : callable or None
        Called with the connected transport before the flight starts (tests use it).
    **flight_options
        ``speed``, ``lockstep``, ``seed``, ``connect``, ``zenoh_config``, ``no_sim``,
        ``endpoint_args``, ``vehicle_faults``, ``connect_timeout_s``, ``transport_options``:
        as :func:`open_flight`.

    Returns
    -------
    FlightReport
    """
    if sitl_args is None:
        sitl_args = ("--no-unit-states",) if backend == "sim" else ()
    if prep.swarm is None:
        from transformars.errors import UnsupportedError

        raise UnsupportedError(f"{prep.source}: the manifest's unit type is not a built-in "
                               "one; fly its PLAN.json or swarm file instead")
    with open_flight(prep.swarm, backend=backend, sitl_args=sitl_args,
                     **flight_options) as transport:
        if recorder is not None:
            transport.add_state_listener(recorder)
        if on_connected is not None:
            on_connected(transport)
        return fly(transport, prep.ground, mission=mission, params=params, inject=inject,
                   on_progress=on_progress)


@contextlib.contextmanager
def _swarm_file(swarm: Any) -> Iterator[Any]:
    """``swarm`` with a path the SITL can load (written to a temporary file for a swarm
    rebuilt from a plan or a manifest)."""
    if os.path.isfile(swarm.path):
        yield swarm
        return
    import yaml

    from transformars.swarmfile import swarm_to_dict

    with tempfile.TemporaryDirectory(prefix="transformars-") as d:
        path = os.path.join(d, f"{swarm.name}.yaml")
        with open(path, "w", encoding="utf-8") as fh:
            yaml.safe_dump(swarm_to_dict(swarm), fh, sort_keys=False)
        yield replace(swarm, path=path)


@contextlib.contextmanager
def open_flight(
    swarm: Any,
    *,
    backend: str = "sim",
    speed: float = 1.0,
    lockstep: bool = False,
    seed: int | None = None,
    connect: Sequence[str] = (),
    zenoh_config: str | None = None,
    sitl_args: Sequence[str] = (),
    no_sim: bool = False,
    endpoint_args: Sequence[str] = (),
    vehicle_faults: bool = False,
    connect_timeout_s: float = 30.0,
    transport_options: Mapping[str, Any] | None = None,
) -> Iterator[Any]:
    """The connected transport of ``backend`` for ``swarm``, with the SITL it needs started; on exit
    the transport is closed and the processes stopped, also on errors.

    For ``sim``, the Zenoh SITL as a child process on a free loopback port unless ``connect`` names
    a running one (``speed``: SITL s per wall s, ``lockstep``, ``seed`` and ``sitl_args`` are for
    it; ``zenoh_config`` a Zenoh configuration file); for ``cflib`` / ``mavlink`` the SITL and its
    endpoints (``endpoint_args``; ``vehicle_faults``: faults reported only as real vehicles do) when
    the addresses are simulated (``no_sim``: fly them as written). ``transport_options`` go to the
    backend's transport; ``connect_timeout_s`` bounds the connection, wall s.

    Raises
    ------
    UnsupportedError
        For a request the backend cannot fly (:func:`flight.backends.embedded.check_request`).
    LinkLostError
        When a unit does not answer (named).
    """
    from flight.backends import open_transport
    from flight.backends.embedded import check_request

    check_request(backend, lockstep=lockstep, connect=connect, no_sim=no_sim)
    with contextlib.ExitStack() as stack:
        options: dict[str, Any] = {}
        if backend != "sim":
            from flight.backends.embedded import start_embedded, wants_sitl
            from transformars.errors import UnsupportedError

            if not no_sim and wants_sitl(backend, swarm):
                swarm = stack.enter_context(_swarm_file(swarm))
                sitl = start_embedded(backend, swarm, speed=speed, seed=seed,
                                      sitl_args=sitl_args, endpoint_args=endpoint_args,
                                      vehicle_faults=vehicle_faults)
                stack.callback(sitl.stop)
                swarm = sitl.swarm
                options.update(sitl.options)
            elif float(speed) != 1.0:
                raise UnsupportedError(f"--speed applies to an embedded SITL; real vehicles "
                                       f"fly in real time (got {speed:g})")
        else:
            if not connect:
                from flight.backends.zenoh_sim import start_sitl

                swarm = stack.enter_context(_swarm_file(swarm))
                sitl = start_sitl(swarm.path, speed=speed, lockstep=lockstep, seed=seed,
                                  extra_args=sitl_args)
                stack.callback(sitl.stop)
                connect = (sitl.endpoint,)
                options["swarm_key"] = sitl.swarm_key
            options.update(connect=tuple(connect), config_file=zenoh_config, lockstep=lockstep)
        transport = open_transport(backend, swarm, **{**options, **(transport_options or {})})
        stack.callback(transport.close)
        transport.connect(timeout_s=connect_timeout_s)
        yield transport


def fly_file(path: str, *, mission: Mission | None = None, inject: Sequence[FaultSpec] = (),
             **kwargs: Any) -> tuple[Prepared, FlightReport]:
    """:func:`prepare` then :func:`fly_prepared`, as ``transformars fly``: the swarm file's
    mission with the ``inject`` faults (a hover mission for faults alone) unless ``mission``
    is given; keyword arguments as there."""
    from flight.mission import mission_from_swarm, with_injected

    prep = prepare(path)
    if mission is None and prep.swarm is not None:
        mission = with_injected(mission_from_swarm(prep.swarm), inject)
    return prep, fly_prepared(prep, mission=mission, inject=inject, **kwargs)
