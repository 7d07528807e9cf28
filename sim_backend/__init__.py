"""The SITL: a point-mass swarm of docking units served over Zenoh.

- :mod:`sim_backend.protocol`: the wire protocol both sides import (keys, binary messages).
- :mod:`sim_backend.world`: the physics, plain numpy arrays and a pure ``step``.
- :mod:`sim_backend.sim`: the units' firmware, scheduler and link watchdog (no I/O).
- :mod:`sim_backend.server`: the Zenoh server (``transformars sim``, ``python -m sim_backend``).
- :mod:`sim_backend.ready`: the readiness line of each kind of SITL process.
- :mod:`sim_backend.launch`: the one launcher of SITL processes (server, CRTP and MAVLink
  endpoints) as children: readiness line, free ports, bounded stop.
- :mod:`sim_backend.probe`: a minimal client for tests and benches.
- :mod:`sim_backend.crtp`, :mod:`sim_backend.mavlink`: the vehicle-protocol endpoints.

``sim_backend`` imports :mod:`transformars` (the swarm model, :mod:`transformars.vehicle_links`)
and never :mod:`flight` (``tests/test_import_graph.py``).

Nothing is imported here, so ``import sim_backend.protocol`` stays cheap.
"""
