"""MAVLink endpoints of the SITL (issue 6): one emulated PX4-like vehicle per unit.

:mod:`sim_backend.mavlink.bridge` opens the UDP endpoints (127.0.0.1:14560, 14561, ... in
swarm-file order) and bridges them onto a running SITL over Zenoh;
:mod:`sim_backend.mavlink.launch` starts the SITL and the endpoints as child processes. What
the vehicle and ground sides share (ENU/NED, PX4 modes, the simulator's extensions, the ESC
numbering of the fault telemetry, the ESC_INFO message for pymavlinks that lack it) is in
:mod:`transformars.vehicle_links`, which the flight side's backend imports too;
``python -m sim_backend.mavlink`` is the command line, :mod:`sim_backend.mavlink.cli` its
options (also for ``transformars sim --mavlink``).
"""

__all__: list[str] = []
