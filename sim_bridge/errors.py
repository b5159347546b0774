"""Errors of the fake-FCU shell (``sim_bridge`` outside the physics core).

Exception hierarchy::

    SimBridgeError          base of everything raised here
    └── ConfigError         settings the sim cannot run with (bad option, port in use)

Peer input never raises: malformed MAVLink and refused commands are counted, and the
physics core's own ``ParameterError`` is turned into ``ConfigError`` at start-up or a
refused PARAM_SET at run time.
"""


class SimBridgeError(Exception):
    """Base of the sim shell's errors."""


class ConfigError(SimBridgeError):
    """Settings the sim cannot run with."""
