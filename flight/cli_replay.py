"""Replay a plan, a trajectory folder or a flight log as an animation.

``transformars replay INPUT --out FILE`` draws the units as squares with their rotors (failed
rotors red and crossed, dead units grey and crossed), every piece outlined with its CM, and
the time, the step and the latest event above, at ``--fps`` frames per second of video and
``--speed`` flight seconds per video second (defaults: 10 frames per second of flight time,
640x480 px). INPUT is a PLAN.json (its trajectories are generated as ``transformars
trajectories`` would), a folder written by ``transformars trajectories`` or a LOG.csv of
``fly`` (with ``--swarm SWARM`` for the unit type and the declared faults, and ``--report
REPORT.json`` for the faults and events in flight). FILE ends ``.gif``, ``.mp4`` (needs
ffmpeg) or ``.html`` (a self-contained page).
"""

from __future__ import annotations

import argparse

__all__ = ["configure", "run"]


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in px, got {text!r}") from None
    return w, h


def _positive(text: str) -> float:
    v = float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return v


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``replay`` options."""
    parser.add_argument("input", metavar="INPUT", help="PLAN.json, trajectory folder or LOG.csv")
    parser.add_argument("--out", required=True, metavar="FILE",
                        help="animation to write: .gif, .mp4 (ffmpeg) or .html")
    parser.add_argument("--swarm", metavar="SWARM", default=None,
                        help="swarm file (needed for a LOG.csv: unit type, declared faults)")
    parser.add_argument("--report", metavar="REPORT.json", default=None,
                        help="a LOG.csv's flight report: faults and events in flight")
    parser.add_argument("--fps", type=_positive, default=10.0,
                        help="video frames per second (default 10)")
    parser.add_argument("--speed", type=_positive, default=1.0, metavar="X",
                        help="flight seconds per video second (default 1)")
    parser.add_argument("--size", type=_size, default=(640, 480), metavar="WxH",
                        help="frame size, px (default 640x480)")
    parser.add_argument("--3d", dest="view_3d", action="store_true",
                        help="perspective view instead of the top view")


def run(args: argparse.Namespace) -> int:
    """Render; returns the exit status."""
    import os

    from flight.replay import load_track
    from flight.replay_draw import render

    track = load_track(args.input, swarm=args.swarm, report=args.report)
    n = render(track, args.out, fps=args.fps, speed=args.speed, size=args.size,
               view_3d=args.view_3d)
    kib = os.path.getsize(args.out) / 1024
    print(f"{args.out}: {n} frames of {track.t1 - track.t0:.1f} s of flight, "
          f"{args.size[0]}x{args.size[1]} px, {kib:.0f} KiB")
    return 0
