"""``transformars fly INPUT``: one input, one set, one flight.

INPUT is a swarm file, a PLAN.json or a trajectory directory written by ``transformars
trajectories``. ``fly`` plans (a swarm file), generates (a swarm file or a plan) and
validates once (:func:`flight.pipeline.prepare`; a directory is validated as it is on disk,
every unit file checked against the manifest's sha256), and flies exactly that set: a failed
dry run refuses to fly with exit status 1 and one line naming the failed checks, and nothing
takes off. By default it starts the SITL as its own process on a free loopback port, prints
one progress line per step, and writes REPORT.json (with ``flown``: every set sent, its phase
and SHA-256) and LOG.csv.

After the ground set's reconfiguration it flies the swarm file's mission (``--inject`` alone
makes a hover mission), then lands. On a fault in flight (the SITL's event, or on real
vehicles a telemetry signature: :mod:`flight.detection`) it holds, re-plans toward the
requested target from where the swarm is, validates the recovery, flies it and resumes; every
set generated in the air is validated before it is sent (:mod:`flight.driver`).
``--no-recover`` holds and lands instead. The exit status is 0 only when every unit landed
within 2 cm of where the last plan puts it with every fault recovered and no crash,
collision, geofence breach or fail-safe; 1 otherwise. ``--plot`` draws the CM over mission
time with the faults and recoveries marked.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["configure", "run", "fault_lines"]


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``fly`` options."""
    parser.add_argument("swarm", metavar="SWARM|PLAN.json|DIR",
                        help="a swarm file (YAML), a plan of 'transformars plan --json', or a "
                             "trajectory directory of 'transformars trajectories' (flown as it "
                             "is)")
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
    parser.add_argument("--physics", choices=("point", "rigid"), default="point",
                        help="embedded SITL: point-mass (default) or rigid-body dynamics")
    parser.add_argument("--report", metavar="REPORT.json", default=None,
                        help="write the flight report (JSON) here")
    parser.add_argument("--log", metavar="LOG.csv", default=None,
                        help="write the measured states (t,unit,x,y,z,vx,vy,vz,roll,pitch,yaw)")
    parser.add_argument("--connect", metavar="ENDPOINT", action="append", default=[],
                        help="fly against a SITL already running at ENDPOINT "
                             "(e.g. tcp/127.0.0.1:7447) instead of starting one")
    parser.add_argument("--no-sim", action="store_true",
                        help="start no SITL: the vehicles are already there (cflib/mavlink: "
                             "fly the swarm file's uri fields as they are, e.g. against "
                             "'transformars sim SWARM --crtp'; sim: needs --connect)")
    parser.add_argument("--zenoh-config", metavar="FILE", default=None,
                        help="Zenoh configuration file for the flight side (TLS, access control)")
    parser.add_argument("--mavlink-signing-key", metavar="PATH", default=None,
                        help="mavlink: the swarm's MAVLink 2 signing key file (64 hex digits "
                             "or a passphrase; default: the swarm file's "
                             "mavlink.signing_key_file): everything sent is signed, unsigned "
                             "answers are dropped; the embedded SITL's vehicles get it too")
    parser.add_argument("--tracking-bound", type=float, default=None, metavar="M",
                        help="tracking error that triggers the fail-safe, m (default 0.25)")
    parser.add_argument("--connect-timeout", type=float, default=30.0, metavar="S",
                        help="longest wait for every unit to answer before take-off, wall s "
                             "(default 30; a unit still silent is named)")
    parser.add_argument("--link-timeout", type=float, default=None, metavar="S",
                        help="silence after which a unit's link counts as lost and the "
                             "fail-safe starts, wall s (defaults: sim 0.75, cflib 0.9, "
                             "mavlink 0.5; a loaded or lossy link may need more)")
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
                        help="draw the CM over mission time, faults and recoveries, and the "
                             "position and attitude of every unit")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    parser.add_argument("--view", action="store_true",
                        help='serve a live 3D view of the SITL flight on a local port (printed '
                             'as "VIEW http://127.0.0.1:PORT"); needs pip install ".[view]"')
    parser.add_argument("--view-port", type=int, default=None, metavar="PORT",
                        help="HTTP port of the live view (default: a free one)")
    parser.add_argument("--view-hold", type=float, default=0.0, metavar="S",
                        help="keep the live view open S wall seconds after the flight "
                             "(default 0; Ctrl-C ends it sooner)")
    parser.add_argument("--record", metavar="FILE.mcap", default=None,
                        help="record the SITL's states, the setpoints, events and CMs to an "
                             "MCAP file (Foxglove; docs/view.md); needs the view extra")


def run(args: argparse.Namespace) -> int:
    """Prepare once, fly that set; returns the exit status (0: target reached, no event).
    With ``--view`` or ``--record`` a watcher of the SITL's Zenoh traffic runs beside it."""
    from flight.cli_options import check_fly_options

    check_fly_options(args)  # numbers and output paths, before anything starts
    if not (args.view or args.record):
        return _fly(args, ())
    from transformars.errors import UnsupportedError

    if args.no_sim and not args.connect:
        raise UnsupportedError("--view and --record watch a SITL's Zenoh traffic: fly on the "
                               "embedded SITL or --connect to a running one")
    from flight.backends.embedded import watching

    with watching(args.swarm, view=args.view, view_port=args.view_port,
                  view_hold_s=args.view_hold, record=args.record, connect=tuple(args.connect),
                  zenoh_config=args.zenoh_config) as sitl_args:
        return _fly(args, tuple(sitl_args))


def _fly(args: argparse.Namespace, extra_sitl_args: tuple[str, ...]) -> int:
    """Prepare once, fly that set, with ``extra_sitl_args`` for the embedded SITL; returns the
    exit status."""
    from flight.backends import require_backend
    from flight.backends.embedded import check_request
    from flight.interrupt import (
        EXIT_INTERRUPTED,
        FlightInterrupted,
        interrupt_handlers,
        write_interrupted,
    )
    from flight.log import StateRecorder, verdict_line, write_outputs
    from flight.mission import mission_from_swarm, parse_inject, with_injected
    from flight.params import DriverParams
    from flight.pipeline import fly_prepared, prepare

    require_backend(args.backend)
    check_request(args.backend, lockstep=args.lockstep, connect=tuple(args.connect),
                  no_sim=args.no_sim)
    _check_options(args)
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
    prep = prepare(args.swarm)
    t = prep.timings
    say(f"{args.swarm}: {len(prep.tset.trajectories)} units, "
        f"{len(prep.tset.manifest.get('steps', ()))} steps; "
        + ", ".join(f"{k[:-2]} {v:.2f} s" for k, v in t.items())
        + f"; set sha256 {prep.ground.sha256}")
    swarm = prep.swarm
    faults = [parse_inject(x, tuple(prep.tset.trajectories), 4 if swarm is None
                           else swarm.unit_type.n_rotors) for x in args.inject]
    mission = with_injected(None if swarm is None else mission_from_swarm(swarm), faults)
    params = DriverParams(recover=not args.no_recover,
                          upload_timeout_s=max(10.0, 3.0 * (args.upload_timeout or 0.0)),
                          **({} if args.tracking_bound is None
                             else {"tracking_bound_m": args.tracking_bound}))
    # flushed as written; kept for the plot's positions and attitudes too
    recorder = StateRecorder(stream_to=args.log) if args.log or args.plot else None
    with interrupt_handlers() as intr:  # SIGINT/SIGTERM: the driver holds and lands
        try:
            report = fly_prepared(
                prep, mission=mission, inject=faults, params=params, backend=args.backend,
                speed=args.speed, lockstep=args.lockstep, seed=args.seed,
                connect=tuple(args.connect), zenoh_config=args.zenoh_config,
                sitl_args=(("--no-unit-states",) if args.backend == "sim" else ())
                + _sitl_args(args) + extra_sitl_args,
                no_sim=args.no_sim, vehicle_faults=args.telemetry_faults,
                connect_timeout_s=args.connect_timeout, endpoint_args=_endpoint_args(args),
                transport_options=_transport_options(args), on_progress=say, recorder=recorder)
        except FlightInterrupted as exc:  # raised outside the driver's own fail-safe
            return write_interrupted(exc, args.report, recorder, args.log)
    write_outputs(report, report_path=args.report, recorder=recorder, log_path=args.log)
    if intr.signum is not None:
        print(verdict_line(report), file=sys.stderr)
        return EXIT_INTERRUPTED
    if args.plot:
        from flight.report import plot_cm

        plot_cm(report, args.plot, title=f"{args.swarm}: {report.outcome.value}",
                rows=recorder.rows() if recorder is not None else ())
    for line in fault_lines(report):
        say(line)
    print(verdict_line(report), file=sys.stdout if report.ok else sys.stderr)
    return 0 if report.ok else 1


def _check_options(args: argparse.Namespace) -> None:
    """Refuse option combinations that cannot fly (UnsupportedError), before any planning
    (:func:`flight.cli_options.check_fly_options` has checked the ranges)."""
    from transformars.errors import UnsupportedError

    if args.backend == "cflib":
        import logging

        # cflib logs each link error with its traceback; the backend names every unit that
        # could not be reached or failed a check in its own one-line error
        logging.getLogger("cflib").setLevel(logging.CRITICAL)
    if args.telemetry_faults and args.backend == "sim":
        raise UnsupportedError("--telemetry-faults applies to the vehicle protocols' endpoints "
                               "(--backend cflib or mavlink); the Zenoh SITL reports faults "
                               "as events")
    if args.mavlink_signing_key is not None and args.backend != "mavlink":
        raise UnsupportedError("--mavlink-signing-key signs MAVLink links: --backend mavlink")
    if args.upload_timeout is not None and args.backend != "cflib":
        raise UnsupportedError("--upload-timeout is for --backend cflib (the Crazyflie's "
                               "trajectory memory is written over the radio)")


def _sitl_args(args: argparse.Namespace) -> tuple[str, ...]:
    out: list[str] = []
    if args.sim_noise is not None:
        out += ["--noise", repr(float(args.sim_noise))]
    if args.sim_latency is not None:
        out += ["--latency", repr(float(args.sim_latency))]
    if args.physics != "point":
        out += ["--physics", args.physics]
    return tuple(out)


def fault_lines(report: Any) -> list[str]:
    """One line per fault of ``report``: decision, detection and first-move latencies (s),
    steps and lowest CM along the recovery."""
    def fmt(v: float | None, digits: int = 3) -> str:
        return "n/a" if v is None else f"{v:.{digits}f}"

    out = []
    for f in report.faults:
        d = f.to_dict()
        out.append(f"fault {f.unit} ({d['fault']}) at mission t = {f.mission_t:.2f} s: "
                   f"{f.decision}{' (' + f.reason + ')' if f.reason else ''}; detected after "
                   f"{fmt(d['detection_latency_s'])} s, first recovery move after "
                   f"{fmt(d['first_move_latency_s'])} s, "
                   f"{'no' if f.steps is None else f.steps} steps, min CM "
                   f"{fmt(d['measured_min_cm'], 4)}")
    return out


def _transport_options(args: argparse.Namespace) -> dict:
    """Transport keyword options from the command line."""
    out: dict = {}
    if args.upload_timeout is not None:
        out["upload_timeout_s"] = float(args.upload_timeout)
    if args.link_timeout is not None:
        out["link_timeout_s"] = float(args.link_timeout)
    if args.mavlink_signing_key is not None:
        out["signing_key_file"] = args.mavlink_signing_key
    return out


def _endpoint_args(args: argparse.Namespace) -> tuple[str, ...]:
    """Options of the embedded SITL's vehicle endpoints from the command line."""
    if args.mavlink_signing_key is not None:
        return ("--signing-key", args.mavlink_signing_key)
    return ()
