# The Crazyflie lab set-up of swarm_configs/cf21_lab.yaml (nine Crazyflie 2.1, two whole-unit
# faults), addressed over cflib's udp:// driver instead of the radio: unit k of the file is
# udp://127.0.0.1:19850+k, the SITL's CRTP endpoints (`transformars sim FILE --crtp`, or
# `python -m sim_backend.crtp FILE --connect ...` beside a SITL). Everything else is the lab file.
name: cf_lab_udp
unit_type: cf21
origin: [-0.6, -0.3, 0.0]
units:
  - {id: u1, cell: [2, 2], uri: udp://127.0.0.1:19850, fault: unit}   # No. 1, apex: faulty
  - {id: u2, cell: [1, 1], uri: udp://127.0.0.1:19851, fault: none}   # No. 2
  - {id: u3, cell: [2, 1], uri: udp://127.0.0.1:19852, fault: none}   # No. 3
  - {id: u4, cell: [3, 1], uri: udp://127.0.0.1:19853, fault: none}   # No. 4
  - {id: u5, cell: [0, 0], uri: udp://127.0.0.1:19854, fault: unit}   # No. 5, faulty
  - {id: u6, cell: [1, 0], uri: udp://127.0.0.1:19855, fault: none}   # No. 6
  - {id: u7, cell: [2, 0], uri: udp://127.0.0.1:19856, fault: none}   # No. 7
  - {id: u8, cell: [3, 0], uri: udp://127.0.0.1:19857, fault: none}   # No. 8
  - {id: u9, cell: [4, 0], uri: udp://127.0.0.1:19858, fault: none}   # No. 9
target: same_shape
planner: {c1: 2.0, c2: -0.1, min_cm: 0.0}
flight:
  altitude: 0.8
  max_velocity: 0.5
  max_acceleration: 1.0
  max_jerk: 2.0
  clearance: 0.05
  geofence: [[-2.0, -2.0, 0.0], [2.0, 2.0, 2.0]]
