"""Fail-safe behaviour of the flight side against the real SITL, each in its own process.

* the flight process is killed mid-flight: the units stop hearing its heartbeat, hold, and
  land by themselves;
* the SITL is killed mid-flight: the flight side reports the lost link (once its watchdog
  measured its timeout of silence) and exits non-zero;
* a fault is injected on a unit mid-flight: by default ``fly`` recovers from it (re-plans from
  where the swarm is and lands on the new targets); with ``--no-recover`` it reports it, holds,
  lands every unit, and the flight does not count as a success.

No assertion reads the wall clock: how soon the watchdog noticed is a figure
(``bench/failsafe_silence.py``); here it must have waited for its timeout and reported.

An observer watches the SITL over Zenoh with a bare subscriber (it sends no heartbeat, so it
cannot keep the units' link alive).
"""

from __future__ import annotations

import inspect
import json
import os
import signal
import subprocess
import sys
import threading

import pytest
from conftest import poll_until

from flight.backends.zenoh_sim import ZenohSimTransport, start_sitl, zenoh_config
from sim_backend import protocol as P

pytestmark = pytest.mark.integration  # every test here starts processes

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SWARM = os.path.join(ROOT, "swarm_configs", "3x2_fault_pos3.yaml")
LINK_TIMEOUT_S = inspect.signature(ZenohSimTransport).parameters["link_timeout_s"].default


class Observer:
    """Latest states and every event of a SITL, from a listen-only Zenoh session."""

    def __init__(self, endpoint: str, swarm: str) -> None:
        import zenoh

        self.lock = threading.Lock()
        self.states: dict[str, P.State] = {}
        self.events: list[P.Event] = []
        self.session = zenoh.open(zenoh_config(connect=[endpoint]))
        self.subs = [self.session.declare_subscriber(P.states_key(swarm), self._on),
                     self.session.declare_subscriber(P.events_key(swarm), self._on)]

    def _on(self, sample) -> None:
        try:
            msg = P.decode(sample.payload.to_bytes())
        except P.ProtocolError:
            return
        with self.lock:
            if isinstance(msg, P.StateBatch):
                self.states.update({s.unit: s for s in msg.states})
            elif isinstance(msg, P.Event):
                self.events.append(msg)

    def wait_for(self, pred, timeout_s: float, what: str) -> None:
        """Poll ``pred(self)`` under the lock (``timeout_s``: a hang guard)."""

        def holds() -> bool:
            with self.lock:
                return pred(self)

        try:
            poll_until(holds, timeout_s, what)
        except AssertionError as exc:
            raise AssertionError(f"{exc}; events so far: {self.kinds()}") from None

    def kinds(self) -> list[P.EventKind]:
        with self.lock:
            return [e.kind for e in self.events]

    def close(self) -> None:
        self.session.close()


def _undocked(obs: Observer) -> bool:
    return any(e.kind == P.EventKind.UNDOCK for e in obs.events)


def _fly_cmd(endpoint: str, *extra: str) -> list[str]:
    return [sys.executable, "-m", "transformars.cli", "fly", SWARM, "--connect", endpoint,
            "--quiet", *extra]


def test_killed_flight_process_leaves_the_units_to_land_by_themselves():
    with start_sitl(SWARM, speed=2.0, exit_on_idle_s=None) as sitl:
        obs = Observer(sitl.endpoint, sitl.swarm_key)
        fly = subprocess.Popen(_fly_cmd(sitl.endpoint), stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
        try:
            # mid-flight: the first group has left the structure
            obs.wait_for(_undocked, 90.0, "the first undock")
            with obs.lock:
                assert all(s.flags & P.StateFlags.AIRBORNE for s in obs.states.values())
            fly.send_signal(signal.SIGKILL)
            fly.wait(10)
            n_before = len(obs.events)
            obs.wait_for(lambda o: len(o.states) == 6 and all(
                not (s.flags & P.StateFlags.AIRBORNE) and s.mode in (P.Mode.LANDED, P.Mode.IDLE)
                for s in o.states.values()), 60.0, "every unit on the ground")
        finally:
            if fly.poll() is None:
                fly.kill()
            obs.close()
        after = obs.kinds()[n_before:]
        assert P.EventKind.LINK_LOSS in after and P.EventKind.FAILSAFE_LAND in after
        assert P.EventKind.CRASH not in after and P.EventKind.COLLISION not in after
        for s in obs.states.values():
            assert s.pos[2] < 0.05 and not (s.flags & P.StateFlags.CRASHED)


def test_killed_sitl_is_reported_as_a_lost_link_by_the_watchdog(tmp_path):
    report = tmp_path / "REPORT.json"
    with start_sitl(SWARM, speed=2.0, exit_on_idle_s=None) as sitl:
        obs = Observer(sitl.endpoint, sitl.swarm_key)
        fly = subprocess.Popen(_fly_cmd(sitl.endpoint, "--report", str(report)),
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            obs.wait_for(_undocked, 90.0, "the first undock")
            sitl.proc.send_signal(signal.SIGKILL)
            _, err = fly.communicate(timeout=60)
        finally:
            if fly.poll() is None:
                fly.kill()
            obs.close()
    assert fly.returncode == 1
    rep = json.loads(report.read_text())
    assert rep["ok"] is False and rep["outcome"] == "link_lost"
    lost = [e for e in rep["events"] if e["kind"] == "link_lost"]
    assert lost, rep["events"]
    # the watchdog waited for its timeout of silence (it did not take a slow state for a lost
    # link); how soon after that it noticed is bench/failsafe_silence.py's figure
    assert lost[0]["data"]["silence_s"] >= LINK_TIMEOUT_S
    assert "link" in err.lower()


# mission time of the SITL's fault: in the middle of the first step, while the first group
# is away, both for the plain flight (--no-recover: the ground plan, its take-off included)
# and for the recovery runner (take-off, then the reconfiguration for the file's dead unit:
# in lock-step its first step runs from mission t = 3.8 s to 17.1 s)
INJECT_T = 10.0


def _sitl_copy_failing(tmp_path, unit: str, t: float) -> str:
    """SWARM for the SITL only: the same swarm (same name, so the same key space) whose
    mission fails rotor 0 of ``unit`` at mission time ``t`` (the SITL plays it on its clock
    from the first take-off command; the flight side flies SWARM and knows nothing of it)."""
    import yaml

    from transformars.swarmfile import load_swarm

    with open(SWARM) as fh:
        doc = yaml.safe_load(fh)
    doc["name"] = load_swarm(SWARM).name
    doc["mission"] = {"hover": 0.0, "faults": [{"t": t, "unit": unit, "fault": [0]}]}
    path = tmp_path / "sitl_side.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return str(path)


@pytest.mark.lockstep
@pytest.mark.parametrize("recover", [True, False], ids=["recovers", "no-recover"])
def test_fault_injected_mid_flight_of_a_plain_flight(recover, tmp_path):
    """A swarm file without a mission, flown by ``fly``; the SITL fails a rotor of a unit of
    the big body while the first group is away, behind the flight side's back (the SITL's
    own scheduled fault: on the transport clock, so at the same SITL time whatever the load).
    By default ``fly`` recovers (re-plans from where the swarm is, flies it, lands on the new
    targets, exit 0); with ``--no-recover`` it stops safely (the fault reported, hold, every
    unit down, exit 1)."""
    from flight.pipeline import prepare

    prep = prepare(SWARM)
    step = prep.tset.manifest["steps"][0]
    # a healthy unit that stays in the big body during the first step
    victim = next(u.id for u in prep.swarm.units
                  if not u.faulty and u.id not in step["units"])
    assert step["t0"] < INJECT_T < step["t1"]  # the plain flight's first step
    report = tmp_path / "REPORT.json"
    extra = ["--lockstep", "--seed", "3", "--report", str(report)]
    if not recover:
        extra.append("--no-recover")
    sitl_swarm = _sitl_copy_failing(tmp_path, victim, INJECT_T)
    with start_sitl(sitl_swarm, lockstep=True, seed=3, exit_on_idle_s=None) as sitl:
        fly = subprocess.run(_fly_cmd(sitl.endpoint, *extra), capture_output=True, text=True,
                             timeout=240)
    err = fly.stderr
    assert "Traceback" not in err
    rep = json.loads(report.read_text())
    kinds = [e["kind"] for e in rep["events"]]
    fault = next(e for e in rep["events"] if e["kind"] == "fault")
    assert victim in fault["units"]
    # mid-step: the first group's undock came before the fault
    assert kinds.index("undock") < kinds.index("fault")
    assert "crash" not in kinds and "collision" not in kinds
    assert all(p[2] < 0.05 for p in rep["final"].values())
    if recover:
        assert fly.returncode == 0, err
        assert rep["ok"] is True and rep["outcome"] == "completed", rep["reason"]
        assert "failsafe" not in kinds
        (f,) = rep["faults"]
        assert f["unit"] == victim and f["fault"] == [0]
        assert f["mission_t"] == pytest.approx(INJECT_T, abs=1e-6)  # the SITL's clock
        assert f["decision"] == "recover" and f["resumed"] and f["steps"] >= 1
        # the faulty units were only ever carried by controllable bodies, and the swarm
        # landed on the targets of the re-plan
        assert rep["min_faulty_cm"] > 0 and f["measured_min_cm"] > 0
        assert rep["target_error"] <= 0.02
    else:
        assert fly.returncode == 1
        assert rep["ok"] is False and rep["outcome"] == "failsafe"
        # stopped safely: the fail-safe followed the fault
        assert kinds.index("failsafe") > kinds.index("fault")
        assert victim in rep["reason"] and "fault" in rep["reason"]


def test_unit_going_silent_mid_flight_makes_the_rest_fail_safe():
    from flight.pipeline import fly_prepared, prepare

    prep = prepare(SWARM)
    step = prep.tset.manifest["steps"][0]
    victim = next(u.id for u in prep.swarm.units
                  if not u.faulty and u.id not in step["units"])
    mid = 0.5 * (step["t0"] + step["t1"])

    def cut(transport) -> None:
        transport.silence_unit(victim, at_time=transport.time() + mid)

    rep = fly_prepared(prep, speed=2.0, seed=4, on_connected=cut)
    assert rep.ok is False and rep.outcome.value == "failsafe"
    lost = [e for e in rep.events if e.kind.value == "link_lost"]
    assert lost and lost[0].units == (victim,)
    assert lost[0].data["silence_s"] >= LINK_TIMEOUT_S  # silent for the watchdog's timeout
    kinds = [e.kind.value for e in rep.events]
    # (the SITL also announces the cut as a fault event, which may start the fail-safe first)
    assert "failsafe" in kinds
    assert "crash" not in kinds and "collision" not in kinds
    # every unit still heard is down; the silent one lands by itself (SITL heartbeat loss)
    assert all(p[2] < 0.05 for u, p in rep.final.items() if u != victim)


@pytest.mark.lockstep
def test_a_dropped_lockstep_tick_is_sent_again():
    """Ticks go best effort: one lost on the way must not stall a lock-step flight (the
    flight side re-sends the same tick while the SITL clock has not reached it)."""
    from flight.backends import open_transport
    from transformars.swarmfile import load_swarm

    swarm = load_swarm(SWARM)
    with start_sitl(SWARM, lockstep=True, seed=1) as sitl:
        tr = open_transport("sim", swarm, connect=(sitl.endpoint,), swarm_key=sitl.swarm_key,
                            lockstep=True, stall_timeout_s=10.0)
        try:
            tr.connect(timeout_s=30.0)
            put = tr._put
            ticks: list[float] = []

            def lossy(key, msg, **kw):
                if key == "tick":
                    ticks.append(msg.until)
                    if len(ticks) == 1:
                        return 0  # the first tick never reaches the SITL
                return put(key, msg, **kw)

            tr._put = lossy
            goal = tr.time() + 0.5
            tr.wait_until(goal)  # LinkLostError after 10 s if the tick were not repeated
            assert tr.time() >= goal - 1e-6
            assert len(ticks) >= 2 and ticks[1] == ticks[0]
        finally:
            tr.close()


@pytest.mark.lockstep
def test_in_lockstep_a_silenced_unit_is_reported_on_the_sitl_clock():
    """Lock-step: a unit whose states stop is reported (``link_lost`` naming it) as the ticks
    reach the SITL time its link timeout past its last state, so at the same SITL time on any
    machine, however long the wall clock took; the link itself stays up."""
    from flight.backends import open_transport
    from flight.transport import EventKind, LinkStatus
    from transformars.swarmfile import load_swarm

    swarm = load_swarm(SWARM)
    victim = swarm.units[1].id
    with start_sitl(SWARM, lockstep=True, seed=1) as sitl:
        tr = open_transport("sim", swarm, connect=(sitl.endpoint,), swarm_key=sitl.swarm_key,
                            lockstep=True)
        try:
            tr.connect(timeout_s=30.0)
            t_cut = round(tr.time() + 0.5, 6)
            tr.silence_unit(victim, at_time=t_cut)
            lost, t = [], tr.time()
            while not lost and t < t_cut + 10 * LINK_TIMEOUT_S:  # hang guard, SITL time
                t = round(t + 0.1, 6)  # the flight driver's tick
                tr.wait_until(t)
                lost = [e for e in tr.poll_events() if e.kind is EventKind.LINK_LOST]
            (ev,) = lost
            assert ev.units == (victim,) and tr.link_status() is LinkStatus.UP
            # its last state is at most one state period (0.02 s at 50 Hz) before the cut, and
            # the check runs as each 0.1 s tick is reached: the first tick past the timeout
            assert ev.data["silence_s"] > LINK_TIMEOUT_S
            assert t_cut + LINK_TIMEOUT_S - 0.02 < ev.t <= t_cut + LINK_TIMEOUT_S + 0.1 + 1e-6
            assert "SITL time" in ev.detail
        finally:
            tr.close()
