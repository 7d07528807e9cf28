"""The SITL: a point-mass swarm of docking units served over Zenoh.

- :mod:`sim_backend.protocol`: the wire protocol both sides import (keys, binary messages).
- :mod:`sim_backend.world`: the physics, plain numpy arrays and a pure ``step``.
- :mod:`sim_backend.sim`: the units' firmware, scheduler and link watchdog (no I/O).
- :mod:`sim_backend.server`: the Zenoh server (``transformars sim``, ``python -m sim_backend``).
- :mod:`sim_backend.probe`: a minimal client for tests and benches.

Nothing is imported here, so ``import sim_backend.protocol`` stays cheap.
"""
