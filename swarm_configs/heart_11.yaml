# 11-unit heart with two faulty units (paper Fig. 5, Sec. V-A-3: arbitrary shape, multiple
# faults). Rows from the top: .X.X. / XXXXX / .XXX. / ..X.. (cells (1,3) (3,3); (0..4,2);
# (1..3,1); (2,0)).
# Where the faults are is inferred, not given: the paper does not say. bench/
# heart_fault_search.py planned every placement of one or two faulty units (a whole-unit fault
# or one failed rotor on any cell, 1430 placements) and of three dead units (165), each with the
# path-clearance relocation rule and with same-row waiting, against the paper's "8 vs 11 steps,
# 34 vs 46 unit distances". Counting one group move per step and each group's path once (the
# metric of PLAN.json), only one placement gives 8 vs 11 steps: No. 3 (wide row, left end, cell
# (0, 2)) and No. 9 (the centre of the third row, cell (2, 1)) dead as whole units, this file.
# Its paths are 36 vs 46 grid moves (+27.8 %) against the paper's 34 vs 46 (+35.29 %): the
# closest match, not an exact one (no placement reproduces both figures with one metric; summed
# over the moving units they are 40 vs 50). The earlier guess (No. 1 dead, rotor 1 of No. 11
# failed: 11 vs 13 steps) is heart_11_guess.yaml.
# Position numbering: the paper numbers units row by row from the top-left, 1-based
# ("No. 1, top left", "No. 3, top right" in Sec. V-A). Cell (i, j) has x growing with i and y
# with j, so the top row is the largest j. Unit uK sits at the paper's position No. K.
# CM of the assembly as given: 7.7067 (optimal same-shape target: 8.4364)
name: heart_11
unit_type: mars_quad
origin: [0.0, 0.0, 0.0]
units:
  - {id: u1, cell: [1, 3], fault: none}       # No. 1, left lobe
  - {id: u2, cell: [3, 3], fault: none}       # No. 2, right lobe
  - {id: u3, cell: [0, 2], fault: unit}       # No. 3, wide row, left: faulty
  - {id: u4, cell: [1, 2], fault: none}       # No. 4
  - {id: u5, cell: [2, 2], fault: none}       # No. 5
  - {id: u6, cell: [3, 2], fault: none}       # No. 6
  - {id: u7, cell: [4, 2], fault: none}       # No. 7, wide row, right
  - {id: u8, cell: [1, 1], fault: none}       # No. 8
  - {id: u9, cell: [2, 1], fault: unit}       # No. 9: faulty
  - {id: u10, cell: [3, 1], fault: none}      # No. 10
  - {id: u11, cell: [2, 0], fault: none}      # No. 11, bottom tip
target: same_shape
planner: {c1: 2.0, c2: -0.1, min_cm: 0.0}
flight:
  altitude: 1.0
  max_velocity: 0.5
  max_acceleration: 1.0
  max_jerk: 2.0
  clearance: 0.05
  geofence: [[-3.0, -3.0, 0.0], [5.0, 4.5, 3.0]]
