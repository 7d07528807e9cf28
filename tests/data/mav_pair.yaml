# Two MARS quads side by side (one docked body at start), for the MAVLink backend tests.
# No uri: the units get udpout:127.0.0.1:14560 + k (the tests pass another base port).
name: mav_pair
unit_type: mars_quad
origin: [0.0, 0.0, 0.0]
units:
  - {id: a, cell: [0, 0], fault: none}
  - {id: b, cell: [1, 0], fault: none}
target: same_shape
flight:
  altitude: 0.5
  geofence: [[-2.0, -2.0, 0.0], [3.0, 2.0, 2.0]]
