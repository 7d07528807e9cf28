"""Run the SITL point-mass swarm server over Zenoh.

Loads SWARM (a swarm file), puts every 4-connected piece of it on the ground as one rigid
body, and serves the wire protocol (docs/protocol.md) until a Shutdown message, SIGINT or
SIGTERM. Prints one line starting with "READY transformars-sim" on stdout once subscribed.

``--crtp`` also opens one Crazyflie (CRTP over UDP) endpoint per unit, ``--mavlink`` one
MAVLink endpoint per unit, for the ``cflib`` and ``mavlink`` flight backends; each prints its
own READY line once its ports are open.
"""

from __future__ import annotations

import argparse

from sim_backend.brake import BRAKE_ACCELERATION, BRAKE_JERK
from transformars.cli_args import (
    check_endpoints,
    check_input_file,
    check_output_file,
    integer,
    number,
)

__all__ = ["configure", "run", "options_from_args"]


_positive_or_zero = number(0.0, 1e6)
"""A finite number >= 0 (latency s, noise m)."""


def _speed(text: str) -> float:
    """SITL seconds per wall second: >= 0, finite or ``inf`` (both 0 and inf: flat out)."""
    if text.strip().lower() in ("inf", "+inf", "infinity"):
        return float("inf")
    return number(0.0, 1e6)(text)


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``sim`` options to ``parser``."""
    parser.add_argument("swarm", metavar="SWARM", help="swarm file (YAML)")
    parser.add_argument("--speed", type=_speed, default=1.0, metavar="X",
                        help="SITL seconds per wall second (default 1, real time; 0 or inf: as "
                             "fast as possible)")
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                        help="Zenoh endpoint to listen on (repeatable; default "
                             "tcp/127.0.0.1:7447 unless --connect or --zenoh-config is given)")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="Zenoh endpoint to connect to (repeatable)")
    parser.add_argument("--zenoh-config", metavar="FILE",
                        help="Zenoh JSON5 configuration (TLS, access control, ...)")
    parser.add_argument("--lockstep", action="store_true",
                        help="the flight side's tick messages drive the SITL clock")
    parser.add_argument("--seed", type=integer(0, 2**32 - 1), default=0, metavar="N",
                        help="noise seed")
    parser.add_argument("--latency", type=_positive_or_zero, default=0.0, metavar="S",
                        help="one-way link latency, s (commands act and states arrive that "
                             "much later)")
    parser.add_argument("--noise", type=_positive_or_zero, default=0.0, metavar="M",
                        help="position measurement noise (standard deviation), m")
    parser.add_argument("--dt", type=number(1e-5, 0.1, unit="s"), default=0.01, metavar="S",
                        help="integration step, s (default 0.01)")
    parser.add_argument("--physics", choices=("point", "rigid"), default="point",
                        help="body dynamics: point masses whose airworthiness is CM > 0 "
                             "(default; fast) or 6-DoF rigid bodies, rotor by rotor, with an "
                             "SE(3) controller and control allocation (docs/sim.md)")
    parser.add_argument("--wind", type=number(-100.0, 100.0, unit="m/s"), nargs=3,
                        default=(0.0, 0.0, 0.0), metavar=("VX", "VY", "VZ"),
                        help="mean wind, m/s (rigid physics)")
    parser.add_argument("--gust", type=_positive_or_zero, default=0.0, metavar="S",
                        help="gust strength: standard deviation per axis of a seeded "
                             "Ornstein-Uhlenbeck wind of 1 s correlation time, m/s (rigid)")
    parser.add_argument("--fault-declare-delay", type=_speed, default=0.1, metavar="S",
                        help="rigid physics: SITL seconds from a fault to the SITL's own "
                             "declaration (its FAULT event; till then the controller keeps "
                             "allocating to the failed rotor); inf: never, only the flight "
                             "side's DeclareFault (default 0.1)")
    parser.add_argument("--brake-acceleration", type=number(0.0, 1e9, lo_open=True,
                                                             unit="m/s^2"),
                        default=BRAKE_ACCELERATION, metavar="A",
                        help="largest acceleration of a holding unit's braking setpoint, "
                             f"m/s^2 (default {BRAKE_ACCELERATION:g}; very large with "
                             "--brake-jerk: the hold steps the velocity to 0)")
    parser.add_argument("--brake-jerk", type=number(0.0, 1e12, lo_open=True, unit="m/s^3"),
                        default=BRAKE_JERK, metavar="J",
                        help="largest jerk of a holding unit's braking setpoint, m/s^3 "
                             f"(default {BRAKE_JERK:g})")
    parser.add_argument("--stream-watchdog", action="store_true",
                        help="the Crazyflie's commander watchdog on streamed setpoints: a "
                             "flying unit without one for 0.5 s holds, for 2 s stops its "
                             "motors (WATCHDOG events)")
    parser.add_argument("--state-rate", type=number(0.1, 1000.0, unit="Hz"), default=50.0,
                        metavar="HZ",
                        help="states published per SITL second (default 50)")
    parser.add_argument("--no-unit-states", action="store_true",
                        help="publish only the batch state key, not one key per unit")
    parser.add_argument("--duration", type=number(0.0, 1e6, lo_open=True, unit="s"), metavar="S",
                        help="stop after this much SITL time")
    parser.add_argument("--exit-on-idle", type=number(0.0, 1e6, lo_open=True, unit="s"),
                        metavar="S",
                        help="exit once the flight side has been silent S wall seconds and "
                             "every unit is on the ground")
    parser.add_argument("--log", metavar="FILE", help="write the event log to FILE, not stderr")
    from sim_backend.watch import add_options as add_watch_options

    add_watch_options(parser)
    g = parser.add_argument_group("Crazyflie endpoints (CRTP over UDP, for fly --backend cflib)")
    g.add_argument("--crtp", action="store_true",
                   help="open one Crazyflie endpoint per unit on UDP 127.0.0.1:BASE+k (a "
                        "bridge child process); the SITL then simulates healthy Crazyflies "
                        "(faulty units are emulated by the flight side)")
    g.add_argument("--crtp-base-port", type=integer(1025, 65000), default=19850, metavar="PORT",
                   help="UDP port of the first unit (default 19850, as cflib's udp:// driver "
                        "and CrazySim use; PORT-1 is the broadcast endpoint)")
    g.add_argument("--crtp-latency", type=_positive_or_zero, default=0.0, metavar="S",
                   help="one-way latency added to every CRTP packet, both ways, s")
    g.add_argument("--crtp-silence", action="append", default=[], metavar="UNIT@T",
                   help="the unit's Crazyflie endpoint stops answering at SITL time T s "
                        "(UNIT alone: from the start; repeatable)")
    parser.add_argument("--mavlink", action="store_true",
                        help="open one MAVLink endpoint per unit (PX4-like vehicles, UDP "
                             "127.0.0.1:PORT+k, for fly --backend mavlink); needs a real-time "
                             "SITL (--speed 1, no --lockstep)")
    from sim_backend.mavlink.cli import add_options

    add_options(parser, prefix="mavlink-")


def options_from_args(args: argparse.Namespace) -> object:
    """The :class:`sim_backend.server.ServerOptions` of parsed arguments."""
    from sim_backend.server import ServerOptions

    return ServerOptions(
        speed=args.speed, listen=tuple(args.listen), connect=tuple(args.connect),
        zenoh_config=args.zenoh_config, lockstep=args.lockstep, seed=args.seed,
        latency=args.latency, noise=args.noise, dt=args.dt, state_rate=args.state_rate,
        physics=args.physics, wind=tuple(args.wind), gust=args.gust,
        fault_declare_delay=args.fault_declare_delay, unit_states=not args.no_unit_states,
        stream_watchdog=args.stream_watchdog, brake_acceleration=args.brake_acceleration,
        brake_jerk=args.brake_jerk,
        duration=args.duration, exit_on_idle=args.exit_on_idle, log_file=args.log,
    )


def run(args: argparse.Namespace) -> int:
    """Load the swarm file and serve it; returns the exit status."""
    from transformars.errors import SwarmFileError
    from transformars.swarmfile import load_swarm

    check_endpoints(args.listen, "--listen")
    check_endpoints(args.connect, "--connect")
    check_input_file(args.zenoh_config, "--zenoh-config")
    check_output_file(args.log, "--log")
    swarm = load_swarm(args.swarm)
    watcher = None
    if args.view or args.record:
        from sim_backend.launch import start_watcher
        from sim_backend.server import DEFAULT_LISTEN
        from sim_backend.watch import require

        require(args.view, args.record)
        # the watcher (its own process) listens on a loopback port and the server connects
        # to it; the server keeps its own listen endpoints (the default one included)
        watch_args = ["--view"] if args.view else []
        if args.view_port is not None:
            watch_args += ["--view-port", str(args.view_port)]
        if args.record:
            watch_args += ["--record", args.record]
        if args.zenoh_config:
            watch_args += ["--zenoh-config", args.zenoh_config]
        watcher = start_watcher(args.swarm, watch_args)
        for line in watcher.output_lines():
            if line.startswith("VIEW "):
                print(line.strip(), flush=True)
        if not args.listen and not args.connect and not args.zenoh_config:
            args.listen = [DEFAULT_LISTEN]
        args.connect = list(args.connect) + [watcher.endpoint]
    try:
        try:
            options = options_from_args(args)
        except ValueError as exc:
            raise SwarmFileError("<command line>", None, "sim", str(exc)) from None
        return _serve(args, swarm, options)
    finally:
        if watcher is not None:
            watcher.stop(timeout_s=30.0)


def _serve(args: argparse.Namespace, swarm: object, options: object) -> int:
    """Serve the swarm (with the CRTP or MAVLink endpoints when asked); the exit status."""
    from sim_backend.server import run_server

    crtp, mavlink = bool(getattr(args, "crtp", False)), bool(getattr(args, "mavlink", False))
    if not (crtp or mavlink):
        return run_server(swarm, options)
    from transformars.errors import UnsupportedError

    if crtp and mavlink:
        raise UnsupportedError("--crtp and --mavlink: one vehicle protocol per SITL "
                               "(start two SITLs)")
    if args.lockstep:
        raise UnsupportedError(f"--{'crtp' if crtp else 'mavlink'} endpoints run on their own "
                               "clock: no --lockstep")
    bridge = None
    if crtp:
        from sim_backend.crtp.bridge import crazyflie_swarm
        from sim_backend.crtp.launch import bridge_beside_server

        swarm = crazyflie_swarm(swarm)
        bridge = bridge_beside_server(args.swarm, options, base_port=args.crtp_base_port,
                                      latency_s=args.crtp_latency, silence=args.crtp_silence)
    else:
        from sim_backend.mavlink.cli import bridge_from_args
        from sim_backend.server import DEFAULT_LISTEN

        endpoint = (list(args.listen) or [DEFAULT_LISTEN])[0]
        try:
            bridge = bridge_from_args(args, swarm, (endpoint,))
        except OSError as exc:
            raise UnsupportedError(str(exc)) from None
        print(bridge.ready_line(), flush=True)
        bridge.start()
    try:
        return run_server(swarm, options)
    finally:
        bridge.stop()
