"""Gaps: the fault proxy (its seeded model, and over real sockets on port 0), the trace
buffer wrapping, the quaternion conversions against a rotation matrix built here, a closed
TCP connection, a serial link over a pty pair."""

import asyncio
import math
import os
import socket

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.flight.trace import COLUMNS, TraceBuffer
from companion.mavlink.wire import euler_to_quaternion, quaternion_to_euler
from companion.shells.faults import FaultModel, FaultSpec, run_proxy

# ---- the fault model and proxy -----------------------------------------------------------


@pytest.mark.parametrize("loss, dup, reorder", [(0.2, 0.0, 0.0), (0.0, 0.2, 0.0),
                                                (0.0, 0.0, 0.2), (0.1, 0.1, 0.1)])
def test_fault_model_rates_are_the_configured_probabilities(loss, dup, reorder) -> None:
    n = 20000
    m = FaultModel(FaultSpec(loss=loss, duplicate=dup, reorder=reorder, seed=3))
    out = []
    for k in range(n):
        out += [d for _, d in m.feed(k.to_bytes(4, "little"), 0.001 * k)]
    c = m.counts
    sd = math.sqrt(n * 0.25)  # binomial, at most
    assert abs(c.dropped - n * loss) < 5 * sd
    # one datagram at most is held at a time, so of the datagrams kept a fraction p / (1 + p)
    # is held back behind the next
    assert abs(c.reordered - n * (1 - loss) * reorder / (1 + reorder)) < 5 * sd + 1
    assert abs(c.duplicated - (n - c.dropped - c.reordered) * dup) < 5 * sd + 1
    # every datagram not dropped arrives, once, or twice when duplicated (one may still be
    # held at the end)
    assert len(out) in (n - c.dropped + c.duplicated, n - c.dropped + c.duplicated - 1)
    seqs = [int.from_bytes(d, "little") for d in out]
    assert len(set(seqs)) >= n - c.dropped - 1
    if reorder:
        assert any(b < a for a, b in zip(seqs, seqs[1:], strict=False))
    else:
        assert seqs == sorted(seqs)


def test_fault_model_is_seeded() -> None:
    def run(seed):
        m = FaultModel(FaultSpec(loss=0.3, duplicate=0.1, reorder=0.1, seed=seed))
        return [m.feed(bytes([k % 256]), k * 0.01) for k in range(500)]
    assert run(5) == run(5) and run(5) != run(6)


def test_fault_model_delay_and_jitter() -> None:
    m = FaultModel(FaultSpec(delay_s=0.2, jitter_s=0.05, seed=1))
    times = [m.feed(b"x", 1.0)[0][0] for _ in range(2000)]
    assert min(times) >= 1.2 and max(times) <= 1.25 + 1e-12
    assert np.mean(times) == pytest.approx(1.225, abs=0.002)  # uniform jitter: mean 0.025


async def test_fault_proxy_over_loopback_drops_as_configured_and_forwards_the_rest() -> None:
    loop = asyncio.get_running_loop()
    comp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the companion's udpin
    comp.bind(("127.0.0.1", 0))
    comp.setblocking(False)
    ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the autopilot
    ap.bind(("127.0.0.1", 0))
    ap.setblocking(False)
    stop, ready, bound = asyncio.Event(), asyncio.Event(), []
    task = asyncio.create_task(run_proxy(("127.0.0.1", 0), comp.getsockname(),
                                         FaultSpec(loss=0.5, seed=2), stop, ready, bound))
    await asyncio.wait_for(ready.wait(), 5)
    listen = ("127.0.0.1", bound[0])
    n = 400
    for k in range(n):
        ap.sendto(k.to_bytes(2, "little"), listen)
        await asyncio.sleep(0)
    got = []
    try:
        while True:
            got.append(await asyncio.wait_for(loop.sock_recv(comp, 64), 0.5))
    except TimeoutError:
        pass
    stop.set()
    down, up = await asyncio.wait_for(task, 5)
    assert len(got) == down.passed and down.passed + down.dropped == n
    assert abs(down.dropped - n / 2) < 5 * math.sqrt(n / 4)
    comp.close()
    ap.close()


# ---- the trace buffer ----------------------------------------------------------------------

def test_trace_buffer_keeps_the_last_rows_in_order_once_wrapped() -> None:
    tb = TraceBuffer(capacity=7)
    for k in range(20):
        tb.append(*([float(k)] * len(COLUMNS)))
    assert len(tb) == 7 and tb.wrapped
    cols = tb.columns()
    assert cols["t_s"].tolist() == [float(k) for k in range(13, 20)]
    assert set(cols) == set(COLUMNS)
    short = TraceBuffer(capacity=7)
    for k in range(7):
        short.append(*([float(k)] * len(COLUMNS)))
    assert not short.wrapped and short.columns()["ys_m"].tolist() == [float(k) for k in range(7)]


# ---- quaternions ---------------------------------------------------------------------------

def zyx_matrix(roll, pitch, yaw) -> np.ndarray:
    """Body to NED: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch),
                              math.sin(pitch), math.cos(yaw), math.sin(yaw))
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def quat_matrix(q) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


angles = st.tuples(st.floats(-math.pi, math.pi), st.floats(-1.5, 1.5),
                   st.floats(-math.pi, math.pi))


@given(angles)
def test_euler_to_quaternion_is_the_zyx_rotation(a) -> None:
    q = euler_to_quaternion(*a)
    assert math.fsum(v * v for v in q) == pytest.approx(1.0, abs=1e-12)
    assert quat_matrix(q) == pytest.approx(zyx_matrix(*a), abs=1e-9)
    back = quaternion_to_euler(q)
    assert quat_matrix(euler_to_quaternion(*back)) == pytest.approx(zyx_matrix(*a), abs=1e-9)


def test_quaternion_to_euler_normalises_and_refuses_non_rotations() -> None:
    q = euler_to_quaternion(0.3, -0.2, 1.0)
    assert quaternion_to_euler([3.0 * v for v in q]) == pytest.approx((0.3, -0.2, 1.0))
    for bad in ([0.0, 0.0, 0.0, 0.0], [math.nan, 0, 0, 1], [math.inf, 0, 0, 0]):
        with pytest.raises(ValueError):
            quaternion_to_euler(bad)
    assert all(math.isnan(v) for v in euler_to_quaternion(math.nan, 0.0, 0.0))
    assert euler_to_quaternion(0.0, 0.0, 0.0) == [1.0, 0.0, 0.0, 0.0]


# ---- a serial link over a pty pair ------------------------------------------------------

async def test_serial_link_moves_bytes_over_a_pty_pair() -> None:
    pytest.importorskip("serial_asyncio", reason="serial links need the optional "
                        "pyserial-asyncio package (pip install pyserial-asyncio)")
    from companion.shells.transport import make_link, parse_endpoint

    master, slave = os.openpty()
    got: list[bytes] = []
    link = make_link(parse_endpoint(f"{os.ttyname(slave)}:57600"), lambda d: got.append(d))
    await link.start()
    try:
        os.write(master, b"\xfd\x09from the autopilot")
        for _ in range(100):
            if b"".join(got).endswith(b"autopilot"):
                break
            await asyncio.sleep(0.01)
        link.send(b"to the autopilot")
        await asyncio.sleep(0.05)
        assert os.read(master, 100) == b"to the autopilot"
    finally:
        await link.close()
        os.close(master)
        os.close(slave)
    assert b"".join(got) == b"\xfd\x09from the autopilot"


# ---- a closed TCP connection ------------------------------------------------------------

async def test_a_closed_tcp_connection_is_announced_and_made_again_within_2_s() -> None:
    from companion.shells.transport import Endpoint, TcpClientLink, TcpServerLink

    loop = asyncio.get_running_loop()
    server_rx: list[bytes] = []
    server = TcpServerLink(Endpoint("tcpin", "127.0.0.1", 0), server_rx.append)
    await server.start()
    port = server.local_port
    events: list[tuple[float, str]] = []
    rx: list[bytes] = []
    client = TcpClientLink(Endpoint("tcp", "127.0.0.1", port), rx.append,
                           on_event=lambda text: events.append((loop.time(), text)))
    await client.start()

    async def until(cond, timeout_s):
        t0 = loop.time()
        while not cond() and loop.time() - t0 < timeout_s:
            await asyncio.sleep(0.01)
        return cond()

    try:
        assert await until(lambda: server.writers, 2.0)
        server.send(b"one")
        assert await until(lambda: b"".join(rx) == b"one", 2.0)
        # the autopilot goes away (a reboot): the server closes, then listens again
        await server.close()
        assert await until(lambda: any("closed" in t or "reset" in t for _, t in events), 2.0)
        t_down = loop.time()
        server = TcpServerLink(Endpoint("tcpin", "127.0.0.1", port), server_rx.append)
        await server.start()
        t_back = loop.time()
        assert await until(lambda: client.reconnects == 1, 3.0)
        assert any("reconnected" in t for _, t in events)
        assert [t for t, text in events if "reconnected" in text][0] - t_back < 2.0
        assert t_back >= t_down
        client.send(b"two")
        assert await until(lambda: b"".join(server_rx).endswith(b"two"), 2.0)
    finally:
        await client.close()
        await server.close()
