"""The vehicle's clock on the bridge's: offset (and rate) of MAVLink stamps from a local monotonic clock.

MAVLink stamps (``time_boot_ms``, ``time_usec``, TIMESYNC's ``tc1``) are on the vehicle's clock;
the bridge's own clock is a local monotonic one.  A :class:`VehicleClock` estimates the offset
``o = local - remote`` from two kinds of sample, both given in seconds:

* **round trips** (:meth:`VehicleClock.round_trip`, from TIMESYNC: the bridge sends ``ts1`` =
  its time, the vehicle answers with its own ``tc1``): ``o = (sent + received) / 2 - remote``,
  exact when the link is symmetric, with the round-trip time ``rtt = received - sent`` as its
  quality (the true offset is within ``rtt / 2`` of it);
* **one-way arrivals** (:meth:`VehicleClock.arrival`, any stamped message): ``o = arrival -
  stamp`` is the true offset plus the message's delay, so the lower envelope of these samples
  is the offset plus the *least* one-way delay.  That least delay cannot be seen without a
  round trip: the arrival mapping puts the vehicle's stamps at the earliest arrival they could
  have had, and the latency it measures (:meth:`VehicleClock.latency`) is the delay beyond it
  (queueing, jitter, a late sender), not the wire's constant part.

Each kind is filtered by an :class:`OffsetFilter`: the samples fall into buckets of
``bucket`` seconds of local time, each keeping its best sample (the least offset for arrivals,
the least round-trip time for round trips); a straight line is fitted (Theil-Sen, robust to a bucket
of late messages) to the last ``buckets``
completed buckets' best samples, so a clock that runs at a slightly different rate (a skew, or
a simulation not quite in real time) is followed, and a delay spike is never the estimate.  With
fewer than three completed buckets the estimate is the newest bucket's best sample.  From the newest
bucket's best arrival on, an arrival estimate never exceeds its offset (a message cannot arrive
before it was stamped).

Jumps: a sample whose stamp is more than ``jump`` seconds before the previous one (a reboot:
``time_boot_ms`` restarts at 0), or whose offset is more than ``jump`` below the estimate (the
vehicle's clock stepped ahead), restarts the filter at once; ``confirm`` consecutive samples more
than ``jump`` above it (the clock stepped back) restart it too.  A restart counts in
:attr:`OffsetFilter.jumps`.

The round-trip estimate is used while its last sample is at most ``fresh`` seconds old
(:attr:`VehicleClock.source` says which is used); otherwise the arrival estimate.  Pure (no I/O,
no pymavlink); the caller passes every time in.
"""

from __future__ import annotations

import collections
import math
import statistics
from dataclasses import dataclass
from typing import ClassVar

from .._validation import as_positive_float
from ..config import SettingsBase
from ..errors import InvalidInputError

__all__ = ["ClockSettings", "OffsetFilter", "VehicleClock", "MIN_FIT_BUCKETS"]

#: A line is fitted once this many buckets hold a sample (fewer: the best sample is the estimate).
MIN_FIT_BUCKETS: int = 3


@dataclass(frozen=True)
class ClockSettings(SettingsBase):
    """Parameters of :class:`OffsetFilter` and :class:`VehicleClock` (seconds).

    Parameters
    ----------
    bucket : s
        Width of one bucket of local time (its best sample is kept).
    buckets : -
        The line is fitted to this many most recent buckets (the window is ``bucket * buckets``).
    jump : s
        A stamp this far back, or an offset this far below the estimate (or ``confirm`` times this
        far above it) restarts the filter.
    confirm : -
        Consecutive samples above the estimate by ``jump`` that restart it.
    fresh : s
        The round-trip estimate is used while its newest sample is at most this old.
    max_rtt : s
        Round trips longer than this are discarded.
    """

    bucket: float = 0.5
    buckets: int = 8
    jump: float = 1.0
    confirm: int = 3
    fresh: float = 5.0
    max_rtt: float = 1.0

    _table: ClassVar[str] = "clock"

    def __post_init__(self) -> None:
        s = object.__setattr__
        for name, hi in (("bucket", 100.0), ("jump", 1e6), ("fresh", 1e6), ("max_rtt", 100.0)):
            s(self, name, as_positive_float(getattr(self, name), name, hi))
        for name, lo in (("buckets", 2), ("confirm", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= 1000:
                raise InvalidInputError(f"{name} must be an integer in [{lo}, 1000], got {v!r}")


class OffsetFilter:
    """The offset ``local - remote`` (s) of a remote clock from samples of it (see the module docstring).

    Parameters
    ----------
    settings : ClockSettings, optional
    """

    def __init__(self, settings: ClockSettings | None = None) -> None:
        self.settings = settings if settings is not None else ClockSettings()
        #: restarts so far (clock jumps, reboots)
        self.jumps = 0
        self.samples = 0
        self._reset()

    def _reset(self) -> None:
        # each bucket: (index, local time, offset, cost) of its best sample
        self._buckets: collections.deque[tuple[int, float, float, float]] = collections.deque(
            maxlen=self.settings.buckets)
        self._fit: tuple[float, float, float] | None = None  # (t0, a, b): offset = a + b (t - t0)
        self._last_stamp = math.nan
        self._one_way = True
        self._above = 0

    @property
    def ready(self) -> bool:
        """Whether any sample has been taken since the last restart."""
        return bool(self._buckets)

    @property
    def fitted(self) -> bool:
        """Whether a line is fitted (enough completed buckets)."""
        return self._fit is not None

    @property
    def skew(self) -> float:
        """``d offset / d local`` (s/s) of the fitted line (0 without one): the remote clock runs at ``1 - skew``."""
        return self._fit[2] if self._fit is not None else 0.0

    def offset(self, local: float) -> float:
        """The estimated offset (s) at local time ``local`` (s); NaN before the first sample."""
        if not self._buckets:
            return math.nan
        if self._fit is None:  # the newest bucket's best sample (the clock may drift)
            est = self._buckets[-1][2]
        else:
            t0, a, b = self._fit
            est = a + b * (local - t0)
        newest = self._buckets[-1]
        if self._one_way and local >= newest[1]:  # a message cannot arrive before it was stamped
            est = min(est, newest[2])
        return est

    def add(self, local: float, offset: float, stamp: float, cost: float | None = None) -> bool:
        """Take one sample: its local time, its offset, the remote ``stamp`` it came from (all s).

        ``cost`` ranks samples in a bucket (the least is kept): ``None`` for one-way arrivals (the
        offset itself, and the sample bounds the estimate), the round-trip time for round trips.
        Returns whether the sample restarted the filter (a jump).  Non-finite samples are ignored.
        """
        if not (math.isfinite(local) and math.isfinite(offset) and math.isfinite(stamp)):
            return False
        st = self.settings
        jumped = False
        if self._buckets:
            est = self.offset(local)
            if stamp < self._last_stamp - st.jump or offset < est - st.jump:
                jumped = True
            elif offset > est + st.jump and (cost is None or cost < st.max_rtt):
                self._above += 1
                if self._above >= st.confirm:
                    jumped = True
                else:
                    return False  # not yet believed: left out of the estimate
            else:
                self._above = 0
        if jumped:
            self.jumps += 1
            self._reset()
        self.samples += 1
        self._last_stamp = stamp
        one_way = cost is None
        self._one_way = one_way
        rank = offset if one_way else float(cost)  # type: ignore[arg-type]
        index = math.floor(local / st.bucket)
        if self._buckets and self._buckets[-1][0] == index:
            if rank < self._buckets[-1][3]:
                self._buckets[-1] = (index, local, offset, rank)
        else:
            self._buckets.append((index, local, offset, rank))
        self._refit()
        return jumped

    def _refit(self) -> None:
        """A robust line (Theil-Sen: the median of the pairwise slopes, the median intercept) through the
        best samples of the completed buckets (the filling one left out: its best sample is not settled
        yet), so that a bucket of late messages does not tilt it."""
        pts = list(self._buckets)[:-1]
        if len(pts) < MIN_FIT_BUCKETS:
            self._fit = None
            return
        slopes = [(q[2] - p[2]) / (q[1] - p[1]) for i, p in enumerate(pts) for q in pts[i + 1:] if q[1] > p[1]]
        b = statistics.median(slopes) if slopes else 0.0
        t0 = pts[-1][1]
        a = statistics.median(p[2] - b * (p[1] - t0) for p in pts)
        self._fit = (t0, a, b)


class VehicleClock:
    """The vehicle's clock mapped to the local one: round trips when fresh, else one-way arrivals.

    Parameters
    ----------
    settings : ClockSettings, optional
    """

    def __init__(self, settings: ClockSettings | None = None) -> None:
        self.settings = settings if settings is not None else ClockSettings()
        self.arrivals = OffsetFilter(self.settings)
        self.round_trips = OffsetFilter(self.settings)
        self._last_round_trip = -math.inf
        #: the least round-trip time seen (s; ``inf`` without one)
        self.min_rtt = math.inf
        #: the latest round-trip time (s; ``nan`` without one)
        self.last_rtt = math.nan

    def arrival(self, stamp: float, local: float) -> bool:
        """A message stamped ``stamp`` (remote s) arrived at ``local`` (local s); True if it was a jump."""
        return self.arrivals.add(local, local - stamp, stamp)

    def round_trip(self, sent: float, remote: float, received: float) -> bool:
        """A round trip: sent at ``sent``, stamped ``remote`` by the vehicle, back at ``received``.

        Round trips that end before they start, or last longer than ``max_rtt``, are discarded.
        Returns whether the sample restarted the round-trip filter.
        """
        rtt = received - sent
        if not (math.isfinite(rtt) and math.isfinite(remote)) or rtt < 0.0 or rtt > self.settings.max_rtt:
            return False
        self.last_rtt = rtt
        self.min_rtt = min(self.min_rtt, rtt)
        self._last_round_trip = received
        return self.round_trips.add(received, 0.5 * (sent + received) - remote, remote, cost=rtt)

    def source(self, local: float) -> str:
        """``"timesync"`` (a fresh round trip), ``"arrival"`` or ``"none"`` (no sample yet) at ``local``."""
        if self.round_trips.ready and local - self._last_round_trip <= self.settings.fresh:
            return "timesync"
        return "arrival" if self.arrivals.ready else "none"

    def offset(self, local: float) -> float:
        """``local - remote`` (s) at local time ``local``; NaN before any sample."""
        src = self.source(local)
        if src == "timesync":
            return self.round_trips.offset(local)
        return self.arrivals.offset(local)

    def to_local(self, stamp: float, local: float) -> float:
        """The remote ``stamp`` on the local clock (s), with the offset estimated at ``local`` (about now)."""
        return stamp + self.offset(local)

    def to_remote(self, local: float) -> float:
        """The local time ``local`` on the remote clock (s)."""
        return local - self.offset(local)

    def latency(self, stamp: float, local: float) -> float:
        """How old (s, local clock) a message stamped ``stamp`` is at ``local``; NaN before any sample."""
        return local - self.to_local(stamp, local)

    def rate(self) -> float:
        """The remote clock's rate relative to the local one: from the round trips' line, else the arrivals'
        (1 before either has one)."""
        f = self.round_trips if self.round_trips.fitted else self.arrivals
        return 1.0 - f.skew

    @property
    def link_delay(self) -> float:
        """Half the least round-trip time (s): the one-way link delay; NaN without a round trip."""
        return 0.5 * self.min_rtt if math.isfinite(self.min_rtt) else math.nan

