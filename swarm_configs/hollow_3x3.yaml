# 3x3 hollow square (8 units, the centre cell (1, 1) empty) with the top-left unit (No. 1)
# failed as a whole (paper Fig. 4, Sec. V-A-2). Planner weights (c1, c2) = (2, -0.1), the
# paper's green line; its black dashed line uses c1 = 4 (override planner.c1 to compare).
# Position numbering: the paper numbers units row by row from the top-left, 1-based
# ("No. 1, top left", "No. 3, top right" in Sec. V-A). Cell (i, j) has x growing with i and y
# with j, so the top row is the largest j. Unit uK sits at the paper's position No. K.
# The empty centre is not numbered: No. 4 and No. 5 are the middle row's left and right units,
# so No. 3 (top right) is cell (2, 2), the unit the paper's c1 = 4 plan uses for the VMCS.
# CM of the assembly as given: 5.7864
name: hollow_3x3
unit_type: mars_quad
origin: [0.0, 0.0, 0.0]
units:
  - {id: u1, cell: [0, 2], fault: unit}       # No. 1, top left: faulty
  - {id: u2, cell: [1, 2], fault: none}       # No. 2
  - {id: u3, cell: [2, 2], fault: none}       # No. 3, top right
  - {id: u4, cell: [0, 1], fault: none}       # No. 4, middle left
  - {id: u5, cell: [2, 1], fault: none}       # No. 5, middle right
  - {id: u6, cell: [0, 0], fault: none}       # No. 6, bottom left
  - {id: u7, cell: [1, 0], fault: none}       # No. 7
  - {id: u8, cell: [2, 0], fault: none}       # No. 8, bottom right
target: same_shape
planner: {c1: 2.0, c2: -0.1, min_cm: 0.0}
flight:
  altitude: 1.0
  max_velocity: 0.5
  max_acceleration: 1.0
  max_jerk: 2.0
  clearance: 0.05
  geofence: [[-3.0, -3.0, 0.0], [4.0, 4.0, 3.0]]
