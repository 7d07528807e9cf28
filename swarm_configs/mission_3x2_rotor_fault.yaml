# Mission: the 3x2 of the paper's Fig. 6 with unit No. 3 dead (as 3x2_fault_pos3.yaml), which
# first reconfigures for that fault in the air, then loses rotor 0 of No. 1 while hovering
# (mission t = 24 s) and reconfigures again (2 steps), then hovers and lands. Small enough to fly through every
# backend in the end-to-end test (tests/test_backends_e2e.py): on the CRTP and MAVLink
# endpoints the second fault reaches the flight side only as telemetry (a motor pinned at
# full command, an ESC failure report), as on real vehicles.
# Position numbering: the paper numbers units row by row from the top-left, 1-based; cell
# (i, j) has x growing with i and y with j. Unit uK sits at the paper's position No. K.
# CM of the assembly as given: 3.4264
name: mission_3x2_rotor_fault
unit_type: mars_quad
origin: [0.0, 0.0, 0.0]
units:
  - {id: u1, cell: [0, 1], fault: none}       # No. 1, top left: loses rotor 0 in flight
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
mission:
  hover: 4.0
  faults:
    - {t: 24.0, unit: u1, fault: [0]}
