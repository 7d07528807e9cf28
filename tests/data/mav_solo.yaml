# One MARS quad with a geodetic home, for the ground-station tests (tests/test_mavlink_gcs.py,
# tests/test_mavsdk.py). The world origin is at 52.0 N, 4.37 E, 10 m above mean sea level.
name: mav_solo
unit_type: mars_quad
origin: [0.0, 0.0, 0.0]
units:
  - {id: s, cell: [2, 1], fault: none}
mavlink:
  home: [52.0, 4.37, 10.0]
flight:
  altitude: 1.0
