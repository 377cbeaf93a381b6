"""Linear-axis drivers (tendon lead screws, insertion actuator), one module per protocol.

Import a backend module directly or go through :func:`hw_drivers.registry.create`; this
package imports no device library itself.
"""

from hw_drivers.axes.base import AxisConfig, SerialAxisConfig
from hw_drivers.axes.motion import TrapezoidAxisModel, move_time

__all__ = ["AxisConfig", "SerialAxisConfig", "TrapezoidAxisModel", "move_time"]
