"""The fake FCU's endpoint with one link and a peer codec, back to back in memory."""

from __future__ import annotations

import dataclasses
from typing import Any

from sim_bridge.fcu.endpoint import FcuEndpoint, Link
from sim_bridge.fcu.params import ParamStore, copter_param_specs
from sim_bridge.fcu.state import resting_snapshot
from sim_bridge.fcu.wire import Codec


class Bench:
    """An endpoint, one link, and a peer codec (sysid 255 GCS by default)."""

    def __init__(self, sysid: int = 255, compid: int = 190, **params: float) -> None:
        self.fcu = FcuEndpoint(ParamStore(copter_param_specs(), params))
        self.link: Link = self.fcu.open_link("test")
        self.peer = Codec(sysid, compid)
        self.f = self.peer.mav
        self.t = 0.0
        self.inbox: list[Any] = []

    def tick(self, seconds: float, dt: float = 0.01) -> None:
        for _ in range(round(seconds / dt)):
            self.t += dt
            self.fcu.tick(dataclasses.replace(resting_snapshot(self.t), t_s=self.t))
        self.pump()

    def send(self, msg: Any) -> list[Any]:
        self.fcu.receive(self.link, self.peer.encode(msg))
        return self.pump()

    def pump(self) -> list[Any]:
        got = self.peer.decode(self.fcu.data_to_send(self.link))
        self.inbox.extend(got)
        return got

    def command(self, cmd: int, *p: float, target: int = 1) -> int | None:
        params = [float(v) for v in p] + [0.0] * (7 - len(p))
        acks = [m for m in self.send(self.f.command_long_encode(target, 1, cmd, 0, *params))
                if m.get_type() == "COMMAND_ACK" and m.command == cmd]
        return int(acks[-1].result) if acks else None

    def of_type(self, kind: str) -> list[Any]:
        return [m for m in self.inbox if m.get_type() == kind]
