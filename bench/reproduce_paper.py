"""Our counterparts of the paper's comparisons (Sec. IV), next to the paper's figures.

Run:  /work/venv/bin/python bench/reproduce_paper.py

Each line prints what the paper reports and what this implementation measures on our
scenario files (swarm_configs/). Both counts are printed: steps (one group move each, as
PLAN.json counts them) and operations (detach and attach counted separately, two per step);
and both means: ``mean_cm`` (after every step) and ``mean_cm_all_states`` (the paper's:
the initial CM, every transit CM and every after-step CM). The paper does not give its fault
positions for every figure, so the numbers are counterparts, not replications; percentages
are (ours - theirs) / |theirs|.
"""

from __future__ import annotations

import os

from transformars.planner import plan_swarm
from transformars.swarmfile import load_swarm

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def load(name):
    return load_swarm(os.path.join(ROOT, "swarm_configs", name))


def pct(ours, theirs):
    return 100.0 * (ours - theirs) / abs(theirs)


def row(label, paper, ours):
    print(f"  {label:<44} paper: {paper:<26} ours: {ours}")


def summary(p):
    m = p.metrics
    return (f"{m['steps']} steps ({m['operations']} operations), min CM {m['min_cm']:.4f}, "
            f"mean CM {m['mean_cm']:.4f} after steps / {m['mean_cm_all_states']:.4f} all "
            f"states, path {m['path_length']}, {'verified' if p.verified else 'NOT verified'}")


def means(label, paper, ours, theirs):
    """The mean-CM comparison under both definitions."""
    row(label, paper, f"{pct(ours.mean_cm_all_states, theirs.mean_cm_all_states):+.2f} % "
        f"over all states, {pct(ours.mean_cm, theirs.mean_cm):+.2f} % after steps")


def counts(label, paper, ours, theirs):
    """The step comparison: steps and operations (the same ratio; both printed)."""
    row(label, paper, f"{pct(len(ours.steps), len(theirs.steps)):+.2f} % "
        f"({len(ours.steps)} vs {len(theirs.steps)} steps, {ours.operations} vs "
        f"{theirs.operations} operations)")


def fill_scores(swarm, plan):
    """Objective (5a) of every candidate for the first VMCS cell the plan fills, for c1 = 2
    and c1 = 4: why the weight does not change the choice."""
    from transformars.engine import World

    first = next((st for st in plan.steps if st.kind == "vmcs"), None)
    if first is None:
        return
    cell = first.path[-1]
    w = World([tuple(int(v) for v in c) for c in swarm.cells()], list(swarm.faulty_mask()),
              swarm.efficiencies(), swarm.unit_type, swarm.planner.min_cm)
    vmcs_units = set(plan.vmcs[0].units)
    print(f"    (5a) for VMCS cell {list(cell)} (target CM {plan.target_cm:.4f}, c2 = "
          f"{swarm.planner.c2}):")
    print(f"    {'unit':<5} {'A* L':>4} {'CM after detaching':>18} {'c1=2':>7} {'c1=4':>7}")
    for k, uid in enumerate(swarm.ids):
        if w.faulty[k] or (uid in vmcs_units and uid not in first.units):
            continue
        c = w.cells[k]
        path = w.path_for([k], {(cell[0] - c[0], cell[1] - c[1])})
        if path is None:
            continue
        cm = w.transit([k])
        d = cm - plan.target_cm
        scores = [c1 * d * d - swarm.planner.c2 * path.length for c1 in (2.0, 4.0)]
        mark = "  <- chosen" if uid in first.units else ""
        print(f"    {uid:<5} {path.length:>4} {cm:>18.4f} {scores[0]:>7.3f} {scores[1]:>7.3f}"
              f"{mark}")


def main():
    print("Fig. 3: 3x2 with two whole-unit faults (3x2_two_faults.yaml)")
    p = plan_swarm(load("3x2_two_faults.yaml"))
    row("steps", "4", f"{len(p.steps)} ({p.operations} operations)")
    row("minimum CM over the sequence", "1.3736", f"{p.min_cm:.4f}")

    print("Fig. 6: 3x2 with a fault at position 3, against [10] (3x2_fault_pos3.yaml)")
    s = load("3x2_fault_pos3.yaml")
    ours, ref10 = plan_swarm(s), plan_swarm(s, method="huang2025")
    row("steps, ours vs [10]", "same", f"{len(ours.steps)} vs {len(ref10.steps)} steps, "
        f"{ours.operations} vs {ref10.operations} operations")
    means("mean CM, ours vs [10]", "-11.52 %", ours, ref10)
    print(f"    ours: {summary(ours)}\n    [10]: {summary(ref10)}")

    for variant, name in (("rotor", "3x3_fault_pos8_rotor.yaml"),
                          ("unit", "3x3_fault_pos8_unit.yaml")):
        print(f"Fig. 7: 3x3 with a {variant} fault at position 8 ({name})")
        s = load(name)
        ours = plan_swarm(s)
        ref9 = plan_swarm(s, method="gandhi2020")
        ref10 = plan_swarm(s, method="huang2025")
        means("mean CM vs [9]", "+78.03 % (up to)", ours, ref9)
        means("mean CM vs [10]", "-20.50 %", ours, ref10)
        counts("steps vs [10]", "+16.67 %", ours, ref10)
        counts("steps vs [9]", "-36.36 %", ours, ref9)
        print(f"    ours: {summary(ours)}\n    [9]:  {summary(ref9)}\n    [10]: {summary(ref10)}")

    print("Fig. 4: 3x3 hollow square, c1 = 2 against c1 = 4 (hollow_3x3.yaml, c2 = -0.1)")
    s = load("hollow_3x3.yaml")
    a, b = plan_swarm(s, c1=2.0, c2=-0.1), plan_swarm(s, c1=4.0, c2=-0.1)
    row("mean CM, c1=2 vs c1=4", "c1=4 higher", f"{a.mean_cm:.4f} vs {b.mean_cm:.4f}")
    row("steps, c1=2 vs c1=4", "c1=4 fewer", f"{len(a.steps)} vs {len(b.steps)}")
    fill_scores(s, a)

    print("Fig. 5: 11-unit heart with and without the relocation rule (heart_11.yaml)")
    s = load("heart_11.yaml")
    rel, row_rule = plan_swarm(s), plan_swarm(s, clearance_rule="same-row")
    row("steps, relocation vs same-row", "8 vs 11", f"{len(rel.steps)} vs {len(row_rule.steps)}"
        f" ({rel.operations} vs {row_rule.operations} operations)")
    row("path length, relocation vs same-row (per group)", "34 vs 46",
        f"{rel.path_length} vs {row_rule.path_length}")

    def unit_moves(p: object) -> int:  # every unit of a moving group counted
        return sum(st.path_length * len(st.units) for st in p.steps)

    row("unit distances, relocation vs same-row (per unit)", "34 vs 46",
        f"{unit_moves(rel)} vs {unit_moves(row_rule)}")
    print(f"    relocation: {summary(rel)}\n    same-row:   {summary(row_rule)}")

    print("Fig. 8: 9-unit triangle with two faulty units (triangle_9.yaml)")
    p = plan_swarm(load("triangle_9.yaml"))
    row("steps (the paper's figure names Steps 2-10)", "10", str(len(p.steps)))
    print(f"    ours: {summary(p)}")


if __name__ == "__main__":
    main()
