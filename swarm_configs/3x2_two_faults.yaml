# 3x2 rectangle with two whole-unit faults (paper Fig. 3, Sec. V-A-1).
# The paper does not say where the two faults were; we put them at No. 1 (top left) and No. 5
# (bottom middle). The assembly hovers as given, but the optimal same-shape configuration
# puts the two dead units elsewhere (both in the middle column, No. 2 and No. 5: two rows of
# three with a dead unit in each middle, CM 2.7473; the diagonal corners No. 1 and No. 6 tie
# with it), so the swarm must reconfigure. The paper's plan takes four disassembly/assembly
# steps with a minimum CM of 1.3736 (a line of three with the dead unit in the middle, in transit).
# Position numbering: the paper numbers units row by row from the top-left, 1-based
# ("No. 1, top left", "No. 3, top right" in Sec. V-A). Cell (i, j) has x growing with i and y
# with j, so the top row is the largest j. Unit uK sits at the paper's position No. K.
# CM of the assembly as given: 2.4106
name: 3x2_two_faults
unit_type: mars_quad
origin: [0.0, 0.0, 0.0]
units:
  - {id: u1, cell: [0, 1], fault: unit}       # No. 1, top left
  - {id: u2, cell: [1, 1], fault: none}       # No. 2
  - {id: u3, cell: [2, 1], fault: none}       # No. 3, top right
  - {id: u4, cell: [0, 0], fault: none}       # No. 4, bottom left
  - {id: u5, cell: [1, 0], fault: unit}       # No. 5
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
