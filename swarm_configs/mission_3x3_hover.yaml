# Mission: the 3x3 square of the paper's Fig. 7 hovering when a whole unit fails mid-flight
# (issue 7, in-flight recovery). The swarm file's own fault, rotor 0 of No. 5 (the centre),
# already sits on an optimal cell, so the square takes off and hovers as given; at mission
# time 6 s the SITL fails No. 8 (bottom middle, the unit Fig. 7 fails) as a whole, and the
# flight side holds, re-plans from the hovering square, flies the recovery and resumes the
# hover.
# Position numbering: the paper numbers units row by row from the top-left, 1-based
# ("No. 1, top left", "No. 3, top right" in Sec. V-A). Cell (i, j) has x growing with i and y
# with j, so the top row is the largest j. Unit uK sits at the paper's position No. K.
# CM of the assembly as given: 8.1180
name: mission_3x3_hover
unit_type: mars_quad
origin: [0.0, 0.0, 0.0]
units:
  - {id: u1, cell: [0, 2], fault: none}       # No. 1, top left
  - {id: u2, cell: [1, 2], fault: none}       # No. 2
  - {id: u3, cell: [2, 2], fault: none}       # No. 3, top right
  - {id: u4, cell: [0, 1], fault: none}       # No. 4
  - {id: u5, cell: [1, 1], fault: [0]}        # No. 5, centre: rotor 0 failed
  - {id: u6, cell: [2, 1], fault: none}       # No. 6
  - {id: u7, cell: [0, 0], fault: none}       # No. 7, bottom left
  - {id: u8, cell: [1, 0], fault: none}       # No. 8, bottom middle: fails in flight
  - {id: u9, cell: [2, 0], fault: none}       # No. 9, bottom right
target: same_shape
planner: {c1: 2.0, c2: -0.1, min_cm: 0.0}
flight:
  altitude: 1.0
  max_velocity: 0.5
  max_acceleration: 1.0
  max_jerk: 2.0
  clearance: 0.05
  geofence: [[-3.0, -3.0, 0.0], [4.0, 4.0, 3.0]]
mission:
  hover: 8.0
  faults:
    - {t: 6.0, unit: u8, fault: unit}
