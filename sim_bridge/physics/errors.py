"""Errors raised by the physics core.

Exception hierarchy::

    PhysicsError                  base of everything raised here
    └── ParameterError(ValueError) a parameter set is unphysical or malformed (raised at
                                   construction, never mid-run)

Inside vectorised kernels failures are data (an outcome code per trajectory), never an
exception that would kill a whole batch.
"""


class PhysicsError(Exception):
    """Base class of physics-core errors."""


class ParameterError(PhysicsError, ValueError):
    """A parameter is out of its physical domain (negative mass, NaN gain, dt <= 0, ...)."""
