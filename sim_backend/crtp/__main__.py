"""``python -m sim_backend.crtp SWARM --connect tcp/127.0.0.1:PORT``: the CRTP bridge.

Opens one Crazyflie endpoint per unit (UDP ports BASE, BASE+1, ... in swarm-file order, and a
broadcast endpoint on BASE-1) for a SITL server that serves SWARM over Zenoh, and prints one
line starting with "READY transformars-crtp" once the ports are open. Runs until SIGINT or
SIGTERM. ``--play-faults FILE`` plays that swarm file's ``mission.faults`` in the units' motor
logs (from the first take-off; the SITL must not inject them: serve it
``crazyflie_swarm(swarm)``).
"""

from __future__ import annotations

import argparse
import signal
import sys

__all__ = ["main", "parse_silence"]


def parse_silence(text: str) -> tuple[str, float]:
    """``UNIT@T`` -> (unit, SITL time in s); ``UNIT`` alone means from the start."""
    unit, _, at = text.partition("@")
    if not unit:
        raise argparse.ArgumentTypeError(f"expected UNIT@T, got {text!r}")
    try:
        t = float(at) if at else 0.0
    except ValueError:
        raise argparse.ArgumentTypeError(f"bad time in {text!r}") from None
    return unit, t


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` and run the bridge; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m sim_backend.crtp",
                                     description=(__doc__ or "").strip().splitlines()[0])
    parser.add_argument("swarm", metavar="SWARM", help="swarm file (YAML) the SITL serves")
    parser.add_argument("--connect", action="append", required=True, metavar="ENDPOINT",
                        help="Zenoh endpoint of the SITL (repeatable)")
    parser.add_argument("--base-port", type=int, default=19850, metavar="PORT",
                        help="UDP port of the first unit (default 19850)")
    parser.add_argument("--broadcast-port", type=int, default=None, metavar="PORT",
                        help="UDP port of the broadcast endpoint (default BASE-1; -1: none)")
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback)")
    parser.add_argument("--latency", type=float, default=0.0, metavar="S",
                        help="one-way latency added to every CRTP packet, s")
    parser.add_argument("--silence", action="append", default=[], type=parse_silence,
                        metavar="UNIT@T", help="unit stops answering at SITL time T (repeatable)")
    parser.add_argument("--vbat", type=float, default=4.1, metavar="V",
                        help="battery voltage reported, V (default 4.1)")
    parser.add_argument("--docked", action="store_true",
                        help="keep the SITL's initial bodies (default: undock every unit)")
    parser.add_argument("--zenoh-config", metavar="FILE", help="Zenoh JSON5 configuration")
    parser.add_argument("--play-faults", metavar="FILE", default=None,
                        help="play the mission.faults of this swarm file in the motor logs "
                             "(mission time from the first take-off command)")
    parser.add_argument("--no-motor-log", action="append", default=[], metavar="UNIT",
                        help="this unit's firmware has no motor.m1..m4 log variables (an "
                             "older firmware; repeatable)")
    parser.add_argument("--arming", choices=("auto", "required"), default="auto",
                        help="the supervisor arms by itself (auto, a Crazyflie 2.1's default) "
                             "or needs an arming request (required)")
    args = parser.parse_args(argv)

    import logging
    import threading

    from sim_backend.crtp.bridge import BridgeError, played_faults_of, run_crtp_bridge
    from transformars.errors import TransforMARSError
    from transformars.swarmfile import load_swarm

    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    try:
        swarm = load_swarm(args.swarm)
        played = played_faults_of(load_swarm(args.play_faults)) if args.play_faults else ()
        return run_crtp_bridge(
            swarm, args.connect, base_port=args.base_port, latency_s=args.latency,
            silent_units=dict(args.silence), stop_event=stop,
            broadcast_port=args.broadcast_port, host=args.host, vbat=args.vbat,
            individual=not args.docked, zenoh_config_file=args.zenoh_config,
            played_faults=played, no_motor_log=tuple(args.no_motor_log), arming=args.arming,
        )
    except TransforMARSError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (BridgeError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
