# 9-unit triangle, rows from the top: ..X.. / .XXX. / XXXXX (cells (2, 2); (1..3, 1);
# (0..4, 0)), with two whole-unit faults (paper Fig. 8, Sec. VI, the real-world experiment with
# nine Crazyflies). The paper does not say where the faults were; we fail No. 1 (the apex,
# cell (2, 2)) and No. 5 (bottom left corner, cell (0, 0)). Both sit off the cells of the
# optimal same-shape configuration (CM 6.1608 for mars_quad), so the swarm must reconfigure.
# Position numbering: the paper numbers units row by row from the top-left, 1-based
# ("No. 1, top left", "No. 3, top right" in Sec. V-A). Cell (i, j) has x growing with i and y
# with j, so the top row is the largest j. Unit uK sits at the paper's position No. K.
# CM of the assembly as given: 5.2441
name: triangle_9
unit_type: mars_quad
origin: [0.0, 0.0, 0.0]
units:
  - {id: u1, cell: [2, 2], fault: unit}       # No. 1, apex: faulty
  - {id: u2, cell: [1, 1], fault: none}       # No. 2
  - {id: u3, cell: [2, 1], fault: none}       # No. 3
  - {id: u4, cell: [3, 1], fault: none}       # No. 4
  - {id: u5, cell: [0, 0], fault: unit}       # No. 5, bottom left: faulty
  - {id: u6, cell: [1, 0], fault: none}       # No. 6
  - {id: u7, cell: [2, 0], fault: none}       # No. 7
  - {id: u8, cell: [3, 0], fault: none}       # No. 8
  - {id: u9, cell: [4, 0], fault: none}       # No. 9, bottom right
target: same_shape
planner: {c1: 2.0, c2: -0.1, min_cm: 0.0}
flight:
  altitude: 1.0
  max_velocity: 0.5
  max_acceleration: 1.0
  max_jerk: 2.0
  clearance: 0.05
  geofence: [[-3.0, -3.0, 0.0], [5.0, 4.0, 3.0]]
