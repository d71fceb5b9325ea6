"""Reading a MAVLink link one UDP datagram at a time.

pymavlink parses every link as one byte stream: a frame's header says how long the frame is, and
the parser waits for that many bytes, from whatever arrives next.  On a serial or TCP link that is
right.  On UDP it is not: MAVLink never splits a frame between datagrams (a datagram carries one
or more whole frames; PX4 packs several), so the bytes of a frame still incomplete at a datagram's
end are garbage.  The stream parser instead takes the next datagrams' bytes into that frame,
fails its checksum and drops them: a stray datagram whose bytes happen to start a long frame
swallows the heartbeats and states behind it.  :func:`read_messages` parses a UDP datagram on its
own and drops what it leaves incomplete (one ``BAD_DATA``), so garbage costs only its own
datagram.

Needs pymavlink (``lodwlib[mavlink]``); the connection is any ``mavutil.mavlink_connection``.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["INCOMPLETE_FRAME", "read_messages"]

#: The reason of the ``BAD_DATA`` message that stands for a frame left incomplete at a datagram's end.
INCOMPLETE_FRAME = "frame incomplete at the end of its datagram"


def read_messages(conn: Any) -> list[Any]:
    """The messages waiting on ``conn``: one UDP datagram's, or one message of a stream link.

    Parameters
    ----------
    conn : pymavlink ``mavfile``
        A connection from ``mavutil.mavlink_connection``; its parser (``conn.mav``) keeps its
        ``robust_parsing`` setting (with it, garbage becomes ``BAD_DATA`` messages).

    Returns
    -------
    list of pymavlink messages
        Empty when nothing is waiting.  On UDP (``mavutil.mavudp``): every frame of the next
        datagram, in order, and for bytes left incomplete at its end one ``BAD_DATA`` whose
        ``reason`` is :data:`INCOMPLETE_FRAME` (the parser is then reset, so the next datagram starts
        clean).  Otherwise ``conn.recv_msg()``'s message, if any.  Each message has been through
        ``conn.post_message`` (pymavlink's bookkeeping), as ``recv_msg`` does.

    Raises
    ------
    Exception
        Whatever the transport raises (a closed socket); the caller decides.
    """
    from pymavlink import mavutil

    if not isinstance(conn, mavutil.mavudp):
        msg = conn.recv_msg()
        return [] if msg is None else [msg]
    conn.pre_message()
    data = conn.recv()
    if not data:
        return []
    if conn.first_byte:
        conn.auto_mavlink_version(data)
    mav = conn.mav
    msgs = list(mav.parse_buffer(data) or [])
    if mav.buf_len() > 0:
        dialect = importlib.import_module(type(mav).__module__)
        msgs.append(dialect.MAVLink_bad_data(bytearray(mav.buf[mav.buf_index:]), INCOMPLETE_FRAME))
        mav.total_receive_errors += 1
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = dialect.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False
    for msg in msgs:
        conn.post_message(msg)
    return msgs
