"""lodwlib.mavlink.link.read_messages: a UDP datagram is parsed on its own, so garbage costs only its own datagram.

pymavlink's stream parser (``recv_msg``) is the reference the cases contrast with: on the same datagrams it
loses the frames behind a stray datagram that starts a long frame.
"""

from __future__ import annotations

import socket
import struct
import time

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from mavlink_vehicle import free_udp_port  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common  # noqa: E402

from lodwlib.mavlink.link import INCOMPLETE_FRAME, read_messages  # noqa: E402

#: How long a test waits for a datagram on the loopback (s).
ARRIVAL_TIMEOUT = 2.0
#: A frame header that promises a 200-byte payload (MAVLink 2 marker, length 200), then too few bytes.
TRUNCATED = bytes([0xFD, 200, 0, 0, 7, 1, 1, 0, 0, 0]) + bytes(range(12))


class _Link:
    """A ``udpin`` connection on a free port (robust parsing, as the bridge's) and a socket sending to it."""

    def __init__(self) -> None:
        port = free_udp_port()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=191,
                                               robust_parsing=True, autoreconnect=False)
        self.conn.mav = common.MAVLink(self.conn, srcSystem=1, srcComponent=191)
        self.conn.mav.robust_parsing = True
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.addr = ("127.0.0.1", port)
        self.encoder = common.MAVLink(None, srcSystem=1, srcComponent=1)

    def close(self) -> None:
        self.conn.close()
        self.sock.close()

    def frame(self, custom_mode: int = 0) -> bytes:
        """A HEARTBEAT frame (MAVLink 2) carrying ``custom_mode`` (to tell the frames apart)."""
        return bytes(self.encoder.heartbeat_encode(2, 12, 0, custom_mode, 4).pack(self.encoder))

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.addr)

    def read(self) -> list:
        """``read_messages`` once a datagram has arrived."""
        deadline = time.monotonic() + ARRIVAL_TIMEOUT
        while time.monotonic() < deadline:
            msgs = read_messages(self.conn)
            if msgs:
                return msgs
            self.conn.select(0.01)
        return []

    def stream(self) -> list:
        """pymavlink's stream parser on what has arrived: every message ``recv_msg`` gives."""
        out: list = []
        deadline = time.monotonic() + 0.3
        while time.monotonic() < deadline:
            msg = self.conn.recv_msg()
            if msg is None:
                self.conn.select(0.01)
                continue
            out.append(msg)
        return out


@pytest.fixture
def link():
    lk = _Link()
    yield lk
    lk.close()


def _kinds(msgs: list) -> list[str]:
    return [m.get_type() for m in msgs]


def test_a_frame_incomplete_at_a_datagrams_end_costs_only_that_datagram(link: _Link) -> None:
    link.send(TRUNCATED)
    bad = link.read()
    assert _kinds(bad) == ["BAD_DATA"] and bad[0].reason == INCOMPLETE_FRAME
    assert bytes(bad[0].data) == TRUNCATED
    link.send(link.frame(7))
    hb = link.read()
    assert _kinds(hb) == ["HEARTBEAT"] and hb[0].custom_mode == 7


def test_the_stream_parser_swallows_the_frame_behind_it(link: _Link) -> None:
    # the reference behaviour the reader fixes: the truncated frame takes the heartbeat's bytes
    link.send(TRUNCATED)
    link.send(link.frame(7))
    time.sleep(0.05)
    assert "HEARTBEAT" not in _kinds(link.stream())


def test_frames_packed_in_one_datagram_all_come_out_in_order(link: _Link) -> None:
    link.send(link.frame(1) + link.frame(2) + link.frame(3))
    msgs = link.read()
    assert _kinds(msgs) == ["HEARTBEAT"] * 3 and [m.custom_mode for m in msgs] == [1, 2, 3]
    link.send(link.frame(4) + TRUNCATED)
    msgs = link.read()
    assert _kinds(msgs) == ["HEARTBEAT", "BAD_DATA"] and msgs[0].custom_mode == 4
    assert msgs[1].reason == INCOMPLETE_FRAME
    link.send(link.frame(5))
    assert [m.custom_mode for m in link.read()] == [5]


def test_random_garbage_datagrams_never_swallow_a_frame(link: _Link) -> None:
    rng = np.random.default_rng(20261218)
    got: list[int] = []
    for i in range(150):
        junk = bytearray(rng.integers(0, 256, int(rng.integers(1, 60)), dtype=np.uint8).tobytes())
        if i % 3 == 0:
            junk[0] = 0xFD if i % 2 else 0xFE  # a frame marker first: the parser waits for its length
        link.send(bytes(junk))
        # BAD_DATA, or an UNKNOWN_<id> (pymavlink cannot check the checksum of an id it does not know)
        assert "HEARTBEAT" not in _kinds(link.read())
        link.send(link.frame(i))
        got += [m.custom_mode for m in link.read() if m.get_type() == "HEARTBEAT"]
    assert got == list(range(150))


def test_a_stream_link_reads_one_message_at_a_time(tmp_path) -> None:
    # a non-UDP connection (here a telemetry log) goes through recv_msg unchanged
    enc = common.MAVLink(None, srcSystem=1, srcComponent=1)
    path = tmp_path / "two.tlog"
    with open(path, "wb") as f:
        for k in (11, 12):
            f.write(struct.pack(">Q", 1_000_000 * k) + bytes(enc.heartbeat_encode(2, 12, 0, k, 4).pack(enc)))
    conn = mavutil.mavlink_connection(str(path), dialect="common")
    try:
        first, second, third = read_messages(conn), read_messages(conn), read_messages(conn)
    finally:
        conn.close()
    assert [m.custom_mode for m in first + second] == [11, 12] and len(first) == 1 and third == []
