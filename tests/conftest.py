"""Shared test helpers and fixtures: polling with a clock bound, free loopback ports, the
SITLs of each kind (Zenoh, Crazyflie/CRTP, MAVLink), a lock-step flight that several tests
read (:func:`rotor_fault_flight`), and the order in which the tests start.

Two tiers. The whole suite (``python -m pytest``) is the README's test command and CI's.
``python -m pytest -m "not integration"`` is the inner loop: the ``integration`` marker
(registered in pyproject.toml) is on every test that starts a process (a SITL server, its
protocol endpoints, a ``transformars`` subprocess). The marker is kept honest here: a test
without it that starts a child process fails, naming the marker. The ``lockstep`` marker is on
the tests whose flights run lock-step only. On a busy machine (pytest-xdist runs three workers
on two cores) the processes that must keep up with the wall clock (free-running SITLs,
Crazyflie and MAVLink endpoints and their flight sides) get the CPU first; a lock-step flight's
clock waits for it, so it only takes longer. Where priorities can be raised (root, as CI runs;
Linux), the other integration tests run at nice ``REALTIME_NICE`` (-5, relative to the test
process's own): their child processes, and the threads of the test process while the test
runs; lock-step tests and the rest stay at the test process's nice, level with whatever else
keeps the machine busy. Elsewhere the lock-step tests'
child processes run at nice ``LOCKSTEP_NICE`` (+5) instead. Either way only the order in which
processes get the CPU changes, never what a test checks.

Property tests (hypothesis) run the ``repeatable`` profile by default: derandomized (the same
examples on every run and machine, so a run's outcome and duration do not depend on a seed)
and without the example database or deadlines. ``--hypothesis-profile=explore`` draws fresh
random examples (and more of them) to look for new counterexamples.

No helper here decides pass or fail by the wall clock. :func:`poll_until` bounds a wait so that
a test that would hang fails instead; its bounds are hang guards (at least ten times the
nominal duration), never timing assertions. Timing figures live in ``bench/``.

Scheduling: the longest work starts first. With pytest-xdist's ``--dist loadgroup`` (and
``--no-loadscope-reorder``, pyproject.toml) the workers take the tests (an ``xdist_group``'s
all at once) in collection order, so :func:`pytest_collection_modifyitems` orders the blocks
(every test of one ``xdist_group``; the other tests of one module, kept together for their
module fixtures) longest first, by the wall seconds of their tests in
``schedule_weights.json`` (per test, measured once on the 2-core machine; tests under 1 s are
left out). The figures only order the tests: a stale one costs some wall time, never a
result.

The SITL fixtures are thin: each calls one launcher of ``sim_backend`` or ``flight`` (so that
the launchers can change behind them) and stops what it started when the test ends.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import pytest
from hypothesis import settings

T = TypeVar("T")

settings.register_profile("repeatable", derandomize=True, database=None, deadline=None,
                          print_blob=True)
settings.register_profile("explore", derandomize=False, deadline=None,
                          max_examples=500)
settings.load_profile("repeatable")

# ---------------------------------------------------------------- polling


def poll_until(cond: Callable[[], T], timeout_s: float = 10.0, what: str = "the condition",
               interval_s: float = 0.02) -> T:
    """Call ``cond()`` until it returns a true value, and return that value.

    Parameters
    ----------
    cond : callable
        No arguments; a true result ends the wait.
    timeout_s : float
        Hang guard, wall s: at least ten times the nominal wait, so that only a test that
        would otherwise hang fails (AssertionError naming ``what``).
    what : str
        What is waited for, for the failure message.
    interval_s : float
        Wall s between calls.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        got = cond()
        if got:
            return got
        if time.monotonic() >= deadline:
            raise AssertionError(f"hang guard: {what} did not happen within {timeout_s:g} s")
        time.sleep(interval_s)


# ---------------------------------------------------------------- ports


def free_tcp_port() -> int:
    """A loopback TCP port that was free a moment ago (for ``tcp/127.0.0.1:<port>``)."""
    from sim_backend.launch import free_tcp_port as free

    return free()


def free_udp_base(n: int) -> int:
    """A base port such that ``base - 1 .. base + n - 1`` are free loopback UDP ports (one
    per unit, and the broadcast port below them)."""
    from sim_backend.launch import free_udp_ports

    return free_udp_ports(n, broadcast=True)


@pytest.fixture
def tcp_port() -> int:
    """A free loopback TCP port."""
    return free_tcp_port()


# ---------------------------------------------------------------- SITLs of each kind


@contextlib.contextmanager
def zenoh_sitl(swarm_path: str, **options: Any) -> Iterator[Any]:
    """The SITL server (``python -m sim_backend``) on a free port, Zenoh on loopback; yields
    its :class:`sim_backend.launch.ChildProcess` handle (``endpoint``, ``swarm_key``, ``proc``).
    ``options`` go to :func:`flight.backends.zenoh_sim.start_sitl` (``speed``, ``lockstep``,
    ``seed``, ``extra_args``, ``exit_on_idle_s``)."""
    from flight.backends.zenoh_sim import start_sitl

    with start_sitl(swarm_path, **options) as sitl:
        yield sitl


@contextlib.contextmanager
def crtp_sitl(swarm: Any, **options: Any) -> Iterator[Any]:
    """A SITL process serving ``swarm`` as Crazyflies and a CRTP bridge in this process on
    free UDP ports; yields its :class:`sim_backend.crtp.launch.CrtpSitl` (``swarm`` with the
    bridge's ``udp://`` URIs, ``bridge``, ``sitl``). ``options`` go to
    :func:`sim_backend.crtp.launch.crtp_sitl` (``speed``, ``latency_s``, ``silent_units``,
    ``no_motor_log``, ...)."""
    from sim_backend.crtp.launch import crtp_sitl as start

    with start(swarm, **options) as env:
        yield env


@contextlib.contextmanager
def mavlink_sitl(swarm_path: str, n_units: int, **options: Any) -> Iterator[Any]:
    """A SITL process and its MAVLink endpoints process on free ports; yields the
    :func:`sim_backend.mavlink.launch.start_mavlink_sitl` handle (``endpoint``,
    ``base_port``). ``options`` go to that launcher (``fault_telemetry``, ``bridge_args``,
    ...)."""
    from sim_backend.mavlink.launch import start_mavlink_sitl

    with start_mavlink_sitl(swarm_path, n_units, **options) as sim:
        yield sim


# ---------------------------------------------------------------- flights shared by tests

ROTOR_FAULT_SWARM = Path(__file__).resolve().parents[1] / "swarm_configs" / \
    "mission_3x2_rotor_fault.yaml"
ROTOR_FAULT_FLIGHT = pytest.mark.xdist_group("rotor_fault_flight")
"""Mark of the tests reading :func:`rotor_fault_flight` (pytest-xdist: one worker flies it)."""


@dataclass(frozen=True)
class Flown:
    """A finished ``transformars fly`` process and the files it wrote."""

    proc: subprocess.CompletedProcess
    swarm: Path
    log: Path
    report: Path
    record: Path | None


@pytest.fixture(scope="session")
def rotor_fault_flight(tmp_path_factory: pytest.TempPathFactory) -> Flown:
    """``transformars fly swarm_configs/mission_3x2_rotor_fault.yaml --lockstep --quiet --log
    LOG.csv --report REPORT.json --record flight.mcap``, flown once for every test that only
    reads what it wrote (mark them :data:`ROTOR_FAULT_FLIGHT`). Lock-step with the default
    seed: the same flight as each output option alone would fly. ``record`` is None without
    the view extra's mcap (the recording's test is skipped then)."""
    import importlib.util

    d = tmp_path_factory.mktemp("rotor_fault_flight")
    log, report = d / "LOG.csv", d / "REPORT.json"
    record = d / "flight.mcap" if importlib.util.find_spec("mcap") is not None else None
    proc = subprocess.run(
        [sys.executable, "-m", "transformars.cli", "fly", str(ROTOR_FAULT_SWARM), "--lockstep",
         "--quiet", "--log", str(log), "--report", str(report),
         *(("--record", str(record)) if record is not None else ())],
        capture_output=True, text=True, timeout=300, cwd=d)  # hang guard: 5-15 s nominal
    return Flown(proc, ROTOR_FAULT_SWARM, log, report, record)


# ---------------------------------------------------------------- scheduling

_WEIGHTS = Path(__file__).with_name("schedule_weights.json")


def _group(item: pytest.Item) -> str | None:
    """The item's xdist_group name (as pytest-xdist joins several), or None."""
    names = sorted({str(m.args[0] if m.args else m.kwargs.get("name", "default"))
                    for m in item.iter_markers("xdist_group")})
    return "_".join(names) or None


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Longest indivisible work first: an xdist_group runs on one worker, so its length is the
    sum of its tests' wall seconds (``schedule_weights.json``); the other tests of a module
    spread over the workers, so that block's length is its longest test's. Blocks in
    decreasing length (ties: the larger sum first, then the collection order); the tests
    within a block keep their order."""
    weights = json.loads(_WEIGHTS.read_text())
    units: dict[str, list[int]] = {}
    for k, item in enumerate(items):
        group = _group(item)
        key = f"group {group}" if group else f"module {item.nodeid.split('::')[0]}"
        units.setdefault(key, []).append(k)

    def rank(key: str) -> tuple[float, float, int]:
        w = [weights.get(items[k].nodeid, 0.0) for k in units[key]]
        length = sum(w) if key.startswith("group ") else max(w)
        return (-length, -sum(w), units[key][0])

    order = sorted(units, key=rank)
    items[:] = [items[k] for key in order for k in units[key]]


# ---------------------------------------------------------------- target-search references

HEART = [(1, 3), (3, 3)] + [(i, 2) for i in range(5)] + [(1, 1), (2, 1), (3, 1), (2, 0)]
"""The 11-unit heart's cells (the paper's Fig. 5)."""


def rect(a: int, b: int) -> list[tuple[int, int]]:
    """The cells of an a x b rectangle, row by row."""
    return [(i, j) for j in range(b) for i in range(a)]


def brute(shape: list, patterns: list) -> float:
    """The best CM of ``shape`` over every placement of the fault ``patterns`` (rotor
    efficiency rows of a mars_quad), by enumeration: the reference the searches must reach."""
    from itertools import permutations

    import numpy as np

    from transformars.cm import controllability_margin
    from transformars.model import MARS_QUAD

    best = -np.inf
    for cells in permutations(range(len(shape)), len(patterns)):
        eff = np.ones((len(shape), 4))
        for f, c in enumerate(cells):
            eff[c] = patterns[f]
        best = max(best, controllability_margin(shape, eff, MARS_QUAD))
    return best


# ---------------------------------------------------------------- the integration marker

_current: dict[str, Any] = {"item": None}
LOCKSTEP_NICE = 5
REALTIME_NICE = -5
_TASKS = "/proc/self/task"


def _lower_priority() -> None:  # runs in the child, before exec
    os.nice(LOCKSTEP_NICE)


_BASE_NICE = os.getpriority(os.PRIO_PROCESS, 0)  # the test process's own nice value


def _raise_priority() -> None:  # runs in the child, before exec
    os.setpriority(os.PRIO_PROCESS, 0, _BASE_NICE + REALTIME_NICE)


def _can_raise_priority() -> bool:
    """True when this process may lower its nice value (and the threads' values are reachable,
    as on Linux)."""
    if not os.path.isdir(_TASKS):
        return False
    own = os.getpriority(os.PRIO_PROCESS, 0)
    try:
        os.setpriority(os.PRIO_PROCESS, 0, own - 1)
    except OSError:
        return False
    os.setpriority(os.PRIO_PROCESS, 0, own)
    return True


def _set_threads_nice(value: int) -> None:
    """Every thread of this process at nice ``value`` (Linux: a nice value is per thread, and
    threads started later inherit their starter's)."""
    for tid in os.listdir(_TASKS):
        try:
            os.setpriority(os.PRIO_PROCESS, int(tid), value)
        except (OSError, ValueError):
            pass  # a thread that ended meanwhile


def _is_realtime(item: pytest.Item | None) -> bool:
    return (item is not None and item.get_closest_marker("integration") is not None
            and item.get_closest_marker("lockstep") is None)


def _item_may_start_processes() -> bool:
    item = _current["item"]
    return item is None or item.get_closest_marker("integration") is not None


def pytest_sessionstart(session: pytest.Session) -> None:
    """Wrap ``subprocess.Popen`` so that a test outside ``integration`` cannot start a
    process unnoticed (fixtures run in the setup of the first test that uses them, so a
    module fixture that starts processes counts for that test)."""
    real_init = subprocess.Popen.__init__
    boost = _can_raise_priority()
    session.config._realtime_boost = boost  # type: ignore[attr-defined]

    def guarded_init(self: subprocess.Popen, args: Any, *a: Any, **kw: Any) -> None:
        if not _item_may_start_processes():
            item = _current["item"]
            raise pytest.fail.Exception(
                f"{item.nodeid} starts a process ({args!r}) but is not marked "
                "integration: add @pytest.mark.integration (tests/conftest.py)")
        item = _current["item"]
        if item is not None and "preexec_fn" not in kw:
            if boost and _is_realtime(item):
                kw["preexec_fn"] = _raise_priority
            elif not boost and item.get_closest_marker("lockstep") is not None:
                kw["preexec_fn"] = _lower_priority
        real_init(self, args, *a, **kw)

    subprocess.Popen.__init__ = guarded_init  # type: ignore[method-assign]
    session.config._real_popen_init = real_init  # type: ignore[attr-defined]


def pytest_sessionfinish(session: pytest.Session) -> None:
    real = getattr(session.config, "_real_popen_init", None)
    if real is not None:
        subprocess.Popen.__init__ = real  # type: ignore[method-assign]


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Any:
    _current["item"] = item
    boost = getattr(item.config, "_realtime_boost", False) and _is_realtime(item)
    if boost:
        _set_threads_nice(_BASE_NICE + REALTIME_NICE)
    try:
        return (yield)
    finally:
        _current["item"] = None
        if boost:
            _set_threads_nice(_BASE_NICE)
