"""The MAVLink side of lodwlib: frame conventions, and (with ``lodwlib[mavlink]``) the offboard
bridge and a MAVLink test vehicle.

:mod:`lodwlib.mavlink.frames` is pure numpy (no pymavlink): lodwlib works in ENU / FLU with
scalar-last quaternions, MAVLink in NED / FRD with scalar-first ones; that module is the one
place that converts.  :mod:`lodwlib.mavlink.clock` maps the vehicle's clock to the bridge's (pure);
:mod:`lodwlib.mavlink.link` reads a link one UDP datagram at a time (pymavlink's stream parser lets
garbage swallow the datagrams behind it); :mod:`lodwlib.mavlink.bridge` is ``lodw fly`` (both import
pymavlink only when they read or open a link).  See
``docs/mavlink.md``.
"""

from __future__ import annotations

from .frames import (
    body_flu_to_frd,
    body_frd_to_flu,
    enu_to_ned,
    landing_target_normal,
    landing_target_quaternion,
    ned_to_enu,
    quaternion_enu_to_ned,
    quaternion_ned_to_enu,
)

__all__ = [
    "body_flu_to_frd",
    "body_frd_to_flu",
    "enu_to_ned",
    "landing_target_normal",
    "landing_target_quaternion",
    "ned_to_enu",
    "quaternion_enu_to_ned",
    "quaternion_ned_to_enu",
]
