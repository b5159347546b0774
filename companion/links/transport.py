"""Byte transports for the MAVLink link: TCP client, UDP in/out, serial (asyncio).

A transport only moves bytes: ``await read()`` returns the next chunk (raises
:class:`LinkClosedError` when the peer is gone), ``write(data)`` queues bytes without ever
blocking the event loop (it returns False and drops them when the link is congested or
has no peer yet), ``close()`` releases it. The MAVLink endpoint on top is transport-agnostic,
so tests can swap a transport for an in-memory pair.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Any, Protocol

from companion.errors import LinkClosedError, LinkError
from companion.links.url import LinkKind, MavlinkUrl

__all__ = ["MAX_WRITE_BUFFER_BYTES", "Transport", "open_transport"]

MAX_WRITE_BUFFER_BYTES = 16384
"""A link holding more unsent bytes than this is congested: new writes are dropped (a
stale setpoint queued behind others is worse than a missing one)."""
_QUEUE_CHUNKS = 512
_READ_SIZE = 4096


class Transport(Protocol):
    """What the MAVLink link needs from a transport."""

    description: str

    async def read(self) -> bytes:
        """Next chunk of received bytes (LinkClosedError when the peer is gone)."""
        ...

    def write(self, data: bytes) -> bool:
        """Queue ``data``; False if dropped (congested, closed, no peer)."""
        ...

    async def close(self) -> None:
        """Release the transport."""
        ...


class _ChunkQueue:
    """Bounded queue of received chunks; the oldest are dropped when it is full."""

    def __init__(self) -> None:
        self.queue: asyncio.Queue[bytes | None] = asyncio.Queue(maxsize=_QUEUE_CHUNKS)
        self.dropped = 0

    def put(self, item: bytes | None) -> None:
        if self.queue.full():
            with contextlib.suppress(asyncio.QueueEmpty):
                self.queue.get_nowait()
                self.dropped += 1
        self.queue.put_nowait(item)

    async def get(self) -> bytes:
        item = await self.queue.get()
        if item is None:
            raise LinkClosedError("link closed")
        return item


class TcpTransport:
    """TCP client (ArduPilot SITL, routers, the fake FCU)."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                 description: str) -> None:
        self._reader = reader
        self._writer = writer
        self.description = description

    async def read(self) -> bytes:
        try:
            data = await self._reader.read(_READ_SIZE)
        except (ConnectionError, OSError) as exc:
            raise LinkClosedError(f"{self.description}: {exc}") from exc
        if not data:
            raise LinkClosedError(f"{self.description}: closed by peer")
        return data

    def write(self, data: bytes) -> bool:
        transport = self._writer.transport
        if transport.is_closing() or transport.get_write_buffer_size() > MAX_WRITE_BUFFER_BYTES:
            return False
        self._writer.write(data)
        return True

    async def close(self) -> None:
        self._writer.close()
        with contextlib.suppress(ConnectionError, OSError, TimeoutError):
            async with asyncio.timeout(1.0):
                await self._writer.wait_closed()


class _Datagrams(asyncio.DatagramProtocol):
    def __init__(self, chunks: _ChunkQueue) -> None:
        self.chunks = chunks
        self.peer: Any = None

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.peer = addr
        self.chunks.put(data)

    def error_received(self, exc: Exception) -> None:   # ICMP unreachable etc.: not fatal
        pass

    def connection_lost(self, exc: Exception | None) -> None:
        self.chunks.put(None)


class UdpTransport:
    """UDP: ``udpin`` listens and answers the last sender; ``udpout`` sends to a peer."""

    def __init__(self, transport: asyncio.DatagramTransport, protocol: _Datagrams,
                 chunks: _ChunkQueue, description: str, fixed_peer: Any = None) -> None:
        self._transport = transport
        self._protocol = protocol
        self._chunks = chunks
        self._fixed_peer = fixed_peer
        self.description = description

    async def read(self) -> bytes:
        return await self._chunks.get()

    def write(self, data: bytes) -> bool:
        peer = self._fixed_peer or self._protocol.peer
        if peer is None or self._transport.is_closing():
            return False
        buffered = getattr(self._transport, "get_write_buffer_size", lambda: 0)()
        if buffered > MAX_WRITE_BUFFER_BYTES:
            return False
        if self._fixed_peer is not None:
            self._transport.sendto(data)            # connected socket: no address
        else:
            self._transport.sendto(data, peer)
        return True

    async def close(self) -> None:
        self._transport.close()


class SerialTransport:
    """Serial device through pyserial, non-blocking, driven by the event loop's reader."""

    def __init__(self, port: Any, description: str) -> None:
        self._port = port
        self._chunks = _ChunkQueue()
        self.description = description
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(port.fileno(), self._readable)

    def _readable(self) -> None:
        try:
            data = self._port.read(self._port.in_waiting or 1)
        except OSError:
            self._chunks.put(None)
            self._loop.remove_reader(self._port.fileno())
            return
        if data:
            self._chunks.put(bytes(data))

    async def read(self) -> bytes:
        return await self._chunks.get()

    def write(self, data: bytes) -> bool:
        try:
            if self._port.out_waiting > MAX_WRITE_BUFFER_BYTES:
                return False
            self._port.write(data)
        except Exception:
            return False
        return True

    async def close(self) -> None:
        with contextlib.suppress(OSError, ValueError):
            self._loop.remove_reader(self._port.fileno())
        with contextlib.suppress(OSError):
            self._port.close()


async def open_transport(url: MavlinkUrl, *, timeout_s: float = 3.0) -> Transport:
    """Open the transport ``url`` describes; raises :class:`LinkError` saying why not."""
    try:
        async with asyncio.timeout(timeout_s):
            if url.kind is LinkKind.TCP:
                reader, writer = await asyncio.open_connection(url.host, url.port)
                return TcpTransport(reader, writer, str(url))
            if url.kind in (LinkKind.UDP_IN, LinkKind.UDP_OUT):
                loop = asyncio.get_running_loop()
                chunks = _ChunkQueue()
                if url.kind is LinkKind.UDP_IN:
                    transport, protocol = await loop.create_datagram_endpoint(
                        lambda: _Datagrams(chunks), local_addr=(url.host, url.port))
                    return UdpTransport(transport, protocol, chunks, str(url))
                transport, protocol = await loop.create_datagram_endpoint(
                    lambda: _Datagrams(chunks), remote_addr=(url.host, url.port))
                return UdpTransport(transport, protocol, chunks, str(url),
                                    fixed_peer=(url.host, url.port))
            return _open_serial(url)
    except TimeoutError as exc:
        raise LinkError(f"{url}: open timed out after {timeout_s} s") from exc
    except OSError as exc:
        raise LinkError(f"{url}: {exc}") from exc


def _open_serial(url: MavlinkUrl) -> SerialTransport:
    import serial  # pyserial, imported only for serial links

    try:
        port = serial.Serial(url.device, url.baud, timeout=0, write_timeout=0)
    except (serial.SerialException, ValueError) as exc:
        raise LinkError(f"{url}: {exc}") from exc
    return SerialTransport(port, str(url))
