# Crazyflie lab set-up: the paper's real-world experiment (Fig. 8, Sec. VI) on nine Crazyflie 2.1
# (unit type cf21, flown as a formation without physical docking). The same triangle and faults
# as triangle_9.yaml:
# 9-unit triangle, rows from the top: ..X.. / .XXX. / XXXXX (cells (2, 2); (1..3, 1);
# (0..4, 0)), with two whole-unit faults (paper Fig. 8, Sec. VI, the real-world experiment with
# nine Crazyflies). The paper does not say where the faults were; we fail No. 1 (the apex,
# cell (2, 2)) and No. 5 (bottom left corner, cell (0, 0)). Both sit off the cells of the
# optimal same-shape configuration (CM 0.0072 for cf21), so the swarm must reconfigure.
# Position numbering: the paper numbers units row by row from the top-left, 1-based
# ("No. 1, top left", "No. 3, top right" in Sec. V-A). Cell (i, j) has x growing with i and y
# with j, so the top row is the largest j. Unit uK sits at the paper's position No. K.
# The origin centres the triangle in a 4 m x 4 m lab (geofence [-2, 2] m, ceiling 2 m); one
# Crazyradio on channel 80 at 2 Mbit/s, addresses E7E7E7E701..09 (change them to your drones').
# Limits are gentle for Crazyflies: 0.8 m altitude, 0.5 m/s, 1 m/s^2, 2 m/s^3 per axis.
# CM of the assembly as given: 0.0061
name: cf21_lab
unit_type: cf21
origin: [-0.6, -0.3, 0.0]
units:
  - {id: u1, cell: [2, 2], uri: radio://0/80/2M/E7E7E7E701, fault: unit}   # No. 1, apex: faulty
  - {id: u2, cell: [1, 1], uri: radio://0/80/2M/E7E7E7E702, fault: none}   # No. 2
  - {id: u3, cell: [2, 1], uri: radio://0/80/2M/E7E7E7E703, fault: none}   # No. 3
  - {id: u4, cell: [3, 1], uri: radio://0/80/2M/E7E7E7E704, fault: none}   # No. 4
  - {id: u5, cell: [0, 0], uri: radio://0/80/2M/E7E7E7E705, fault: unit}   # No. 5, faulty
  - {id: u6, cell: [1, 0], uri: radio://0/80/2M/E7E7E7E706, fault: none}   # No. 6
  - {id: u7, cell: [2, 0], uri: radio://0/80/2M/E7E7E7E707, fault: none}   # No. 7
  - {id: u8, cell: [3, 0], uri: radio://0/80/2M/E7E7E7E708, fault: none}   # No. 8
  - {id: u9, cell: [4, 0], uri: radio://0/80/2M/E7E7E7E709, fault: none}   # No. 9
target: same_shape
planner: {c1: 2.0, c2: -0.1, min_cm: 0.0}
flight:
  altitude: 0.8
  max_velocity: 0.5
  max_acceleration: 1.0
  max_jerk: 2.0
  clearance: 0.05
  geofence: [[-2.0, -2.0, 0.0], [2.0, 2.0, 2.0]]
