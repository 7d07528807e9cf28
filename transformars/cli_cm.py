"""Print the controllability margin (CM) of a swarm file's assembly.

The CM of the assembly as a whole (paper eq. 2, for a healthy assembly too) and of each
4-connected subassembly (eq. 3), in the units of u = [T (N), tau (N m)]: positive means the
piece can hover. With --json nothing but {"cm": float, "subassemblies": [{"units": [ids],
"cm": float}]} goes to stdout.
"""

from __future__ import annotations

import argparse
import json


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``cm`` options."""
    parser.add_argument("swarm", metavar="SWARM", help="swarm file (YAML)")
    parser.add_argument("--json", action="store_true", help="print JSON only")


def run(args: argparse.Namespace) -> int:
    """Compute and print the CMs; returns the exit status (0)."""
    from transformars.cm import controllability_margin, subassembly_margins
    from transformars.swarmfile import load_swarm

    swarm = load_swarm(args.swarm)
    cells, eff = swarm.cells(), swarm.efficiencies()
    whole = controllability_margin(cells, eff, swarm.unit_type)
    pieces = subassembly_margins(cells, eff, list(swarm.faulty_mask()), swarm.unit_type,
                                 faulty_only=False)
    subs = [{"units": [swarm.units[k].id for k in comp], "cm": cm} for comp, cm in pieces]
    if args.json:
        print(json.dumps({"cm": whole, "subassemblies": subs}))
        return 0
    faulty = [u.id for u in swarm.units if u.faulty]
    print(f"{swarm.name}: {len(swarm.units)} units of {swarm.unit_type.name}, "
          f"faulty: {', '.join(faulty) if faulty else 'none'}")
    print(f"CM of the assembly: {whole:.4f}{'' if whole > 0 else '  (cannot hover)'}")
    for k, sub in enumerate(subs):
        print(f"  subassembly {k}: CM {sub['cm']:.4f}  units {' '.join(sub['units'])}")
    return 0
