"""Does a higher controllability margin track better? Rigid-body SITL, the same seeded gusts.

Pieces of mars_quad units whose CM spans about 0.3 to 9 (faulty and healthy) each start in
hover at 1 m, hold it for 4 s, fly a 1 m move along x in 1.6 s (a smooth 7th-order go-to) and
hold again for 3.5 s, under the same wind: a 0.5 m/s mean along x plus a seeded gust of
1.5 m/s per axis (Ornstein-Uhlenbeck, 1 s correlation), 500 Hz physics. Printed per piece: CM,
RMS position error of the centre of mass against its setpoint (hover and move), worst tilt
(|roll| + |pitch|), the time some live rotor's command sat at full thrust, and whether the
piece stayed up.

    python bench/cm_vs_tracking.py
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from sim_backend import world as W
from sim_backend.control import allocate
from sim_backend.protocol import Mode
from transformars.cm import controllability_margin
from transformars.model import MARS_QUAD, Swarm, Unit

DT = 0.002
HOVER_S, MOVE_S, SETTLE_S = 4.0, 1.6, 3.5
WIND, GUST, SEED = (0.5, 0.0, 0.0), 1.5, 11
SQ3 = [(i, j) for i in range(3) for j in range(3)]  # unit k at cell (k // 3, k % 3)

PIECES = [  # (name, cells, dead unit indices)
    ("2x2, dead corner", [(0, 0), (1, 0), (0, 1), (1, 1)], (0,)),
    ("1x1", [(0, 0)], ()),
    ("1x3, dead middle", [(0, 0), (1, 0), (2, 0)], (1,)),
    ("1x2", [(0, 0), (1, 0)], ()),
    ("2x2", [(0, 0), (1, 0), (0, 1), (1, 1)], ()),
    ("3x2, dead corner", [(i, j) for i in range(3) for j in range(2)], (0,)),
    ("1x3", [(0, 0), (1, 0), (2, 0)], ()),
    ("3x2", [(i, j) for i in range(3) for j in range(2)], ()),
    ("3x3, dead corner and edge", SQ3, (0, 1)),
    ("3x3, dead adjacent corners", SQ3, (0, 2)),
    ("3x3, dead centre and corner", SQ3, (4, 0)),
    ("3x3, dead opposite corners", SQ3, (0, 8)),
    ("3x3, dead corner", SQ3, (0,)),
    ("3x3, dead edge", SQ3, (1,)),
    ("3x3, dead centre", SQ3, (4,)),
    ("3x3", SQ3, ()),
]
"""Pieces of 1 to 9 units; the nine 3x3 pieces differ only in where their dead units are, so
among them the CM is the one thing that changes."""


def hovering_world(cells, dead) -> W.World:
    ut = MARS_QUAD
    units = tuple(Unit(id=f"u{k}", cell=c, fault="unit" if k in dead else "none",
                       efficiency=(0.0,) * 4 if k in dead else (1.0,) * 4)
                  for k, c in enumerate(cells))
    cfg = W.WorldConfig(physics="rigid", dt=DT, wind=WIND, gust=GUST, seed=SEED)
    w = W.make_world(Swarm(name="bench", unit_type=ut, units=units), cfg)
    n = w.n_units
    bpos = w.bpos.copy()
    bpos[:, 2] = 1.0
    w = replace(W.set_mode(w, np.arange(n), Mode.HOVER, armed=True), bpos=bpos)
    goal = np.zeros((n, 4))
    goal[:, :3] = W.unit_positions(w)
    w = W.set_hold(w, np.arange(n), goal)
    cols = (w.rcol * w.known[:, :, None]).reshape(-1, 4)
    f = allocate(np.array([[n * ut.weight, 0, 0, 0]]), cols, np.zeros(len(cols), dtype=int),
                 ut.max_rotor_thrust)
    return replace(w, motor=f.reshape(n, -1))


def fly(cells, dead) -> dict:
    w = hovering_world(cells, dead)
    n = w.n_units
    fmax = MARS_QUAD.max_rotor_thrust
    live = w.eff > 0
    err2 = {"hover": [], "move": []}
    tilt, sat, up = 0.0, 0.0, True
    total = HOVER_S + MOVE_S + SETTLE_S
    for k in range(int(round(total / DT))):
        t = k * DT
        if abs(t - HOVER_S) < DT / 2:
            p0 = np.zeros((n, 4))
            p0[:, :3] = W.unit_positions(w)
            coef = np.stack([W.smooth_piece(p, p + (1.0, 0.0, 0.0, 0.0), MOVE_S) for p in p0])
            w = W.start_plan(w, np.arange(n), coef[:, None], np.full((n, 1), MOVE_S),
                             Mode.GO_TO)
        w, _ = W.step(w)
        # the centre of mass against the body's setpoint (the mean of its units')
        e = np.linalg.norm(w.bpos[0] - w.sp[:, :3].mean(axis=0))
        err2["hover" if t < HOVER_S else "move"].append(float(e**2))
        tilt = max(tilt, float(np.abs(W.attitudes(w)[:, :2]).sum(axis=1).max()))
        sat += DT * bool(((w.cmd >= fmax - 1e-9) & live).any())
        if (w.mode == Mode.CRASHED).any() or (w.mode == Mode.FALLING).any():
            up = False
            break
    return {"rms_hover": float(np.sqrt(np.mean(err2["hover"]))),
            "rms_move": float(np.sqrt(np.mean(err2["move"]))) if err2["move"] else float("nan"),
            "tilt": tilt, "sat": sat, "up": up, "t": (k + 1) * DT}


def main() -> None:
    t0 = time.perf_counter()
    print(f"rigid-body SITL, {1 / DT:.0f} Hz; wind {WIND} m/s mean, gust {GUST} m/s "
          f"(seed {SEED}); hover {HOVER_S} s, 1 m move in {MOVE_S} s, hold {SETTLE_S} s")
    print("| piece | units | CM | RMS error hover (m) | RMS error move (m) | worst tilt (rad) "
          "| rotor saturation (s) | stayed up |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    rows = []
    for name, cells, dead in PIECES:
        eff = np.ones((len(cells), 4))
        eff[list(dead)] = 0.0
        cm = float(controllability_margin(cells, eff, MARS_QUAD))
        r = fly(cells, dead)
        rows.append((cm, r))
        up = "yes" if r["up"] else f"no (fell at {r['t']:.1f} s)"
        print(f"| {name} | {len(cells)} | {cm:.3f} | {r['rms_hover']:.4f} | {r['rms_move']:.4f} "
              f"| {r['tilt']:.3f} | {r['sat']:.2f} | {up} |", flush=True)
    cms = np.array([c for c, _ in rows])
    from scipy.stats import spearmanr

    for label, pick in (("all pieces that stayed up", lambda k: True),
                        ("the 3x3 pieces (same units, dead ones moved)",
                         lambda k: len(PIECES[k][1]) == 9)):
        sel = [k for k in range(len(rows)) if pick(k) and rows[k][1]["up"]]
        if len(sel) < 3:
            continue
        c = [rows[k][0] for k in sel]
        out = []
        for key in ("rms_hover", "rms_move", "tilt", "sat"):
            vals = [rows[k][1][key] for k in sel]
            spread = max(vals) - min(vals)
            rho = spearmanr(c, vals).statistic if spread > 1e-6 * max(1.0, max(vals)) else 0.0
            out.append(f"{key} {rho:+.2f}")
        print(f"Spearman rank correlation with CM, {label} ({len(sel)}): {', '.join(out)} "
              f"(negative: a higher CM does better; 0: no spread)")
    print(f"CM span {cms.min():.3f} .. {cms.max():.3f}; {time.perf_counter() - t0:.0f} s wall")


if __name__ == "__main__":
    main()
