"""What the two axis driver nodes (tendon, insertion) share besides their workers: the
parameters they take in the same sense, the checks of them, and the shutdown.

Each node still declares what differs (its backends, limits, speeds, rates, the meaning of
``invert``) and builds its own axes; see ``axis_worker.py`` for the thread per axis.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from hw_drivers.registry import SimulatorHandle

from .axis_worker import AxisWorker
from .node_support import descriptor

__all__ = ["check_axis_parameters", "close_axes", "declare_axis_parameters"]


def declare_axis_parameters(declare: Callable[[str, Any, Any], Any]) -> None:
    """Declare, through ``declare(name, default, descriptor)``, the read-only parameters of
    a lead-screw axis driver that mean the same on every axis node: the screw and encoder,
    the device link (CAN), the state watchdog, the reconnect backoff and the diagnostics
    period."""
    ro = {"read_only": True}
    declare("screw_lead", 0.002, descriptor(
        "Lead-screw travel per revolution [m]", fmin=1e-6, fmax=0.1, **ro))
    declare("counts_per_rev", 4000, descriptor(
        "Device counts per motor revolution", imin=1, imax=2**31 - 1, **ro))
    declare("gear_ratio", 1.0, descriptor(
        "Motor revolutions per screw revolution", fmin=1e-3, fmax=1e3, **ro))
    declare("timeout", 0.5, descriptor(
        "One device request/reply [s]", fmin=0.01, fmax=10.0, **ro))
    declare("can_interface", "socketcan", descriptor(
        "python-can interface (canopen402)", **ro))
    declare("can_channel", "can0", descriptor("python-can channel (canopen402)", **ro))
    declare("heartbeat_period", 0.1, descriptor(
        "CANopen heartbeat producer time [s], 0 = off (canopen402)", fmin=0.0, fmax=10.0,
        **ro))
    declare("tpdo_period", 0.02, descriptor(
        "Event timer of the drive's state TPDOs [s], set at connect; 0 = the drive's own "
        "(canopen402). The state is read at the loop rate: faster TPDOs only cost CPU",
        fmin=0.0, fmax=0.049, **ro))
    declare("state_timeout", 0.5, descriptor(
        "Axis state watchdog: no state for this long is an ERROR [s]", fmin=0.01,
        fmax=10.0, **ro))
    declare("reconnect_delay", 0.2, descriptor(
        "First reconnect backoff delay [s]", fmin=0.01, fmax=60.0, **ro))
    declare("reconnect_max_delay", 5.0, descriptor(
        "Largest reconnect backoff delay [s]", fmin=0.01, fmax=600.0, **ro))
    declare("diagnostics_period", 1.0, descriptor(
        "/diagnostics publish period [s]", fmin=0.01, fmax=60.0, **ro))


def check_axis_parameters(p: dict[str, Any], backends: Sequence[str]) -> None:
    """What the descriptors' ranges cannot say. Raises: ValueError naming the parameter."""
    if p["backend"] not in backends:
        msg = f"backend must be one of {', '.join(backends)}, got {p['backend']!r}"
        raise ValueError(msg)
    if p["min_state_rate"] > p["rate"]:  # a WARN forever
        msg = (f"min_state_rate ({p['min_state_rate']:g} Hz) must not exceed rate "
               f"({p['rate']:g} Hz), the rate the joint states are published at")
        raise ValueError(msg)
    if p["reconnect_delay"] > p["reconnect_max_delay"]:
        msg = "reconnect_delay must be <= reconnect_max_delay"
        raise ValueError(msg)


def close_axes(workers: Sequence[AxisWorker], simulators: Sequence[SimulatorHandle],
               inputs: Any = None) -> None:
    """An axis driver's shutdown: no more inputs (``inputs.stop()``), every axis told to stop
    at once (each worker sends its stop command and closes its driver on its way out), the
    workers joined, then the simulators closed."""
    if inputs is not None:
        inputs.stop()
    for worker in workers:
        worker.signal_stop()
    for worker in workers:
        worker.shutdown()
    for sim in simulators:
        sim.close()
