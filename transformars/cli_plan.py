"""Plan the self-reconfiguration of a swarm file (Algorithms 1 and 2, or a baseline).

Prints one line per step (step, kind, units moved, path length in grid moves, the lowest CM
in transit, the system CM after the step) and the totals. Every plan is verified
independently before it is written. A TransforMARS plan that cannot be made safe is an error
(exit status 1, nothing written); a baseline's plan that fails verification is still written
with "verified": false and its violations, and the command exits with status 1.
"""

from __future__ import annotations

import argparse

from transformars.cli_args import check_output_file, number

__all__ = ["configure", "run", "add_planner_options", "format_table"]


def add_planner_options(parser: argparse.ArgumentParser) -> None:
    """The options that override the swarm file's planner section."""
    parser.add_argument("--c1", type=number(-1e6, 1e6), default=None,
                        help="weight of the squared CM deviation in (5a) (default: the "
                        "swarm file's planner.c1, else 2.0)")
    parser.add_argument("--c2", type=number(-1e6, 1e6), default=None,
                        help="weight of the A* path length in (5a), negative to penalise "
                        "long paths (default: planner.c2, else -0.1)")
    parser.add_argument("--min-cm", type=number(0.0, 1e6), default=None, dest="min_cm",
                        help="CM every piece holding a faulty unit must stay above "
                        "(default: planner.min_cm, else 0)")
    parser.add_argument("--clearance-rule", choices=("relocation", "same-row"),
                        default="relocation", dest="clearance_rule",
                        help="where blockers wait: vacant target cells (the path-clearance "
                        "relocation rule, default) or the same row outside the target")
    parser.add_argument("--vmcs-choice", choices=("algorithm1", "fewest-moves"),
                        default="algorithm1", dest="vmcs_choice",
                        help="VMCS placement: Algorithm 2 line 6's attached subassembly, else "
                        "Algorithm 1's best-CM VMCS (default), or the fewest construction "
                        "moves first")
    from transformars.cli_target import add_search_options
    from transformars.planner import PLAN_TIME_LIMIT_S

    add_search_options(parser)
    parser.add_argument("--plan-time-limit", type=number(0.1, 86400.0),
                        default=PLAN_TIME_LIMIT_S, dest="plan_time_limit", metavar="S",
                        help="bound on the reconfiguration search after the target search, s "
                        f"(default {PLAN_TIME_LIMIT_S:g}); when it runs out the command says "
                        "so and exits 1")


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``plan`` options."""
    parser.add_argument("swarm", metavar="SWARM", help="swarm file (YAML)")
    parser.add_argument("--method", choices=("transformars", "gandhi2020", "huang2025"),
                        default="transformars",
                        help="planner: transformars (default), gandhi2020 (ref [9]) or "
                        "huang2025 (ref [10])")
    parser.add_argument("--json", metavar="PLAN.json", default=None,
                        help="write the plan to this file")
    parser.add_argument("--plot", metavar="FIG.png", default=None,
                        help="draw the configuration at every step and the CM against the "
                        "step (needs matplotlib, the 'plot' extra)")
    add_planner_options(parser)


def _cm(v: float | None) -> str:
    return "-" if v is None else f"{v:.4f}"


def format_table(plan: object) -> str:
    """The step table and the totals of a plan, as text."""
    rows = [f"{'step':>4}  {'kind':<9}  {'units':<24}  {'path':>4}  {'transit CM':>10}  "
            f"{'CM after':>9}"]
    for k, s in enumerate(plan.steps, start=1):
        units = " ".join(s.units)
        rows.append(f"{k:>4}  {s.kind:<9}  {units:<24}  {s.path_length:>4}  "
                    f"{_cm(s.transit_cm):>10}  {_cm(s.cm):>9}")
    m = plan.metrics
    rows.append(f"total: {m['steps']} steps ({m['operations']} detach and attach "
                f"operations), path length {m['path_length']} grid moves, "
                f"min CM {_cm(m['min_cm'])}, mean CM {_cm(m['mean_cm'])} (after steps; "
                f"{_cm(m['mean_cm_all_states'])} over all states), "
                f"initial CM {_cm(plan.initial_cm)}, target CM {_cm(plan.target_cm)}")
    rows.append("verified: yes" if plan.verified else "verified: NO")
    return "\n".join(rows)


def run(args: argparse.Namespace) -> int:
    """Plan, print, write; returns 0, or 1 when the plan fails verification."""
    import sys

    from transformars.cli_target import limits_from_args
    from transformars.plan_io import plan_document, write_plan
    from transformars.planner import plan_swarm
    from transformars.swarmfile import load_swarm

    check_output_file(args.json, "--json")
    check_output_file(args.plot, "--plot")
    swarm = load_swarm(args.swarm)
    p = plan_swarm(swarm, method=args.method, c1=args.c1, c2=args.c2, min_cm=args.min_cm,
                   clearance_rule=args.clearance_rule, limits=limits_from_args(args),
                   vmcs_choice=args.vmcs_choice, plan_time_limit_s=args.plan_time_limit)
    print(f"{swarm.name}: {args.method} plan for {len(swarm.units)} units "
          f"({sum(swarm.faulty_mask())} faulty)")
    print(format_table(p))
    if args.json:
        write_plan(args.json, plan_document(swarm, p))
    if args.plot:
        from transformars.plot import plot_plans

        plot_plans([p], args.plot, title=swarm.name)
    if not p.verified:
        for v in p.violations:
            print(f"violation: {v}", file=sys.stderr)
        return 1
    return 0
