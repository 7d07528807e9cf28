"""Fail-safe behaviour of the flight side against the real SITL, each in its own process.

* the flight process is killed mid-flight: the units stop hearing its heartbeat, hold, and
  land by themselves;
* the SITL is killed mid-flight: the flight side reports the lost link (its watchdog measured
  less than 1 s of silence) and exits non-zero;
* a fault is injected on a unit mid-flight: by default ``fly`` recovers from it (re-plans from
  where the swarm is and lands on the new targets); with ``--no-recover`` it reports it, holds,
  lands every unit, and the flight does not count as a success.

An observer watches the SITL over Zenoh with a bare subscriber (it sends no heartbeat, so it
cannot keep the units' link alive).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from flight.backends.zenoh_sim import start_sitl, zenoh_config
from sim_backend import protocol as P

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SWARM = os.path.join(ROOT, "swarm_configs", "3x2_fault_pos3.yaml")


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
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                if pred(self):
                    return
            time.sleep(0.02)
        with self.lock:
            kinds = [e.kind.name for e in self.events]
        raise AssertionError(f"timed out waiting for {what}; events so far: {kinds}")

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


def test_killed_sitl_is_reported_as_a_lost_link_within_a_second(tmp_path):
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
    # the watchdog noticed the silence well within one second of wall clock
    assert lost[0]["data"]["silence_s"] < 1.0
    assert "link" in err.lower()


def _inject_rotor_fault(endpoint: str, swarm: str, unit: str) -> None:
    """Fail rotor 0 of ``unit`` now, as the SITL's control key takes it (InjectFault), from a
    session of the test's own (not the flight side's)."""
    import zenoh

    session = zenoh.open(zenoh_config(connect=[endpoint]))
    try:
        session.put(P.sim_control_key(swarm),
                    P.encode(P.InjectFault(unit, P.FaultKind.ROTORS, 0b1, -1.0), 1))
    finally:
        session.close()


@pytest.mark.parametrize("recover", [True, False], ids=["recovers", "no-recover"])
def test_fault_injected_mid_flight_of_a_plain_flight(recover, tmp_path):
    """A swarm file without a mission, flown by ``fly``; the SITL fails a rotor of a unit of
    the big body while the first group is away. By default ``fly`` recovers (re-plans from
    where the swarm is, flies it, lands on the new targets, exit 0); with ``--no-recover`` it
    stops safely (the fault reported, hold, every unit down, exit 1)."""
    from flight.pipeline import prepare

    prep = prepare(SWARM)
    step = prep.tset.manifest["steps"][0]
    # a healthy unit that stays in the big body during the first step
    victim = next(u.id for u in prep.swarm.units
                  if not u.faulty and u.id not in step["units"])
    report = tmp_path / "REPORT.json"
    extra = ["--lockstep", "--seed", "3", "--report", str(report)]
    if not recover:
        extra.append("--no-recover")
    with start_sitl(SWARM, lockstep=True, seed=3, exit_on_idle_s=None) as sitl:
        obs = Observer(sitl.endpoint, sitl.swarm_key)
        fly = subprocess.Popen(_fly_cmd(sitl.endpoint, *extra), stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
        try:
            obs.wait_for(_undocked, 120.0, "the first undock")
            _inject_rotor_fault(sitl.endpoint, sitl.swarm_key, victim)
            _, err = fly.communicate(timeout=240)
        finally:
            if fly.poll() is None:
                fly.kill()
            obs.close()
    assert "Traceback" not in err
    rep = json.loads(report.read_text())
    kinds = [e["kind"] for e in rep["events"]]
    fault = next(e for e in rep["events"] if e["kind"] == "fault")
    assert victim in fault["units"]
    assert "crash" not in kinds and "collision" not in kinds
    assert all(p[2] < 0.05 for p in rep["final"].values())
    if recover:
        assert fly.returncode == 0, err
        assert rep["ok"] is True and rep["outcome"] == "completed", rep["reason"]
        assert "failsafe" not in kinds
        (f,) = rep["faults"]
        assert f["unit"] == victim and f["fault"] == [0]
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
    assert lost[0].data["silence_s"] < 1.0
    kinds = [e.kind.value for e in rep.events]
    # (the SITL also announces the cut as a fault event, which may start the fail-safe first)
    assert "failsafe" in kinds
    assert "crash" not in kinds and "collision" not in kinds
    # every unit still heard is down; the silent one lands by itself (SITL heartbeat loss)
    assert all(p[2] < 0.05 for u, p in rep.final.items() if u != victim)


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
