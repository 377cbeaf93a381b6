"""Backend registry: a config string -> a lazily imported driver or simulator class.

Modelled on python-can's ``BACKENDS``: the values are ``"module:attribute"`` strings, so
importing the registry imports no device library. To add a backend, add one line to the
``kind``'s dict in :data:`BACKENDS` (driver) and, if it has one, :data:`SIMULATORS`.

    axis = create("axis", "tmcl", port="/dev/ttyACM0", screw_lead=0.002, ...)

    with start_simulator("axis", "tmcl", **cfg) as sim:      # simulate: true
        with create("axis", "tmcl", **sim.config) as axis:   # the real driver, pointed at it
            ...
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any, Literal

from hw_drivers.errors import ConfigError

__all__ = ["BACKENDS", "SIMULATORS", "SimulatorHandle", "create", "load", "start_simulator"]

Kind = Literal["axis", "force", "shape"]

BACKENDS: dict[str, dict[str, str]] = {
    "axis": {
        "canopen402": "hw_drivers.axes.canopen402:Canopen402Axis",
        "tmcl": "hw_drivers.axes.tmcl:TmclAxis",
        "zaber": "hw_drivers.axes.zaber:ZaberAxis",
    },
    "force": {
        "hid": "hw_drivers.godirect_hid:GdxForceSensor",
        "godirect": "hw_drivers.godirect_vendor:GodirectForceSensor",  # optional GPL package
    },
    "shape": {
        "fbgs_tcp": "hw_drivers.fbgs:FbgsShapeSensor",
    },
}

# A simulator factory is called with the driver config and returns a SimulatorHandle.
SIMULATORS: dict[str, dict[str, str]] = {
    "axis": {
        "canopen402": "hw_drivers.sim.canopen402_sim:start_for_config",
        "tmcl": "hw_drivers.sim.tmcl_sim:start_for_config",
        "zaber": "hw_drivers.sim.zaber_sim:start_for_config",
    },
    "force": {
        "hid": "hw_drivers.sim.gdx_sim:start_for_config",
    },
    "shape": {
        "fbgs_tcp": "hw_drivers.sim.fbgs_sim:start_for_config",
    },
}


def _lookup(table: Mapping[str, Mapping[str, str]], kind: str, backend: str, what: str) -> Any:
    if kind not in table:
        msg = f"unknown device kind {kind!r}; known: {', '.join(sorted(table))}"
        raise ConfigError(msg)
    entries = table[kind]
    if backend not in entries:
        known = ", ".join(sorted(entries)) or "none"
        msg = f"unknown {kind} {what} backend {backend!r}; known: {known}"
        raise ConfigError(msg)
    module_name, _, attr = entries[backend].partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        msg = f"{kind} backend {backend!r} needs a missing package: {exc}"
        raise ConfigError(msg) from exc
    return getattr(module, attr)


def load(kind: str, backend: str) -> type:
    """The driver class registered for ``kind``/``backend`` (imported now).

    Raises:
        ConfigError: unknown kind or backend (the message names it), or its package is
            not installed.
    """
    return _lookup(BACKENDS, kind, backend, "driver")  # type: ignore[no-any-return]


def create(kind: str, backend: str, **config: Any) -> Any:
    """Construct (not connect) the ``backend`` driver for ``kind`` with ``config``.

    Raises:
        ConfigError: unknown backend, or a bad/missing/unknown config field (named).
    """
    return load(kind, backend)(**config)


class SimulatorHandle:
    """A running simulator and the config that points the real driver at it.

    ``config`` is the driver config with the transport fields (port, channel...) replaced;
    ``device`` is the simulator object (fault injection, unplug, true state).
    A context manager; ``close()`` is safe twice.
    """

    def __init__(self, device: Any, config: dict[str, Any], closer: Callable[[], None]) -> None:
        self.device = device
        self.config = config
        self._closer: Callable[[], None] | None = closer

    def close(self) -> None:
        closer, self._closer = self._closer, None
        if closer is not None:
            closer()

    def __enter__(self) -> SimulatorHandle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def start_simulator(kind: str, backend: str, *, sim_options: Mapping[str, Any] | None = None,
                    **config: Any) -> SimulatorHandle:
    """Start the simulator for ``kind``/``backend``, sized from the driver ``config``.

    ``sim_options`` go to the simulator constructor (e.g. ``{"alerts": True}`` for Zaber).

    Raises:
        ConfigError: unknown backend or a bad driver config.
    """
    factory = _lookup(SIMULATORS, kind, backend, "simulator")
    return factory(dict(config), dict(sim_options or {}))  # type: ignore[no-any-return]
