"""Command-line options of the MAVLink endpoints (``python -m sim_backend.mavlink`` and
``transformars sim --mavlink``).

Only argparse at module level; :func:`bridge_from_args` does the heavy imports.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

__all__ = ["add_options", "configure", "parse_silence", "bridge_from_args", "run",
           "PORT_CONVENTIONS", "ports_of_args"]

PORT_CONVENTIONS = ("transformars", "px4")
"""``--ports``: this project's (14560+k, the ground station speaks first) or PX4 SITL's."""


def ports_of_args(args: argparse.Namespace) -> tuple[int, int | None, bool]:
    """(base port, remote base port or None, PX4's cap of the remote port at 14549) of parsed
    options: ``--ports px4`` means 14580 and 14540 unless the ports are given."""
    px4 = getattr(args, "mav_ports", "transformars") == "px4"
    base = args.mav_base_port if args.mav_base_port is not None else (
        14580 if px4 else 14560)
    remote = args.mav_remote_base_port if args.mav_remote_base_port is not None else (
        14540 if px4 else None)
    return base, remote, px4


def parse_silence(text: str) -> tuple[str, float]:
    """``UNIT@T`` -> (unit, SITL time s); ``UNIT`` alone is silent from the start."""
    unit, _, t = text.partition("@")
    if not unit:
        raise argparse.ArgumentTypeError(f"expected UNIT@T, got {text!r}")
    try:
        at = float(t) if t else 0.0
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected UNIT@T with T in s, got {text!r}") from None
    return unit, at


def parse_param(text: str) -> tuple[str, float]:
    """``NAME=VALUE`` -> (name, value): a vehicle parameter set at start, as a PX4 SITL
    startup file sets it (the name is checked against the vehicles' table when the
    endpoints open)."""
    name, sep, value = text.partition("=")
    try:
        v = float(value)
    except ValueError:
        v = math.nan
    if not sep or not name or not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE with a finite number, got "
                                         f"{text!r}")
    return name.strip().upper(), v


def _probability(text: str) -> float:
    v = float(text)
    if not 0.0 <= v < 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1), got {text}")
    return v


def _seconds(text: str) -> float:
    v = float(text)
    if not v >= 0.0:
        raise argparse.ArgumentTypeError(f"must be >= 0 s, got {text}")
    return v


def add_options(parser: argparse.ArgumentParser, *, prefix: str = "") -> None:
    """The MAVLink endpoint options (``prefix`` e.g. ``"mavlink-"`` when mixed with others)."""
    g = parser.add_argument_group("MAVLink endpoints")
    g.add_argument(f"--{prefix}ports", dest="mav_ports", choices=PORT_CONVENTIONS,
                   default="transformars",
                   help="port convention: 'transformars' (default: unit k listens on "
                        "14560+k and answers whoever speaks first) or 'px4' (PX4 SITL's "
                        "API/offboard link: unit k listens on 14580+k and sends to "
                        "127.0.0.1:14540+k, 14549 from the 11th on, until a ground station "
                        "talks to it, so that MAVSDK's udpin://0.0.0.0:14540 connects)")
    g.add_argument(f"--{prefix}base-port", dest="mav_base_port", type=int, default=None,
                   metavar="PORT", help="UDP port of the first unit; unit k listens on PORT+k "
                   "(default 14560, 14580 with --ports px4)")
    g.add_argument(f"--{prefix}host", dest="mav_host", default="127.0.0.1", metavar="ADDR",
                   help="address the endpoints bind to (default 127.0.0.1)")
    g.add_argument(f"--{prefix}latency", dest="mav_latency", type=_seconds, default=0.0,
                   metavar="S", help="one-way delay added to every MAVLink datagram, s")
    g.add_argument(f"--{prefix}loss", dest="mav_loss", type=_probability, default=0.0,
                   metavar="P", help="probability of dropping a MAVLink datagram, each way")
    g.add_argument(f"--{prefix}silence", dest="mav_silence", type=parse_silence,
                   action="append", default=[], metavar="UNIT@T",
                   help="the unit's endpoint goes silent at SITL time T s (repeatable)")
    g.add_argument(f"--{prefix}seed", dest="mav_seed", type=int, default=0, metavar="N",
                   help="seed of the packet-loss draws")
    g.add_argument(f"--{prefix}telemetry-hz", dest="mav_telemetry_hz", type=float,
                   default=50.0, metavar="HZ", help="LOCAL_POSITION_NED rate (default 50)")
    g.add_argument(f"--{prefix}param", dest="mav_params", type=parse_param, action="append",
                   default=[], metavar="NAME=VALUE",
                   help="set a vehicle parameter at start, e.g. COM_OF_LOSS_T=5 (repeatable; "
                        "the table is in docs/mavlink.md)")
    g.add_argument(f"--{prefix}tcp", dest="mav_tcp", action="store_true",
                   help="also listen on TCP HOST:PORT+k for tcp: ground stations")
    g.add_argument(f"--{prefix}fault-telemetry", dest="mav_fault_telemetry",
                   choices=("both", "sim", "esc"), default="both",
                   help="how a vehicle reports a fault: 'esc' as a real PX4 does (ESC_INFO "
                        "failure flags, SYS_STATUS propulsion health), 'sim' the simulator's "
                        "messages (sim:fault STATUSTEXT, FAULTY flag), 'both' (default)")
    g.add_argument(f"--{prefix}no-fault-injection", dest="mav_fault_injection",
                   action="store_false",
                   help="answer the simulator's fault-injection command UNSUPPORTED, as a "
                        "real vehicle does")
    g.add_argument(f"--{prefix}signing-key", dest="mav_signing_key", default=None,
                   metavar="PATH",
                   help="MAVLink 2 signing key file (64 hex digits or a passphrase, hashed "
                        "with SHA-256 as MAVProxy does; default: the swarm file's "
                        "mavlink.signing_key_file): the vehicles sign what they send and "
                        "refuse, and count, unsigned or badly signed messages")
    g.add_argument(f"--{prefix}remote-base-port", dest="mav_remote_base_port", type=int,
                   default=None, metavar="PORT",
                   help="unit k also sends to 127.0.0.1:PORT+k before a ground station "
                        "talks to it (for udpin: ground stations; default none, 14540 with "
                        "--ports px4)")


def configure(parser: argparse.ArgumentParser) -> None:
    """Options of ``python -m sim_backend.mavlink SWARM --connect ENDPOINT``."""
    parser.add_argument("swarm", metavar="SWARM", help="swarm file (YAML) the SITL serves")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        required=True, help="the SITL's Zenoh endpoint, e.g. "
                        "tcp/127.0.0.1:7447 (repeatable)")
    parser.add_argument("--zenoh-config", metavar="FILE", default=None,
                        help="Zenoh JSON5 configuration to start from")
    parser.add_argument("--stats", action="store_true",
                        help="print the per-unit counters as one JSON line when stopping")
    add_options(parser)


def bridge_from_args(args: argparse.Namespace, swarm: Any, zenoh_endpoints: Any,
                     swarm_key: str | None = None) -> Any:
    """A :class:`sim_backend.mavlink.bridge.MavlinkBridge` (opened, not started) for parsed
    options; raises SwarmFileError for a bad option value or unit."""
    from sim_backend.mavlink.bridge import BridgeOptions, MavlinkBridge
    from transformars.errors import SwarmFileError
    from transformars.vehicle_links.signing import read_signing_key

    key_file = getattr(args, "mav_signing_key", None) or swarm.mavlink.signing_key_file
    key = read_signing_key(key_file) if key_file else None
    base, remote, px4 = ports_of_args(args)
    try:
        opts = BridgeOptions(
            base_port=base, host=args.mav_host, latency_s=args.mav_latency,
            loss=args.mav_loss, seed=args.mav_seed, silent_units=dict(args.mav_silence),
            telemetry_hz=args.mav_telemetry_hz, remote_base_port=remote, px4_remote_ports=px4,
            tcp=bool(getattr(args, "mav_tcp", False)),
            fault_telemetry=getattr(args, "mav_fault_telemetry", "both"),
            fault_injection=bool(getattr(args, "mav_fault_injection", True)),
            signing_key=key, params=dict(getattr(args, "mav_params", None) or ()),
        )
        bridge = MavlinkBridge(swarm, zenoh_endpoints, opts, swarm_key=swarm_key,
                               zenoh_config=getattr(args, "zenoh_config", None))
    except ValueError as exc:
        raise SwarmFileError("<command line>", None, "mavlink", str(exc)) from None
    bridge.open()
    return bridge


def run(args: argparse.Namespace) -> int:
    """Serve the endpoints until SIGINT / SIGTERM; returns the exit status."""
    import dataclasses
    import json
    import signal
    import threading

    from transformars.errors import UnsupportedError
    from transformars.swarmfile import load_swarm

    swarm = load_swarm(args.swarm)
    try:
        bridge = bridge_from_args(args, swarm, tuple(args.connect))
    except OSError as exc:
        raise UnsupportedError(str(exc)) from None
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(bridge.ready_line(), flush=True)
    bridge.start()
    try:
        while not stop.wait(0.2) and bridge.error is None:
            pass
    finally:
        bridge.stop()
    if args.stats:
        print(json.dumps({u: dataclasses.asdict(s) for u, s in bridge.stats.items()}),
              flush=True)
    return 1 if bridge.error is not None else 0

