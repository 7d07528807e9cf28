# Two Crazyflie 2.1 as Crazyswarm2 describes them (crazyflie/config/crazyflies.yaml,
# fileversion 3), for the Crazyswarm tests. On the sim backend the radio URIs are ignored.
fileversion: 3

robots:
  cf231:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E7E7
    initial_position: [0.0, 0.0, 0.0]
    type: cf21
  cf5:
    enabled: true
    uri: radio://0/80/2M/E7E7E7E705
    initial_position: [0.0, -0.5, 0.0]
    type: cf21
  cf6:
    enabled: false
    uri: radio://0/80/2M/E7E7E7E706
    initial_position: [0.0, -1.0, 0.0]
    type: cf21

robot_types:
  cf21:
    motion_capture:
      tracking: "librigidbodytracker"
      marker: default_single_marker
      dynamics: default
    big_quad: false
    battery:
      voltage_warning: 3.8  # V
      voltage_critical: 3.7 # V

all:
  firmware_params:
    commander:
      enHighLevel: 1
    stabilizer:
      estimator: 2
      controller: 2
