"""What both ends of a vehicle link agree on: the ground side and the vehicle (real or emulated).

A vehicle protocol has two sides in this project: the flight side's hardware backends
(:mod:`flight.backends.mavlink_backend`, :mod:`flight.backends.cflib_backend`), which also fly
real vehicles, and the SITL's emulated vehicles (:mod:`sim_backend.mavlink`,
:mod:`sim_backend.crtp`). The facts both sides need live here, in the lowest layer, so that
neither side imports the other and real-hardware code never imports the simulator:

- :mod:`transformars.vehicle_links.mavlink`: ENU/NED frames, PX4 modes and parameters, ESC
  failure flags, and the simulator's MAVLink extensions (dock and fault-injection command
  numbers, named values, event texts). Pure Python.
- :mod:`transformars.vehicle_links.esc_info`: the pymavlink definition of ``ESC_INFO``
  (imports pymavlink; registers the message on import).
- :mod:`transformars.vehicle_links.crtp`: the Crazyflie facts both the emulated firmware and
  the cflib backend rely on (trajectory memory and piece size, motor log, supervisor bits).

Nothing is imported here, so ``import transformars.vehicle_links.mavlink`` stays cheap.
"""
