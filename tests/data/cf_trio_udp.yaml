# Three Crazyflie 2.1 in a row, addressed over cflib's udp:// driver (the SITL's CRTP bridge,
# `transformars sim ... --crtp`, ports 19850.. in file order). Used by the cflib backend tests
# (which rewrite the ports to free ones) and as a small end-to-end example.
name: cf_trio_udp
unit_type: cf21
origin: [0.0, 0.0, 0.0]
units:
  - {id: c1, cell: [0, 0], uri: udp://127.0.0.1:19850}
  - {id: c2, cell: [1, 0], uri: udp://127.0.0.1:19851}
  - {id: c3, cell: [2, 0], uri: udp://127.0.0.1:19852}
target: same_shape
flight:
  altitude: 0.5
  max_velocity: 0.5
  max_acceleration: 1.0
  max_jerk: 2.0
  clearance: 0.05
  geofence: [[-2.0, -2.0, 0.0], [3.0, 2.0, 2.0]]
