"""The paper's Table I measured on a swarm file: TransforMARS against refs [9] and [10].

For each method: whether it supports the input (or the reason not), the number of steps,
the minimum and mean CM over the sequence, the total path length in grid moves, and whether
every intermediate state was controllable (the plan passed the independent verification).
Exits with status 0 when TransforMARS produced a verified plan, 1 otherwise.
"""

from __future__ import annotations

import argparse

__all__ = ["configure", "run", "compare"]


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``compare`` options."""
    from transformars.cli_plan import add_planner_options

    parser.add_argument("swarm", metavar="SWARM", help="swarm file (YAML)")
    parser.add_argument("--json", action="store_true",
                        help="print the table as JSON only: a list of rows")
    parser.add_argument("--plot", metavar="FIG.png", default=None,
                        help="draw the plans side by side (needs matplotlib)")
    add_planner_options(parser)


def compare(swarm: object, *, c1: float | None = None, c2: float | None = None,
            min_cm: float | None = None, clearance_rule: str = "relocation",
            limits: object | None = None, vmcs_choice: str = "algorithm1",
            plan_time_limit_s: float | None = 300.0) -> tuple[list[dict], list[object]]:
    """Plan ``swarm`` with every method; returns (table rows, the plans made).

    ``plan_time_limit_s`` bounds each method's reconfiguration search, s.
    """
    from transformars.errors import InfeasibleError, UnsupportedError
    from transformars.planner import METHODS, plan_swarm

    rows, plans = [], []
    for method in METHODS:
        row = {"method": method, "supported": True, "reason": None, "steps": None,
               "operations": None, "min_cm": None, "mean_cm": None,
               "mean_cm_all_states": None, "path_length": None, "safe": None}
        try:
            p = plan_swarm(swarm, method=method, c1=c1, c2=c2, min_cm=min_cm,
                           clearance_rule=clearance_rule, limits=limits,
                           vmcs_choice=vmcs_choice, plan_time_limit_s=plan_time_limit_s)
        except UnsupportedError as exc:
            row.update(supported=False, reason=str(exc))
        except InfeasibleError as exc:
            row.update(reason=str(exc), safe=False)
        else:
            m = p.metrics
            row.update(steps=m["steps"], operations=m["operations"], min_cm=m["min_cm"],
                       mean_cm=m["mean_cm"], mean_cm_all_states=m["mean_cm_all_states"],
                       path_length=m["path_length"], safe=p.verified)
            if not p.verified:
                row["reason"] = "; ".join(p.violations[:2])
            plans.append(p)
        rows.append(row)
    return rows, plans


def _f(v: float | None) -> str:
    return "-" if v is None else f"{v:.4f}"


def run(args: argparse.Namespace) -> int:
    """Print the comparison; 0 when TransforMARS gave a verified plan."""
    import json

    from transformars.cli_target import limits_from_args
    from transformars.swarmfile import load_swarm

    swarm = load_swarm(args.swarm)
    rows, plans = compare(swarm, c1=args.c1, c2=args.c2, min_cm=args.min_cm,
                          clearance_rule=args.clearance_rule, limits=limits_from_args(args),
                          vmcs_choice=args.vmcs_choice,
                          plan_time_limit_s=args.plan_time_limit)
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(f"{swarm.name}: {len(swarm.units)} units, {sum(swarm.faulty_mask())} faulty")
        print(f"{'method':<13} {'supported':<9} {'steps':>5} {'ops':>4} {'min CM':>8} "
              f"{'mean CM':>8} {'mean all':>8} {'path':>5}  all states controllable")
        for r in rows:
            sup = "yes" if r["supported"] else "no"
            safe = {True: "yes", False: "NO", None: "-"}[r["safe"]]
            steps = "-" if r["steps"] is None else str(r["steps"])
            path = "-" if r["path_length"] is None else str(r["path_length"])
            ops = "-" if r["operations"] is None else str(r["operations"])
            print(f"{r['method']:<13} {sup:<9} {steps:>5} {ops:>4} {_f(r['min_cm']):>8} "
                  f"{_f(r['mean_cm']):>8} {_f(r['mean_cm_all_states']):>8} {path:>5}  {safe}")
            if r["reason"]:
                print(f"{'':<13} {r['reason']}")
    if args.plot and plans:
        from transformars.plot import plot_plans

        plot_plans(plans, args.plot, title=swarm.name)
    ours = rows[0]
    return 0 if ours["safe"] else 1
