# Mission: the 11-unit heart of the paper's Fig. 5 flying waypoints when a whole unit fails,
# and, once that recovery is done, a rotor of another (issue 7, in-flight recovery). The swarm
# file's own fault, rotor 0 of No. 6, sits on an optimal cell (any cell is, for one failed
# rotor), so the heart takes off and flies as given. At mission time 6 s, on its first leg,
# the SITL fails No. 4 as a whole; the flight side holds, re-plans from where the heart
# stopped, flies the recovery and resumes the waypoints. At 90 s, while it hovers after the
# last waypoint, rotor 1 of No. 9 fails and the heart recovers again.
# Position numbering: the paper numbers units row by row from the top-left, 1-based
# ("No. 1, top left", "No. 3, top right" in Sec. V-A). Cell (i, j) has x growing with i and y
# with j, so the top row is the largest j. Unit uK sits at the paper's position No. K.
# Waypoints are where the heart's centre (the mean of its cell centres) goes, m.
# CM of the assembly as given: 9.9220
name: mission_heart_waypoints
unit_type: mars_quad
origin: [0.0, 0.0, 0.0]
units:
  - {id: u1, cell: [1, 3], fault: none}       # No. 1, left lobe
  - {id: u2, cell: [3, 3], fault: none}       # No. 2, right lobe
  - {id: u3, cell: [0, 2], fault: none}       # No. 3, wide row, left
  - {id: u4, cell: [1, 2], fault: none}       # No. 4: fails as a whole in flight
  - {id: u5, cell: [2, 2], fault: none}       # No. 5
  - {id: u6, cell: [3, 2], fault: [0]}        # No. 6: rotor 0 failed
  - {id: u7, cell: [4, 2], fault: none}       # No. 7, wide row, right
  - {id: u8, cell: [1, 1], fault: none}       # No. 8
  - {id: u9, cell: [2, 1], fault: none}       # No. 9: rotor 1 fails in flight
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
  geofence: [[-3.0, -3.0, 0.0], [6.0, 5.5, 3.0]]
mission:
  waypoints: [[1.8, 0.8, 1.0], [1.8, 1.6, 1.2], [1.06, 1.6, 1.0]]
  speed: 0.3
  hover: 45.0
  faults:
    - {t: 6.0, unit: u4, fault: unit}
    - {t: 90.0, unit: u9, fault: [1]}
