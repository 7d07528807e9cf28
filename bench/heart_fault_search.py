"""Which fault placements on the 11-unit heart reproduce the paper's Fig. 5 (Sec. V-A-3)?

Run:  python bench/heart_fault_search.py [--min-faults 1] [--max-faults 2] [--out FILE.csv]

The paper reports, for its heart with the path-clearance relocation rule against same-row
waiting (both TransforMARS), 8 against 11 steps and 34 against 46 unit distances, without
saying where the faults were. For every placement of one or two faulty units (a whole-unit
fault or one failed rotor, 0..3, on any of the 11 cells; with --max-faults 3 also three
whole-unit faults) this plans both rules with the default planner and prints, per
placement, the steps, the path per group (each move counted once) and per unit (every unit
of a moving group counted), and the distance to the paper's figures under each metric.
The closest placements come last; a CSV of every row goes to --out.
"""

from __future__ import annotations

import argparse
import csv
import os
from dataclasses import replace
from itertools import combinations, product

from transformars.errors import TransforMARSError
from transformars.model import Unit, effective_efficiency
from transformars.planner import plan_swarm
from transformars.swarmfile import load_swarm

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER = {"steps": (8, 11), "path": (34, 46)}
KINDS = ["unit", (0,), (1,), (2,), (3,)]


def unit_moves(p: object) -> int:
    """Path summed over the moving units (a group of three moving two cells counts 6)."""
    return sum(st.path_length * len(st.units) for st in p.steps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--min-faults", type=int, default=1)
    ap.add_argument("--max-faults", type=int, default=2)
    ap.add_argument("--out", default="heart_search.csv")
    args = ap.parse_args()
    base = load_swarm(os.path.join(ROOT, "swarm_configs", "heart_11_guess.yaml"))
    base = replace(base, flight=replace(base.flight, geofence=None))
    clean = tuple(replace(u, fault="none", efficiency=(1.0,) * 4) for u in base.units)
    rows = []
    cases = []
    for nf in range(args.min_faults, args.max_faults + 1):
        kinds = KINDS if nf <= 2 else ["unit"]
        for where in combinations(range(len(clean)), nf):
            for what in product(kinds, repeat=nf):
                cases.append(tuple(zip(where, what)))
    for case in cases:
        units = list(clean)
        for k, kind in case:
            units[k] = _faulty(units[k], kind)
        s = replace(base, units=tuple(units))
        try:
            rel = plan_swarm(s)
            row = plan_swarm(s, clearance_rule="same-row")
        except TransforMARSError as exc:
            rows.append({"faults": _label(base, case), "error": str(exc)[:80]})
            continue
        if not rel.steps:
            continue
        r = {"faults": _label(base, case), "steps_rel": len(rel.steps),
             "steps_row": len(row.steps), "group_rel": rel.path_length,
             "group_row": row.path_length, "unit_rel": unit_moves(rel),
             "unit_row": unit_moves(row)}
        for metric in ("group", "unit"):
            r[f"miss_{metric}"] = (abs(r["steps_rel"] - 8) + abs(r["steps_row"] - 11)
                                   + abs(r[f"{metric}_rel"] - 34) + abs(r[f"{metric}_row"] - 46))
        rows.append(r)
    good = [r for r in rows if "error" not in r]
    with open(args.out, "w", newline="") as fh:
        keys = ["faults", "steps_rel", "steps_row", "group_rel", "group_row", "unit_rel",
                "unit_row", "miss_group", "miss_unit", "error"]
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow(r)
    print(f"{len(cases)} placements, {len(good)} planned with both rules "
          f"({len(rows) - len(good)} refused)")
    both = [r for r in good if (r["steps_rel"], r["steps_row"]) == PAPER["steps"]]
    print(f"8 vs 11 steps: {len(both)} placements")
    for metric in ("group", "unit"):
        exact = [r for r in both if (r[f"{metric}_rel"], r[f"{metric}_row"]) == PAPER["path"]]
        print(f"  and 34 vs 46 per {metric}: {len(exact)}: "
              + ", ".join(r["faults"] for r in exact[:10]))
    for metric in ("group", "unit"):
        print(f"closest per {metric} (|steps - paper| + |path - paper| summed):")
        for r in sorted(good, key=lambda r: (r[f"miss_{metric}"], r["faults"]))[:8]:
            print(f"  {r['faults']:<32} steps {r['steps_rel']} vs {r['steps_row']}, path "
                  f"{r[metric + '_rel']} vs {r[metric + '_row']} (miss {r['miss_' + metric]})")


def _faulty(u: Unit, kind: object) -> Unit:
    fault = kind if kind == "unit" else tuple(kind)
    return replace(u, fault=fault, efficiency=effective_efficiency(fault, None, 4))


def _label(base: object, case: tuple) -> str:
    return " ".join(f"{base.units[k].id}:{'unit' if kind == 'unit' else 'r' + str(kind[0])}"
                    for k, kind in case)


if __name__ == "__main__":
    main()
