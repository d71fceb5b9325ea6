"""The vehicle-clock mapping (lodwlib.mavlink.clock) on synthetic stamps.

Each test builds the stamps a vehicle would send -- a constant offset, a per-message delay (a fixed
wire delay plus random jitter), optionally a skew, a jump or a reboot -- and checks the estimate against
the offset it was built with.  The arrival mapping can only see ``offset + least delay`` (its docstring):
that is what it is compared with.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from lodwlib.errors import InvalidInputError
from lodwlib.mavlink.clock import ClockSettings, OffsetFilter, VehicleClock

#: The arrival estimate is within this of ``offset + least delay`` once converged (s): the bucket minima of
#: 15 samples of 0-20 ms uniform jitter are within ~1.3 ms of the floor on average.
ARRIVAL_TOL = 0.004
#: A round-trip estimate is within this of the true offset with 0.5-3 ms one-way jitter (s).
ROUND_TRIP_TOL = 0.0015
RATE = 30.0  # Hz


def _arrivals(rng: np.random.Generator, seconds: float, offset: float, wire: float, jitter: float,
              rate: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(stamps, arrivals): a message every 1/RATE s of local time, stamped on a clock ``local - offset``
    running at ``rate`` (from local 0), arriving ``wire + U(0, jitter)`` later."""
    sent = np.arange(0.0, seconds, 1.0 / RATE) + 10.0
    stamps = (sent - 10.0) * rate + 10.0 - offset
    arrivals = sent + wire + rng.uniform(0.0, jitter, sent.size)
    return stamps, arrivals


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_arrival_offset_converges_with_jitter_and_delay(seed: int) -> None:
    rng = np.random.default_rng(seed)
    offset, wire = -1234.5 + seed, 0.03
    stamps, arrivals = _arrivals(rng, 6.0, offset, wire, jitter=0.02)
    clock = VehicleClock()
    errors = []
    for s, a in zip(stamps, arrivals, strict=True):
        clock.arrival(float(s), float(a))
        errors.append(clock.offset(float(a)) - (offset + wire))
    assert clock.source(float(arrivals[-1])) == "arrival"
    late = np.abs(np.array(errors)[int(2.0 * RATE):])  # after 2 s
    assert late.max() < ARRIVAL_TOL
    # the latency it measures is the jitter above the least delay (never much below 0)
    lat = np.array([clock.latency(float(s), float(a)) for s, a in zip(stamps[-30:], arrivals[-30:], strict=True)])
    assert lat.min() > -ARRIVAL_TOL and lat.max() < 0.02 + ARRIVAL_TOL
    assert clock.arrivals.jumps == 0
    assert abs(clock.rate() - 1.0) < 0.01


def test_a_delay_spike_is_not_the_estimate() -> None:
    rng = np.random.default_rng(3)
    stamps, arrivals = _arrivals(rng, 6.0, 5.0, 0.01, 0.01)
    arrivals[100:115] = arrivals[115]  # a burst held in a queue for up to 0.5 s, released at once
    clock = VehicleClock()
    for s, a in zip(stamps, arrivals, strict=True):
        clock.arrival(float(s), float(a))
        if a > 12.0:
            assert abs(clock.offset(float(a)) - 5.01) < ARRIVAL_TOL
    assert abs(clock.offset(float(arrivals[-1])) - 5.01) < ARRIVAL_TOL
    assert clock.arrivals.jumps == 0


@pytest.mark.parametrize("rate", [0.98, 1.02])
def test_a_clock_at_another_rate_is_followed(rate: float) -> None:
    rng = np.random.default_rng(4)
    stamps, arrivals = _arrivals(rng, 10.0, 2.0, 0.005, 0.01, rate=rate)
    clock = VehicleClock()
    for s, a in zip(stamps, arrivals, strict=True):
        clock.arrival(float(s), float(a))
    # the true mapping: local = sent + 0.005 (+ jitter), stamp = (sent - 10) rate + 10 - 2
    for s, a in zip(stamps[-60:], arrivals[-60:], strict=True):
        sent = (s - 8.0) / rate + 10.0
        assert abs(clock.to_local(float(s), float(a)) - (sent + 0.005)) < 2 * ARRIVAL_TOL
    assert clock.rate() == pytest.approx(rate, abs=0.003)


def test_reboot_and_jumps_restart_the_estimate() -> None:
    rng = np.random.default_rng(5)
    clock = VehicleClock()
    stamps, arrivals = _arrivals(rng, 3.0, 100.0, 0.01, 0.01)
    for s, a in zip(stamps, arrivals, strict=True):
        clock.arrival(float(s), float(a))
    # a reboot: time_boot_ms restarts near 0 (the offset jumps up by ~(stamp before the reboot))
    t = float(arrivals[-1])
    stamps2, arrivals2 = _arrivals(rng, 3.0, 0.0, 0.01, 0.01)
    arrivals2 += t - 10.0 + 0.1
    stamps2 = stamps2 - 10.0 + 0.05  # the new boot clock: 0.05 s at the first message
    true = t + 0.1 - 0.05  # local (sent) - remote of the new boot clock
    jumped = [clock.arrival(float(s), float(a)) for s, a in zip(stamps2, arrivals2, strict=True)]
    assert jumped[0] and not any(jumped[1:])
    assert clock.arrivals.jumps == 1
    assert abs(clock.offset(float(arrivals2[-1])) - (true + 0.01)) < ARRIVAL_TOL
    # the vehicle's clock steps 10 s ahead: the offset drops, followed at once
    t = float(arrivals2[-1])
    assert clock.arrival(float(stamps2[-1]) + 10.0 + 1.0 / RATE, t + 1.0 / RATE + 0.01)
    assert clock.arrivals.jumps == 2
    assert abs(clock.offset(t + 0.05) - (true + 0.01 - 10.0)) < ARRIVAL_TOL + 0.01


def test_a_stalled_clock_restarts_after_confirmation() -> None:
    """The vehicle's clock stands still for 3 s (a lockstep simulation paused): the offset rises by 3 s
    without a stamp going back; ``confirm`` samples restart it, fewer do not."""
    f = OffsetFilter(ClockSettings(confirm=3))
    for k in range(60):
        f.add(10.0 + k / RATE, 1.0, 9.0 + k / RATE)
    base = 10.0 + 60 / RATE
    assert not f.add(base + 3.0, 4.0, base + 3.0 - 4.0)
    assert not f.add(base + 3.0 + 1 / RATE, 4.0, base + 3.0 + 1 / RATE - 4.0)
    assert f.offset(base + 3.1) == pytest.approx(1.0, abs=1e-9)
    assert f.add(base + 3.0 + 2 / RATE, 4.0, base + 3.0 + 2 / RATE - 4.0)
    assert f.offset(base + 3.1) == pytest.approx(4.0, abs=1e-9) and f.jumps == 1


def test_round_trips_win_and_go_stale() -> None:
    """TIMESYNC: asymmetric jitter on each way; the estimate is the least-rtt sample's midpoint."""
    rng = np.random.default_rng(6)
    clock = VehicleClock(ClockSettings(fresh=2.0))
    offset = 42.0
    for k in range(40):
        sent = 10.0 + 0.1 * k
        up, down = rng.uniform(0.0005, 0.003, 2)
        remote = sent + up - offset
        clock.round_trip(sent, remote, sent + up + down)
        clock.arrival(remote, sent + up + down + 0.02)  # one-way messages that see a 20 ms delay
    now = 14.0
    assert clock.source(now) == "timesync"
    assert abs(clock.offset(now) - offset) < ROUND_TRIP_TOL
    assert 0.001 <= clock.min_rtt <= 0.006 and clock.link_delay == pytest.approx(clock.min_rtt / 2)
    # the 20 ms delay the arrival mapping cannot see is the state latency the round trips measure
    assert clock.latency(now - offset - 0.02, now) == pytest.approx(0.02, abs=ROUND_TRIP_TOL)
    # too long or backwards round trips are discarded
    assert not clock.round_trip(20.0, 0.0, 22.0) and not clock.round_trip(20.0, 0.0, 19.0)
    assert clock.round_trips.samples == 40
    # no round trip for longer than `fresh`: back to the arrival mapping
    assert clock.source(now + 3.0) == "arrival"
    assert abs(clock.offset(now + 3.0) - (offset + 0.02)) < 0.004


def test_no_sample_and_bad_samples() -> None:
    clock = VehicleClock()
    assert clock.source(0.0) == "none" and math.isnan(clock.offset(0.0)) and math.isnan(clock.link_delay)
    assert not clock.arrival(math.nan, 1.0) and not clock.arrivals.ready
    with pytest.raises(InvalidInputError, match="bucket"):
        ClockSettings(bucket=0.0)
    with pytest.raises(InvalidInputError, match="buckets"):
        ClockSettings(buckets=1)
