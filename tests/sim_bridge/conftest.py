"""Fixtures for the fake FCU's socket tests: the sim server in lockstep or real time."""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator
from typing import Any

from sim_bridge.server import ServerSettings, SimServer
from sim_bridge.world import WorldConfig


@contextlib.asynccontextmanager
async def running_sim(*, lockstep: bool = True, udp_out: tuple[tuple[str, int], ...] = (),
                      mqtt: tuple[str, int] | None = None, speedup: float = 1.0,
                      vehicle: str = "test", mqtt_username: str | None = None,
                      mqtt_password: str | None = None, **world: Any
                      ) -> AsyncIterator[SimServer]:
    """A SimServer on an ephemeral TCP port (no UDP, no MQTT unless asked)."""
    settings = ServerSettings(world=WorldConfig(**world), tcp=(("127.0.0.1", 0),),
                              udp_out=udp_out, mqtt=mqtt, mqtt_username=mqtt_username,
                              mqtt_password=mqtt_password, lockstep=lockstep,
                              speedup=speedup, vehicle=vehicle)
    async with SimServer(settings) as sim:
        yield sim
