"""asyncio shells that only move bytes: UDP (udpin / udpout), TCP client, serial.

Connection strings, as pymavlink and MAVProxy users know them:
  udpin:HOST:PORT    listen on HOST:PORT; reply to the autopilot once found (to whoever
                     sent last until then)
  udpout:HOST:PORT   send to HOST:PORT from an ephemeral port
  tcp:HOST:PORT      TCP client (ArduPilot SITL serves 5760)
  tcpin:HOST:PORT    TCP server (accepts one peer at a time; used by the mock)
  /dev/ttyX:BAUD     serial, with the optional ``pyserial-asyncio`` package
Received bytes go to ``on_data(bytes)``; ``send(bytes)`` writes one frame.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import math
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from companion.core.errors import InputError

OnData = Callable[[bytes], "bool | None"]  # True: the bytes carried the autopilot's frames
OnEvent = Callable[[str], None]  # a one-line announcement (connection lost, restored)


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
    lowest = 0 if kind in ("udpin", "tcpin") else 1  # listening on 0: a port the OS picks
    if not port.isdigit() or not lowest <= int(port) < 65536:
        raise InputError(f"connection {text!r}: port must be {lowest}-65535")
    return Endpoint(kind, host or "127.0.0.1", int(port))


def _bind_error(ep: Endpoint, exc: OSError) -> Exception:
    """A one-line error for a socket that cannot be opened: a bad address is bad input (exit 2),
    a busy port a failure (exit 1)."""
    if exc.errno == errno.EADDRINUSE:
        return ConnectionError(f"cannot listen on {ep}: the port is in use by another process")
    if exc.errno == errno.EADDRNOTAVAIL:
        return InputError(f"connection {ep}: {ep.host} is not an address of this machine")
    if isinstance(exc, socket.gaierror):
        return InputError(f"connection {ep}: cannot resolve {ep.host!r} ({exc.strerror})")
    if exc.errno == errno.EACCES:
        return InputError(f"connection {ep}: port {ep.port} needs privileges")
    return ConnectionError(f"cannot open {ep}: {exc.strerror or exc}")


def _udp_socket(ep: Endpoint) -> socket.socket:
    """The link's socket, bound (udpin) or connected (udpout) here rather than by the event
    loop, so that a failure is the OS's own error (errno: a busy port, an address not of this
    machine) whatever the loop (uvloop's bind error carries no errno)."""
    error: OSError | None = None
    for family, _, _, _, addr in socket.getaddrinfo(ep.host, ep.port, type=socket.SOCK_DGRAM):
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            sock.setblocking(False)
            if ep.kind == "udpin":
                sock.bind(addr)
            else:
                sock.connect(addr)
            return sock
        except OSError as exc:  # the next address, as asyncio's own endpoint does
            sock.close()
            error = exc
    assert error is not None  # getaddrinfo returns an address or raises
    raise error


# datagrams read per wake-up at most before the loop runs anything else (a flood must not
# starve the timers); the reader stays ready, so the rest come on the next turn
MAX_BATCH = 32
MAX_DATAGRAM = 65535


class UdpLink:
    """udpin: until the autopilot is found, replies go to whoever sent last. Once ``on_data``
    says a datagram carried the autopilot's frames (returns True), its address is pinned:
    replies go only there, and datagrams from any other address are ignored (counted in
    ``ignored``) until the pinned one has been silent for ``pin_silence_s`` (wall seconds:
    the link-loss time). With ``fan_out`` (the mock serving a companion and a GCS) every
    sender gets every frame and nothing is pinned.

    The socket is read by the loop's own reader callback, not through a datagram transport
    and protocol: on each wake-up every datagram already there is read (``on_data`` once for
    each, in order), then ``on_idle`` runs once: the shell runs its timers and re-arms once
    for a burst, not once a datagram. Sending is one non-blocking ``sendto``; a datagram the
    kernel cannot take at once is dropped and counted in ``errors`` (UDP may drop anyway,
    and a late setpoint is no better than a lost one), as are ICMP errors (port
    unreachable)."""

    def __init__(self, ep: Endpoint, on_data: OnData, fan_out: bool = False,
                 pin_silence_s: float = 3.0, on_idle: Callable[[], None] | None = None) -> None:
        self.ep = ep
        self.on_data = on_data
        self.on_idle = on_idle
        self.fan_out = fan_out
        self.pin_silence_s = pin_silence_s
        self.sock: socket.socket | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self.peers: list[Any] = []
        self.pinned: Any = None
        self._pinned_rx = -math.inf
        self.ignored = 0
        self.errors = 0

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            sock = _udp_socket(self.ep)
        except OSError as exc:
            raise _bind_error(self.ep, exc) from None
        if self.ep.kind != "udpin":
            self.peers = [(self.ep.host, self.ep.port)]
        self.sock, self._loop = sock, loop
        loop.add_reader(sock.fileno(), self._readable)

    @property
    def local_port(self) -> int:
        assert self.sock is not None
        return int(self.sock.getsockname()[1])

    def _readable(self) -> None:
        """The reader callback: the datagrams that are there (up to MAX_BATCH), then
        ``on_idle``."""
        sock = self.sock
        if sock is None:
            return
        for _ in range(MAX_BATCH):
            try:
                data, addr = sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # an ICMP error (port unreachable) reported on this socket
                self.errors += 1
                break
            self._received(data, addr)
        if self.on_idle is not None:
            self.on_idle()

    def _received(self, data: bytes, addr: Any) -> None:
        if self.ep.kind != "udpin":
            self.on_data(data)
            return
        if self.fan_out:
            if addr not in self.peers:
                self.peers.append(addr)
                if len(self.peers) > 8:
                    self.peers.pop(0)
            self.on_data(data)
            return
        now = time.monotonic()
        pinned = self.pinned is not None and now - self._pinned_rx < self.pin_silence_s
        if pinned and addr != self.pinned:
            self.ignored += 1
            return
        if not pinned:
            self.peers = [addr]  # before on_data: what it sends in reply goes here
        if self.on_data(data):
            self.pinned, self._pinned_rx = addr, now

    def send(self, frame: bytes) -> None:
        if self.sock is None:
            return
        if self.ep.kind == "udpout":
            self._sendto(frame, None)
        elif self.fan_out:
            for p in self.peers:
                self._sendto(frame, p)
        elif self.pinned is not None and time.monotonic() - self._pinned_rx < self.pin_silence_s:
            self._sendto(frame, self.pinned)
        elif self.peers:
            self._sendto(frame, self.peers[-1])

    def _sendto(self, frame: bytes, addr: Any) -> None:
        assert self.sock is not None
        try:
            if addr is None:
                self.sock.send(frame)  # udpout: the socket is connected
            else:
                self.sock.sendto(frame, addr)
        except OSError:  # the buffer full (dropped), or an ICMP error from an earlier one
            self.errors += 1

    async def close(self) -> None:
        if self.sock is not None:
            if self._loop is not None:
                self._loop.remove_reader(self.sock.fileno())
            self.sock.close()
            self.sock = None


class TcpClientLink:
    """A TCP client that survives the server going away: end of stream or a reset is
    detected, announced (``on_event``), and the connection re-made with backoff (0.1 s
    doubling to ``max_backoff_s``), announced again when it is back. ``on_reset`` runs before
    the first bytes of a new connection (the parser must forget a partial frame)."""

    def __init__(self, ep: Endpoint, on_data: OnData, connect_timeout_s: float = 10.0,
                 on_event: OnEvent | None = None, on_reset: Callable[[], None] | None = None,
                 max_backoff_s: float = 1.0) -> None:
        self.ep = ep
        self.on_data = on_data
        self.timeout = connect_timeout_s
        self.on_event = on_event or (lambda _text: None)
        self.on_reset = on_reset or (lambda: None)
        self.max_backoff_s = max_backoff_s
        self.writer: asyncio.StreamWriter | None = None
        self.reconnects = 0
        self._task: asyncio.Task[None] | None = None

    async def _connect(self) -> asyncio.StreamReader:
        try:
            reader, self.writer = await asyncio.wait_for(
                asyncio.open_connection(self.ep.host, self.ep.port), self.timeout)
        except OSError as exc:
            if exc.errno in (errno.EADDRNOTAVAIL,) or isinstance(exc, socket.gaierror):
                raise _bind_error(self.ep, exc) from None
            raise ConnectionError(f"cannot connect to {self.ep}: {exc}") from None
        except TimeoutError:
            raise ConnectionError(f"cannot connect to {self.ep}: timed out") from None
        return reader

    async def start(self) -> None:
        reader = await self._connect()
        self._task = asyncio.create_task(self._run(reader))

    async def _run(self, reader: asyncio.StreamReader) -> None:
        while True:
            try:
                while data := await reader.read(4096):
                    self.on_data(data)
                why = "closed by the other end"
            except (ConnectionError, OSError) as exc:
                why = f"reset ({exc.strerror or exc})"
            if self.writer is not None:
                self.writer.close()
                self.writer = None
            self.on_event(f"TCP {self.ep}: connection {why}; reconnecting")
            reader = await self._reconnect()

    async def _reconnect(self) -> asyncio.StreamReader:
        delay, tries = 0.1, 0
        while True:
            await asyncio.sleep(delay)  # backoff: the shell's own wait, not a test's
            tries += 1
            try:
                reader = await self._connect()
            except (ConnectionError, InputError):
                delay = min(2.0 * delay, self.max_backoff_s)
                continue
            self.reconnects += 1
            self.on_reset()
            self.on_event(f"TCP {self.ep}: reconnected after {tries} attempt(s)")
            return reader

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
        self.server: asyncio.Server | None = None
        self.writers: list[asyncio.StreamWriter] = []

    async def start(self) -> None:
        try:
            self.server = await asyncio.start_server(self._client, self.ep.host, self.ep.port)
        except OSError as exc:
            raise _bind_error(self.ep, exc) from None

    @property
    def local_port(self) -> int:
        """The port listened on (the one the OS chose for port 0)."""
        assert self.server is not None
        return int(self.server.sockets[0].getsockname()[1])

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


def make_link(ep: Endpoint, on_data: OnData, fan_out: bool = False,
              pin_silence_s: float = 3.0, on_event: OnEvent | None = None,
              on_reset: Callable[[], None] | None = None,
              on_idle: Callable[[], None] | None = None) -> Link:
    """pin_silence_s: UDP, how long the pinned autopilot may be silent (wall s); on_idle: UDP,
    run once after each burst of datagrams (see :class:`UdpLink`); on_event, on_reset: TCP
    client, announcements and the parser reset on a new connection."""
    if ep.kind in ("udpin", "udpout"):
        return UdpLink(ep, on_data, fan_out=fan_out, pin_silence_s=pin_silence_s,
                       on_idle=on_idle)
    if ep.kind == "tcp":
        return TcpClientLink(ep, on_data, on_event=on_event, on_reset=on_reset)
    if ep.kind == "tcpin":
        return TcpServerLink(ep, on_data)
    return SerialLink(ep, on_data)
