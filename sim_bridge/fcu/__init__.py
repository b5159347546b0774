"""The fake ArduPilot Copter's flight-controller side, sans-IO.

* ``wire`` — the MAVLink 2 dialect, a per-link codec, wire units ↔ SI (only here).
* ``params`` — the parameter set and the store behind the parameter protocol.
* ``modes`` — Copter mode numbers and their properties.
* ``rc`` — RC channels, overrides, stick normalisation, the mode switch.
* ``guided`` — SET_POSITION_TARGET_LOCAL_NED validation and frames.
* ``autopilot`` — the flight logic: arming, modes, take-off, GUIDED, landing.
* ``telemetry`` / ``streams`` — outgoing messages and per-link intervals.
* ``commands`` — the COMMAND_LONG / COMMAND_INT handler table.
* ``endpoint`` — ``FcuEndpoint``: bytes in → actions; state → bytes out; routing.
* ``state`` — the shared types (snapshot in, demand out, result codes, events).

Nothing in this package does I/O or reads a clock; the shell (``sim_bridge.server``)
moves bytes and the world (``sim_bridge.world``) supplies the vehicle state and time.
"""

from sim_bridge.fcu.endpoint import FcuEndpoint, Link
from sim_bridge.fcu.modes import CopterMode
from sim_bridge.fcu.params import ParamSpec, ParamStore, copter_param_specs
from sim_bridge.fcu.state import DemandKind, FlightDemand, VehicleSnapshot

__all__ = [
    "CopterMode",
    "DemandKind",
    "FcuEndpoint",
    "FlightDemand",
    "Link",
    "ParamSpec",
    "ParamStore",
    "VehicleSnapshot",
    "copter_param_specs",
]
