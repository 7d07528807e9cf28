# Shape change with a dead unit (issue 11): the 9-unit triangle of the paper's Fig. 8, rows
# from the top ..X.. / .XXX. / XXXXX (cells (2, 2); (1..3, 1); (0..4, 0)), with No. 1 (the
# apex) failed as a whole unit, asked to become the 3x3 square on cells (1..3, 0..2). The
# planner builds the VMCS around the dead unit and moves the two outer corners up: 4 steps.
# `transformars fly` flies that plan from the ground and lands on the square's cells, the dead
# unit carried where the square's CM is best.
# Position numbering: the paper numbers units row by row from the top-left, 1-based; cell
# (i, j) has x growing with i and y with j. Unit uK sits at the paper's position No. K.
# CM of the assembly as given: 5.9670
name: shape_dead_unit
unit_type: mars_quad
origin: [0.0, 0.0, 0.0]
units:
  - {id: u1, cell: [2, 2], fault: unit}       # No. 1, apex: dead
  - {id: u2, cell: [1, 1], fault: none}       # No. 2
  - {id: u3, cell: [2, 1], fault: none}       # No. 3
  - {id: u4, cell: [3, 1], fault: none}       # No. 4
  - {id: u5, cell: [0, 0], fault: none}       # No. 5, bottom left
  - {id: u6, cell: [1, 0], fault: none}       # No. 6
  - {id: u7, cell: [2, 0], fault: none}       # No. 7
  - {id: u8, cell: [3, 0], fault: none}       # No. 8
  - {id: u9, cell: [4, 0], fault: none}       # No. 9, bottom right
target:
  cells: [[1, 0], [2, 0], [3, 0], [1, 1], [2, 1], [3, 1], [1, 2], [2, 2], [3, 2]]
planner: {c1: 2.0, c2: -0.1, min_cm: 0.0}
flight:
  altitude: 1.0
  max_velocity: 0.5
  max_acceleration: 1.0
  max_jerk: 2.0
  clearance: 0.05
  geofence: [[-3.0, -3.0, 0.0], [5.0, 4.0, 3.0]]
