# A shape change after a fault in flight (issue 11): the healthy row of shape_healthy asked to
# become the 2x2 square on cells (1..2, 0..1); at mission time 6 s, while u4 flies to the top
# row (the first of the two steps), the SITL fails rotor 0 of u2 (the row's inner left unit,
# CM of the row of three with it 1.5750). The flight side finishes u4's move, re-plans from
# the L it then hovers in toward the requested square (not toward the L), validates the
# recovery, flies it, hovers 2 s and lands on the square's cells, u2 where the square's CM
# is best.
# Not from the paper (a shape target of issue 11); units numbered u1..u4 left to right.
# CM of the assembly as given: 3.1500
name: shape_fault_in_flight
unit_type: mars_quad
origin: [0.0, 0.0, 0.0]
units:
  - {id: u1, cell: [0, 0], fault: none}
  - {id: u2, cell: [1, 0], fault: none}       # loses rotor 0 at mission t = 6 s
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
mission:
  hover: 2.0
  faults:
    - {t: 6.0, unit: u2, fault: [0]}
