"""The transport backends, by name.

``sim`` is the SITL over Zenoh (:mod:`flight.backends.zenoh_sim`), ``cflib`` Crazyflies
through cflib (:mod:`flight.backends.cflib_backend`: ``radio://``, ``usb://`` or ``udp://``
URIs, e.g. the SITL's CRTP endpoints of ``transformars sim SWARM --crtp``) and ``mavlink``
MAVLink vehicles with PX4 conventions through pymavlink
(:mod:`flight.backends.mavlink_backend`: ``udpout:``, ``udpin:``, ``tcp:`` or serial URIs,
e.g. the SITL's endpoints of ``transformars sim SWARM --mavlink``). An unknown name raises
:class:`flight.errors.BackendUnavailableError` naming the known ones.
"""

from __future__ import annotations

from typing import Any

from flight.errors import BackendUnavailableError

__all__ = ["BACKENDS", "open_transport", "backend_names", "require_backend"]

BACKENDS: dict[str, tuple[str | None, str]] = {
    "sim": ("flight.backends.zenoh_sim", "the SITL point-mass swarm over Zenoh"),
    "cflib": ("flight.backends.cflib_backend",
              "Crazyflie radios through cflib (radio://, usb://, udp:// URIs)"),
    "mavlink": ("flight.backends.mavlink_backend",
                "MAVLink vehicles (PX4 conventions) through pymavlink"),
}
"""Backend name -> (module or None when not available yet, one-line description)."""


def backend_names() -> tuple[str, ...]:
    """Every backend name, available or not."""
    return tuple(BACKENDS)


def require_backend(backend: str) -> str:
    """The module of ``backend``; raises BackendUnavailableError if it is unknown or not
    available yet (so that a command can fail before any planning)."""
    if backend not in BACKENDS:
        raise BackendUnavailableError(
            f"unknown backend {backend!r}; the backends are {', '.join(BACKENDS)}"
        )
    module, description = BACKENDS[backend]
    if module is None:
        raise BackendUnavailableError(
            f"backend {backend!r} ({description}) is not available yet; use backend 'sim'"
        )
    return module


def open_transport(backend: str, swarm: Any, **options: Any) -> Any:
    """Create (not connect) the transport of ``backend`` for a swarm.

    Parameters
    ----------
    backend : str
        ``"sim"``, ``"cflib"`` or ``"mavlink"``.
    swarm : transformars.model.Swarm
        The loaded swarm file (unit ids, unit type, transport addresses).
    **options
        Passed to the backend's transport (for ``sim``: ``endpoint``, ``link_timeout_s``, ...).

    Returns
    -------
    flight.transport.Transport

    Raises
    ------
    BackendUnavailableError
        For an unknown backend, or one that is not available in this build yet.
    """
    import importlib

    module = require_backend(backend)

    return importlib.import_module(module).create_transport(swarm, **options)
