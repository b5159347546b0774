"""A small asyncio MAVLink peer for the tests (a GCS or a companion), on the sim's codec.

It speaks through real sockets (TCP client or UDP) and keeps every message it receives;
``expect`` waits, with a timeout, for one matching a type and a predicate.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from typing import Any

from sim_bridge.fcu.wire import Codec

Predicate = Callable[[Any], bool]


class MavPeer:
    """A MAVLink peer: ``await MavPeer.tcp(port)``; ``send(factory(...))``; ``expect``."""

    def __init__(self, sysid: int = 255, compid: int = 190) -> None:
        self.codec = Codec(sysid, compid)
        self.f = self.codec.mav
        self.received: list[Any] = []
        self._changed = asyncio.Event()
        self._writer: asyncio.StreamWriter | None = None
        self._udp: asyncio.DatagramTransport | None = None
        self._reader_task: asyncio.Task[None] | None = None

    @classmethod
    async def tcp(cls, port: int, host: str = "127.0.0.1", **kw: Any) -> MavPeer:
        """Connect to the sim's TCP server."""
        peer = cls(**kw)
        async with asyncio.timeout(5):
            reader, writer = await asyncio.open_connection(host, port)
        peer._writer = writer
        peer._reader_task = asyncio.get_running_loop().create_task(peer._read(reader))
        return peer

    @classmethod
    async def udp_listen(cls, **kw: Any) -> tuple[MavPeer, int]:
        """Listen on an ephemeral UDP port (a GCS the sim sends to); returns the port."""
        peer = cls(**kw)
        loop = asyncio.get_running_loop()

        class Proto(asyncio.DatagramProtocol):
            def datagram_received(self, data: bytes, addr: Any) -> None:
                peer._addr = addr
                peer._feed(data)

        transport, _ = await loop.create_datagram_endpoint(Proto, local_addr=("127.0.0.1", 0))
        peer._udp = transport  # type: ignore[assignment]
        peer._addr = None
        return peer, transport.get_extra_info("sockname")[1]

    def _feed(self, data: bytes) -> None:
        msgs = self.codec.decode(data)
        if msgs:
            self.received.extend(msgs)
            self._changed.set()

    async def _read(self, reader: asyncio.StreamReader) -> None:
        while True:
            data = await reader.read(65536)
            if not data:
                return
            self._feed(data)

    def send_bytes(self, data: bytes) -> None:
        """Raw bytes to the sim."""
        if self._writer is not None:
            self._writer.write(data)
        elif self._udp is not None and self._addr is not None:
            self._udp.sendto(data, self._addr)

    def send(self, msg: Any) -> None:
        """A message built with ``peer.f.<name>_encode(...)``."""
        self.send_bytes(self.codec.encode(msg))

    def command(self, command: int, *params: float, target: int = 1) -> None:
        """COMMAND_LONG to the autopilot."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.send(self.f.command_long_encode(target, 1, command, 0, *p))

    def of_type(self, kind: str) -> list[Any]:
        """Everything of one type received so far."""
        return [m for m in self.received if m.get_type() == kind]

    async def expect(self, kind: str, pred: Predicate | None = None, *, timeout: float = 5.0,
                     since: int = 0) -> Any:
        """The first message of ``kind`` (after index ``since``) satisfying ``pred``."""
        def find() -> Any | None:
            for m in self.received[since:]:
                if m.get_type() == kind and (pred is None or pred(m)):
                    return m
            return None

        async with asyncio.timeout(timeout):
            while (found := find()) is None:
                self._changed.clear()
                await self._changed.wait()
        return found

    async def ack(self, command: int, *, timeout: float = 5.0, since: int = 0) -> int:
        """The result of the next COMMAND_ACK for ``command``."""
        msg = await self.expect("COMMAND_ACK", lambda m: m.command == command, timeout=timeout,
                                since=since)
        return int(msg.result)

    async def close(self) -> None:
        """Disconnect."""
        if self._reader_task is not None:
            self._reader_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._reader_task
        if self._writer is not None:
            self._writer.close()
            with contextlib.suppress(ConnectionError, TimeoutError):
                async with asyncio.timeout(2):
                    await self._writer.wait_closed()
        if self._udp is not None:
            self._udp.close()
