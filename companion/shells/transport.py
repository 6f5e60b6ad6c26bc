"""asyncio shells that only move bytes: UDP (udpin / udpout), TCP client, serial.

Connection strings, as pymavlink and MAVProxy users know them:
  udpin:HOST:PORT    listen on HOST:PORT; reply to whoever sent the last datagram
  udpout:HOST:PORT   send to HOST:PORT from an ephemeral port
  tcp:HOST:PORT      TCP client (ArduPilot SITL serves 5760)
  tcpin:HOST:PORT    TCP server (accepts one peer at a time; used by the mock)
  /dev/ttyX:BAUD     serial, with the optional ``pyserial-asyncio`` package
Received bytes go to ``on_data(bytes)``; ``send(bytes)`` writes one frame.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from companion.core.errors import InputError

OnData = Callable[[bytes], None]


@dataclass(frozen=True)
class Endpoint:
    kind: str  # udpin | udpout | tcp | tcpin | serial
    host: str
    port: int
    device: str = ""
    baud: int = 0

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"{self.device}:{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"


def parse_endpoint(text: str) -> Endpoint:
    """Parse a connection string; InputError with the expected forms on anything else."""
    forms = "udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or /dev/ttyX:BAUD"
    t = text.strip()
    if t.startswith("/dev/") or t.startswith("serial:") or t.upper().startswith("COM"):
        dev = t.removeprefix("serial:")
        dev_name, _, baud = dev.rpartition(":")
        if not dev_name or not baud.isdigit():
            raise InputError(f"connection {text!r}: serial needs DEVICE:BAUD, e.g. "
                             "/dev/ttyAMA0:921600")
        return Endpoint("serial", "", 0, dev_name, int(baud))
    parts = t.split(":")
    if len(parts) != 3 or parts[0] not in ("udpin", "udpout", "udp", "tcp", "tcpin"):
        raise InputError(f"connection {text!r}: expected {forms}")
    kind, host, port = parts
    if kind == "udp":
        kind = "udpin"
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"connection {text!r}: port must be 1-65535")
    return Endpoint(kind, host or "127.0.0.1", int(port))


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, owner: UdpLink) -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.owner._received(data, addr)

    def error_received(self, exc: Exception) -> None:  # e.g. ICMP port unreachable
        self.owner.errors += 1


class UdpLink:
    """udpin: replies go to the last sender (and to every sender seen, as MAVProxy's
    multi-client udpin does not, but a mock serving a companion and a GCS needs)."""

    def __init__(self, ep: Endpoint, on_data: OnData, fan_out: bool = False) -> None:
        self.ep = ep
        self.on_data = on_data
        self.fan_out = fan_out
        self.transport: asyncio.DatagramTransport | None = None
        self.peers: list[Any] = []
        self.errors = 0

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        if self.ep.kind == "udpin":
            t, _ = await loop.create_datagram_endpoint(
                lambda: _UdpProtocol(self), local_addr=(self.ep.host, self.ep.port))
        else:
            t, _ = await loop.create_datagram_endpoint(
                lambda: _UdpProtocol(self), remote_addr=(self.ep.host, self.ep.port))
            self.peers = [(self.ep.host, self.ep.port)]
        self.transport = t

    @property
    def local_port(self) -> int:
        assert self.transport is not None
        return int(self.transport.get_extra_info("sockname")[1])

    def _received(self, data: bytes, addr: Any) -> None:
        if self.ep.kind == "udpin":
            if addr in self.peers:
                if not self.fan_out and self.peers[-1] != addr:
                    self.peers.remove(addr)
                    self.peers.append(addr)
            else:
                self.peers.append(addr)
                if len(self.peers) > 8:
                    self.peers.pop(0)
        self.on_data(data)

    def send(self, frame: bytes) -> None:
        if self.transport is None or not self.peers:
            return
        if self.ep.kind == "udpout":
            self.transport.sendto(frame)
        elif self.fan_out:
            for p in self.peers:
                self.transport.sendto(frame, p)
        else:
            self.transport.sendto(frame, self.peers[-1])

    async def close(self) -> None:
        if self.transport is not None:
            self.transport.close()


class TcpClientLink:
    def __init__(self, ep: Endpoint, on_data: OnData, connect_timeout_s: float = 10.0) -> None:
        self.ep = ep
        self.on_data = on_data
        self.timeout = connect_timeout_s
        self.writer: asyncio.StreamWriter | None = None
        self._task: asyncio.Task[None] | None = None

    async def start(self) -> None:
        try:
            reader, self.writer = await asyncio.wait_for(
                asyncio.open_connection(self.ep.host, self.ep.port), self.timeout)
        except (OSError, TimeoutError) as exc:
            raise ConnectionError(f"cannot connect to {self.ep}: {exc}") from None
        self._task = asyncio.create_task(self._pump(reader))

    async def _pump(self, reader: asyncio.StreamReader) -> None:
        while True:
            data = await reader.read(4096)
            if not data:
                break
            self.on_data(data)

    def send(self, frame: bytes) -> None:
        if self.writer is not None and not self.writer.is_closing():
            self.writer.write(frame)

    async def close(self) -> None:
        if self._task:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task
        if self.writer is not None:
            self.writer.close()


class TcpServerLink:
    """A TCP listener for the mock (ArduPilot SITL's 5760): every connected client gets every
    frame; bytes from any client go to on_data."""

    def __init__(self, ep: Endpoint, on_data: OnData) -> None:
        self.ep = ep
        self.on_data = on_data
        self.server: asyncio.AbstractServer | None = None
        self.writers: list[asyncio.StreamWriter] = []

    async def start(self) -> None:
        self.server = await asyncio.start_server(self._client, self.ep.host, self.ep.port)

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.writers.append(writer)
        try:
            while data := await reader.read(4096):
                self.on_data(data)
        except (ConnectionError, OSError):
            pass
        finally:
            self.writers.remove(writer)
            writer.close()

    def send(self, frame: bytes) -> None:
        for w in list(self.writers):
            if not w.is_closing():
                w.write(frame)

    async def close(self) -> None:
        for w in list(self.writers):
            w.close()
        if self.server is not None:
            self.server.close()


class SerialLink:
    def __init__(self, ep: Endpoint, on_data: OnData) -> None:
        self.ep = ep
        self.on_data = on_data
        self.writer: Any = None
        self._task: asyncio.Task[None] | None = None

    async def start(self) -> None:
        try:
            import serial_asyncio
        except ImportError:
            raise InputError(f"connection {self.ep}: serial links need the pyserial-asyncio "
                             "package (pip install pyserial-asyncio)") from None
        try:
            reader, self.writer = await serial_asyncio.open_serial_connection(
                url=self.ep.device, baudrate=self.ep.baud)
        except Exception as exc:
            raise ConnectionError(f"cannot open {self.ep.device}: {exc}") from None
        self._task = asyncio.create_task(self._pump(reader))

    async def _pump(self, reader: Any) -> None:
        while data := await reader.read(4096):
            self.on_data(data)

    def send(self, frame: bytes) -> None:
        if self.writer is not None:
            self.writer.write(frame)

    async def close(self) -> None:
        if self._task:
            self._task.cancel()
        if self.writer is not None:
            self.writer.close()


Link = UdpLink | TcpClientLink | TcpServerLink | SerialLink


def make_link(ep: Endpoint, on_data: OnData, fan_out: bool = False) -> Link:
    if ep.kind in ("udpin", "udpout"):
        return UdpLink(ep, on_data, fan_out=fan_out)
    if ep.kind == "tcp":
        return TcpClientLink(ep, on_data)
    if ep.kind == "tcpin":
        return TcpServerLink(ep, on_data)
    return SerialLink(ep, on_data)
