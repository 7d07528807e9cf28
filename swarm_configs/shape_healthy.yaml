# A healthy shape change (issue 11): four healthy units in a row, cells (0..3, 0), asked to
# become the 2x2 square on cells (1..2, 0..1). No unit is faulty, so there is no VMCS: the
# two end units fly to the top row one after the other (2 steps). `transformars fly` flies
# that plan from the ground and lands on the square's cells.
# Not from the paper (a shape target of issue 11); units numbered u1..u4 left to right.
# CM of the assembly as given: 3.1500
name: shape_healthy
unit_type: mars_quad
origin: [0.0, 0.0, 0.0]
units:
  - {id: u1, cell: [0, 0], fault: none}
  - {id: u2, cell: [1, 0], fault: none}
  - {id: u3, cell: [2, 0], fault: none}
  - {id: u4, cell: [3, 0], fault: none}
target:
  cells: [[1, 0], [2, 0], [1, 1], [2, 1]]
planner: {c1: 2.0, c2: -0.1, min_cm: 0.0}
flight:
  altitude: 1.0
  max_velocity: 0.5
  max_acceleration: 1.0
  max_jerk: 2.0
  clearance: 0.05
  geofence: [[-3.0, -3.0, 0.0], [4.0, 4.0, 3.0]]
