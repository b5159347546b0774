"""Fixtures of the fault-injection tests (the private broker is the companion tests')."""

from tests.companion.conftest import private_broker

__all__ = ["private_broker"]
