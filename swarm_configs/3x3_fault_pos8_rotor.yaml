# 3x3 square with a single rotor failure at position 8 (paper Fig. 7, solid lines, Sec. V-B-2;
# compared against Gandhi et al. 2020 [9] and Huang et al. 2025 [10]).
# Position numbering: the paper numbers units row by row from the top-left, 1-based
# ("No. 1, top left", "No. 3, top right" in Sec. V-A). Cell (i, j) has x growing with i and y
# with j, so the top row is the largest j. Unit uK sits at the paper's position No. K.
# Position 8 is the bottom-middle unit, cell (1, 0). The paper does not say which rotor failed;
# we fail rotor 2 (at 225 degrees from +x, towards -x and -y: on the assembly's outer edge;
# mars_quad rotors are at 45, 135, 225 and 315 degrees).
# CM of the assembly as given: 8.1047
name: 3x3_fault_pos8_rotor
unit_type: mars_quad
origin: [0.0, 0.0, 0.0]
units:
  - {id: u1, cell: [0, 2], fault: none}       # No. 1, top left
  - {id: u2, cell: [1, 2], fault: none}       # No. 2
  - {id: u3, cell: [2, 2], fault: none}       # No. 3, top right
  - {id: u4, cell: [0, 1], fault: none}       # No. 4
  - {id: u5, cell: [1, 1], fault: none}       # No. 5, centre
  - {id: u6, cell: [2, 1], fault: none}       # No. 6
  - {id: u7, cell: [0, 0], fault: none}       # No. 7, bottom left
  - {id: u8, cell: [1, 0], fault: [2]}        # No. 8, bottom middle: rotor 2 failed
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
