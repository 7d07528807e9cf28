"""Plan, generate, validate and fly a swarm file (by default on an embedded SITL).

``transformars fly SWARM`` plans the reconfiguration, generates and validates the trajectories
(a failed validation refuses to fly and says why), starts the SITL as its own process on a
free loopback port, flies with the fail-safes, prints progress, and writes REPORT.json and
LOG.csv. The exit status is 0 only if every unit landed within 2 cm of its target with no
crash, collision, geofence breach, fault or fail-safe; 1 otherwise.

Recovery is the default response to a fault, on every backend. With a ``mission`` in the
swarm file, faults given with ``--inject``, or a plain swarm file, taken as a mission with
``hover: 0``, ``fly`` flies with in-flight recovery (:mod:`flight.mission_runner`, lock-step
included): the swarm file's reconfiguration first, then the mission; on a fault (the SITL's
event, or on real vehicles a telemetry signature: :mod:`flight.detection`) it holds,
re-plans from where the swarm is, flies the recovery and resumes (exit 0 when every fault
was recovered and the mission finished). ``--no-recover`` keeps the stop-safely response
(hold, land, exit 1).
``--plot`` draws the CM over mission time with the faults and recoveries marked.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["configure", "run"]


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``fly`` options."""
    parser.add_argument("swarm", metavar="SWARM", help="swarm file (YAML)")
    parser.add_argument("--backend", default="sim", choices=("sim", "cflib", "mavlink"),
                        help="transport (default sim: the SITL over Zenoh; cflib: Crazyflies, "
                             "mavlink: MAVLink/PX4 vehicles, addressed by the units' uri; "
                             "units without a uri or with loopback ones fly against the SITL's "
                             "CRTP or MAVLink endpoints, started by fly)")
    parser.add_argument("--speed", type=float, default=1.0,
                        help="SITL seconds per wall second for the embedded SITL (default 1)")
    parser.add_argument("--lockstep", action="store_true",
                        help="drive the SITL clock from the flight side (repeatable runs)")
    parser.add_argument("--seed", type=int, default=None, help="noise seed of the SITL")
    parser.add_argument("--sim-noise", type=float, default=None, metavar="M",
                        help="embedded SITL: position measurement noise (std. dev.), m")
    parser.add_argument("--sim-latency", type=float, default=None, metavar="S",
                        help="embedded SITL: one-way link latency, s")
    parser.add_argument("--report", metavar="REPORT.json", default=None,
                        help="write the flight report (JSON) here")
    parser.add_argument("--log", metavar="LOG.csv", default=None,
                        help="write the measured states (t,unit,x,y,z,vx,vy,vz) here")
    parser.add_argument("--connect", metavar="ENDPOINT", action="append", default=[],
                        help="fly against a SITL already running at ENDPOINT "
                             "(e.g. tcp/127.0.0.1:7447) instead of starting one")
    parser.add_argument("--no-sim", action="store_true",
                        help="start no SITL: the vehicles are already there (cflib/mavlink: "
                             "fly the swarm file's uri fields as they are, e.g. against "
                             "'transformars sim SWARM --crtp'; sim: needs --connect)")
    parser.add_argument("--zenoh-config", metavar="FILE", default=None,
                        help="Zenoh configuration file for the flight side (TLS, access control)")
    parser.add_argument("--tracking-bound", type=float, default=None, metavar="M",
                        help="tracking error that triggers the fail-safe, m (default 0.25)")
    parser.add_argument("--connect-timeout", type=float, default=30.0, metavar="S",
                        help="longest wait for every unit to answer before take-off, wall s "
                             "(default 30; a unit still silent is named)")
    parser.add_argument("--upload-timeout", type=float, default=None, metavar="S",
                        help="cflib: longest wait for one trajectory-memory write, wall s "
                             "(default 10; a slow radio link needs more)")
    parser.add_argument("--no-recover", action="store_true",
                        help="on a fault, stop safely (hold, land) instead of recovering")
    parser.add_argument("--inject", metavar="SPEC", action="append", default=[],
                        help='inject a fault at a mission time (s from take-off), e.g. '
                             '"t=12,unit=u4,fault=unit" or "t=12,unit=u4,fault=0+1" (rotors); '
                             "repeatable; flies the swarm file's mission (or a hover)")
    parser.add_argument("--telemetry-faults", action="store_true",
                        help="cflib/mavlink on the embedded SITL: its vehicles report a fault "
                             "only as real ones do (MAVLink: ESC_INFO and SYS_STATUS, no "
                             "simulator message; Crazyflies always: the motor log), so that "
                             "the flight side detects it from telemetry")
    parser.add_argument("--plot", metavar="FIG.png", default=None,
                        help="missions: draw the CM over mission time, faults and recoveries")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


def run(args: argparse.Namespace) -> int:
    """Fly; returns the exit status (0: target reached, no event)."""
    import time

    from flight.backends import require_backend
    from flight.cli_options import check_fly_options
    from flight.executor import ExecutorParams
    from flight.interrupt import (
        EXIT_INTERRUPTED,
        FlightInterrupted,
        interrupt_handlers,
        write_interrupted,
    )
    from flight.log import StateRecorder, verdict_line, write_outputs
    from flight.pipeline import fly_prepared, prepare
    from transformars.errors import UnsupportedError

    check_fly_options(args)
    require_backend(args.backend)
    from flight.backends.embedded import check_request

    check_request(args.backend, lockstep=args.lockstep, connect=tuple(args.connect),
                  no_sim=bool(getattr(args, "no_sim", False)))
    if args.backend == "cflib":
        import logging

        # cflib logs each link error with its traceback; the backend names every unit that
        # could not be reached or failed a check in its own one-line error
        logging.getLogger("cflib").setLevel(logging.CRITICAL)
    if args.telemetry_faults and args.backend == "sim":
        raise UnsupportedError("--telemetry-faults applies to the vehicle protocols' endpoints "
                               "(--backend cflib or mavlink); the Zenoh SITL reports faults "
                               "as events")
    if args.upload_timeout is not None and (args.backend != "cflib" or args.upload_timeout <= 0):
        raise UnsupportedError("--upload-timeout is for --backend cflib (the Crazyflie's "
                               "trajectory memory is written over the radio), and positive")
    if args.connect_timeout <= 0:
        raise UnsupportedError(f"--connect-timeout must be positive, got {args.connect_timeout:g}")
    if args.speed <= 0:
        raise UnsupportedError(f"--speed must be positive, got {args.speed:g}")
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
    sitl_args: list[str] = []
    if args.sim_noise is not None:
        sitl_args += ["--noise", repr(float(args.sim_noise))]
    if args.sim_latency is not None:
        sitl_args += ["--latency", repr(float(args.sim_latency))]
    inject = list(getattr(args, "inject", None) or [])
    if inject or not args.no_recover:
        from transformars.swarmfile import load_swarm

        swarm = load_swarm(args.swarm)
        # recovery is the default response to a fault: a plain flight is a mission with
        # hover 0 (take off, reconfigure, recover from faults in flight, land)
        return _fly_mission(args, swarm, inject, sitl_args, say)
    prep = prepare(args.swarm)
    t = prep.timings
    say(f"{prep.swarm.name}: {len(prep.swarm.units)} units, {len(prep.plan.steps)} plan steps; "
        f"planned in {t['plan_s']:.2f} s, generated in {t['generate_s']:.2f} s, "
        f"validated in {t['validate_s']:.2f} s")
    params = ExecutorParams()
    if args.tracking_bound is not None:
        params = ExecutorParams(tracking_bound_m=args.tracking_bound)
    state = {"step": -1, "phase": "", "wall": 0.0}

    def progress(p: object) -> None:
        now = time.monotonic()
        if p.step != state["step"] or p.phase != state["phase"] or now - state["wall"] > 2.0:
            state.update(step=p.step, phase=p.phase, wall=now)
            say(f"  {p.phase:<8} step {p.step} of {p.n_steps}  t = {p.t:7.2f} / "
                f"{p.duration:.2f} s  worst tracking error {p.worst_tracking_error:.3f} m")

    recorder = StateRecorder(stream_to=args.log) if args.log else None
    with interrupt_handlers() as intr:
        try:
            report = fly_prepared(
                prep, backend=args.backend, speed=args.speed, lockstep=args.lockstep,
                seed=args.seed, connect=tuple(args.connect), zenoh_config=args.zenoh_config,
                sitl_args=sitl_args, no_sim=bool(getattr(args, "no_sim", False)),
                connect_timeout_s=args.connect_timeout,
                transport_options=_transport_options(args), params=params,
                on_progress=progress, recorder=recorder,
            )
        except FlightInterrupted as exc:
            return write_interrupted(exc, args.report, recorder, args.log)
    write_outputs(report, report_path=args.report, recorder=recorder, log_path=args.log)
    print(verdict_line(report), file=sys.stdout if report.ok else sys.stderr)
    if intr.signum is not None:
        return EXIT_INTERRUPTED
    return 0 if report.ok else 1


def _fly_mission(args: argparse.Namespace, swarm: object, inject: list[str],
                 sitl_args: list[str], say: object) -> int:
    """``fly`` with a mission: :func:`flight.mission_runner.fly_mission`, REPORT.json, LOG.csv,
    the CM plot; returns the exit status."""
    from flight.executor import ExecutorParams
    from flight.interrupt import (
        EXIT_INTERRUPTED,
        FlightInterrupted,
        interrupt_handlers,
        write_interrupted,
    )
    from flight.log import StateRecorder, verdict_line, write_outputs
    from flight.mission import parse_inject
    from flight.mission_runner import fault_lines, fly_mission, plot_cm
    from flight.recovery import RecoveryParams

    faults = [parse_inject(t, swarm.ids, swarm.unit_type.n_rotors) for t in inject]
    mission = None
    if swarm.mission is None and not faults:
        from flight.mission import Mission
        from flight.pipeline import prepare

        # a plain flight: plan, generate and validate on the ground first, as without
        # recovery (no plan or a failed dry run refuses to fly: nothing takes off)
        t = prepare(args.swarm).timings
        say(f"{swarm.name}: {len(swarm.units)} units; planned in {t['plan_s']:.2f} s, "
            f"generated in {t['generate_s']:.2f} s, validated in {t['validate_s']:.2f} s "
            f"(flown with in-flight recovery)")
        mission = Mission(hover_s=0.0)
    ex = ExecutorParams(contact_timeout_s=4.0)
    if args.tracking_bound is not None:
        ex = ExecutorParams(tracking_bound_m=args.tracking_bound, contact_timeout_s=4.0)
    recorder = StateRecorder(stream_to=args.log) if args.log else None
    with interrupt_handlers() as intr:
        try:
            report = fly_mission(
                args.swarm, mission=mission, inject=faults, backend=args.backend,
                speed=args.speed, lockstep=args.lockstep, seed=args.seed,
                no_sim=bool(getattr(args, "no_sim", False)),
                vehicle_faults=bool(getattr(args, "telemetry_faults", False)),
                connect_timeout_s=args.connect_timeout,
                transport_options=_transport_options(args),
                connect=tuple(args.connect), zenoh_config=args.zenoh_config,
                sitl_args=(("--no-unit-states",) if args.backend == "sim" else ())
                + tuple(sitl_args),
                params=RecoveryParams(recover=not args.no_recover, executor=ex,
                                      upload_timeout_s=max(10.0, 3.0 * (args.upload_timeout
                                                                        or 0.0))),
                on_progress=say,
                recorder=recorder)
        except FlightInterrupted as exc:
            return write_interrupted(exc, args.report, recorder, args.log)
    write_outputs(report, report_path=args.report, recorder=recorder, log_path=args.log)
    if intr.signum is not None:
        for line in fault_lines(report):
            say(line)
        print(verdict_line(report), file=sys.stderr)
        return EXIT_INTERRUPTED
    if args.plot:
        plot_cm(report, args.plot, title=f"{swarm.name}: {report.outcome}")
    for line in fault_lines(report):
        say(line)
    print(verdict_line(report), file=sys.stdout if report.ok else sys.stderr)
    return 0 if report.ok else 1


def _transport_options(args: argparse.Namespace) -> dict:
    """Transport keyword options from the command line."""
    if getattr(args, "upload_timeout", None) is not None:
        return {"upload_timeout_s": float(args.upload_timeout)}
    return {}

