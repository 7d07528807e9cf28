# 11-unit heart with two faulty units (paper Fig. 5, Sec. V-A-3: arbitrary shape, multiple
# faults): the first guess at the paper's fault positions, kept for comparison; heart_11.yaml
# holds the placement inferred from the paper's step counts (see its header). Rows from the top: .X.X. / XXXXX / .XXX. / ..X.. (cells (1,3) (3,3); (0..4,2);
# (1..3,1); (2,0)). The paper does not say where the faults were; we fail No. 1 (the left lobe,
# cell (1, 3)) as a whole and rotor 1 (at 135 degrees from +x) of No. 11 (the bottom tip,
# cell (2, 0)). Both sit off the cells of the optimal same-shape configuration (CM 9.4563), so
# the swarm must reconfigure.
# Position numbering: the paper numbers units row by row from the top-left, 1-based
# ("No. 1, top left", "No. 3, top right" in Sec. V-A). Cell (i, j) has x growing with i and y
# with j, so the top row is the largest j. Unit uK sits at the paper's position No. K.
# CM of the assembly as given: 8.9255
name: heart_11_guess
unit_type: mars_quad
origin: [0.0, 0.0, 0.0]
units:
  - {id: u1, cell: [1, 3], fault: unit}       # No. 1, left lobe: faulty
  - {id: u2, cell: [3, 3], fault: none}       # No. 2, right lobe
  - {id: u3, cell: [0, 2], fault: none}       # No. 3, wide row, left
  - {id: u4, cell: [1, 2], fault: none}       # No. 4
  - {id: u5, cell: [2, 2], fault: none}       # No. 5
  - {id: u6, cell: [3, 2], fault: none}       # No. 6
  - {id: u7, cell: [4, 2], fault: none}       # No. 7, wide row, right
  - {id: u8, cell: [1, 1], fault: none}       # No. 8
  - {id: u9, cell: [2, 1], fault: none}       # No. 9
  - {id: u10, cell: [3, 1], fault: none}      # No. 10
  - {id: u11, cell: [2, 0], fault: [1]}       # No. 11, bottom tip: rotor 1 failed
target: same_shape
planner: {c1: 2.0, c2: -0.1, min_cm: 0.0}
flight:
  altitude: 1.0
  max_velocity: 0.5
  max_acceleration: 1.0
  max_jerk: 2.0
  clearance: 0.05
  geofence: [[-3.0, -3.0, 0.0], [5.0, 4.5, 3.0]]
