# 3x2 rectangle with one whole-unit fault at position 3 (paper Fig. 6, Sec. V-B-1, the
# comparison with Huang et al. 2025 [10]).
# Position numbering: the paper numbers units row by row from the top-left, 1-based
# ("No. 1, top left", "No. 3, top right" in Sec. V-A). Cell (i, j) has x growing with i and y
# with j, so the top row is the largest j. Unit uK sits at the paper's position No. K.
# Position 3 is the top-right unit, cell (2, 1).
# CM of the assembly as given: 3.4264
name: 3x2_fault_pos3
unit_type: mars_quad
origin: [0.0, 0.0, 0.0]
units:
  - {id: u1, cell: [0, 1], fault: none}       # No. 1, top left
  - {id: u2, cell: [1, 1], fault: none}       # No. 2
  - {id: u3, cell: [2, 1], fault: unit}       # No. 3, top right: faulty
  - {id: u4, cell: [0, 0], fault: none}       # No. 4, bottom left
  - {id: u5, cell: [1, 0], fault: none}       # No. 5
  - {id: u6, cell: [2, 0], fault: none}       # No. 6, bottom right
target: same_shape
planner: {c1: 2.0, c2: -0.1, min_cm: 0.0}
flight:
  altitude: 1.0
  max_velocity: 0.5
  max_acceleration: 1.0
  max_jerk: 2.0
  clearance: 0.05
  geofence: [[-3.0, -3.0, 0.0], [4.0, 3.5, 3.0]]
