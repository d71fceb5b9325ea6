"""Bad input never reaches ruckig: every public function raises InvalidInputError and nothing else."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import event, given, settings
from hypothesis import strategies as st

import lodwlib
from lodwlib import InvalidInputError

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
bad_float = st.sampled_from([math.nan, math.inf, -math.inf])


@st.composite
def bad_state(draw: st.DrawFn) -> object:
    """A value that is not a finite (9,) state: wrong shape, NaN/inf entries, or not numeric."""
    kind = draw(st.integers(0, 3))
    if kind == 0:
        n = draw(st.integers(0, 12).filter(lambda n: n != 9))
        return np.array(draw(st.lists(finite, min_size=n, max_size=n)))
    if kind == 1:
        x = np.array(draw(st.lists(finite, min_size=9, max_size=9)))
        x[draw(st.integers(0, 8))] = draw(bad_float)
        return x
    if kind == 2:
        return np.zeros((3, 3))
    return draw(st.sampled_from(["abc", None, {"a": 1}, [[1, 2], [3]]]))


good = np.r_[0.0, 0.0, 2.0, np.zeros(6)]
bad_T = st.one_of(bad_float, st.floats(-10, 0), st.floats(10.001, 1e6), st.sampled_from(["x", None, True]))


@settings(max_examples=60, deadline=None)
@given(bad_state(), st.booleans())
def test_reachable_and_cover_rates_reject_bad_states(x: object, first: bool) -> None:
    args = (x, good) if first else (good, x)
    for fn in (lodwlib.reachable, lodwlib.cover_rate, lodwlib.expected_cover_rate):
        try:
            fn(*args, 0.5)
        except InvalidInputError:
            continue
        raise AssertionError(f"{fn.__name__} accepted {x!r}")


@settings(max_examples=40, deadline=None)
@given(bad_T)
def test_bad_durations(T: object) -> None:
    for fn in (lodwlib.reachable, lodwlib.cover_rate, lodwlib.expected_cover_rate):
        try:
            fn(good, good, T)
        except InvalidInputError:
            continue
        raise AssertionError(f"{fn.__name__} accepted T={T!r}")


@settings(max_examples=40, deadline=None)
@given(bad_state())
def test_transform_waypoints_rejects_bad_targets(x: object) -> None:
    states = np.zeros((3, 9))
    for args in ((states, x, good, 0.5), (states, good, x, 0.5)):
        try:
            lodwlib.transform_waypoints(*args)
        except InvalidInputError:
            continue
        raise AssertionError(f"accepted {x!r}")


@settings(max_examples=30, deadline=None)
@given(st.one_of(st.just(np.zeros((3, 8))), st.just(np.zeros(9)), st.just(np.full((2, 9), np.nan))), bad_T)
def test_transform_waypoints_rejects_bad_chains_and_T(states: np.ndarray, T: object) -> None:
    for args in ((states, good, good, 0.5), (np.zeros((2, 9)), good, good, T)):
        try:
            lodwlib.transform_waypoints(*args)
        except InvalidInputError:
            continue
        raise AssertionError(f"accepted {args!r}")


@settings(max_examples=40, deadline=None)
@given(
    st.one_of(bad_float, st.floats(-100, -0.001), st.floats(1.5709, 100)),
    st.one_of(bad_state(), st.just(np.zeros(3))),
)
def test_terminal_state_and_frame_reject_bad_values(phi: float, pos: object) -> None:
    for call in (lambda: lodwlib.surface_frame(phi), lambda: lodwlib.terminal_state(np.zeros(3), np.zeros(3), phi)):
        try:
            call()
        except InvalidInputError:
            pass
        else:
            raise AssertionError(f"accepted phi={phi!r}")
    if not (isinstance(pos, np.ndarray) and pos.shape == (3,)):
        try:
            lodwlib.terminal_state(pos, np.zeros(3), 1.0)
        except InvalidInputError:
            return
        raise AssertionError(f"accepted position {pos!r}")


@settings(max_examples=30, deadline=None)
@given(
    st.one_of(bad_float, st.sampled_from(["a", None])),
    st.one_of(bad_float, st.floats(-10, -0.01), st.floats(1.571, 10)),
)
def test_compute_lodws_rejects_bad_surfaces(height: object, phi: float) -> None:
    for args in ((height, 1.0), (1.2, phi)):
        try:
            lodwlib.compute_lodws(*args)
        except InvalidInputError:
            continue
        raise AssertionError(f"accepted {args!r}")


def test_settings_type_checks() -> None:
    for call in (
        lambda: lodwlib.reachable(good, good, 0.5, limits="fast"),
        lambda: lodwlib.expected_cover_rate(good, good, 0.5, uncertainty=3),
        lambda: lodwlib.expected_cover_rate(good, good, 0.5, method="exact"),
        lambda: lodwlib.cover_rate(good, good, 0.5, method="montecarlo", samples=0),
        lambda: lodwlib.compute_lodws(1.2, 1.0, spec="x"),
    ):
        try:
            call()
        except InvalidInputError:
            continue
        raise AssertionError("accepted a bad settings object")


# ----------------------------------------------------------------- the CLI: any numbers, no traceback
cli_number = st.one_of(
    st.floats(-3, 3).map(lambda v: f"{v:.3g}"),
    st.floats(-3, 3).map(lambda v: f"{v:.3g}"),
    st.sampled_from(["nan", "inf", "-inf", "1e308", "-1e308", "1e6", "1e7", "-2e3", "abc", "1e", "0x10"]),
)


def cli_numbers(n: int) -> st.SearchStrategy[list[str]]:
    """``n`` numbers for a multi-number option, mostly; sometimes one fewer or one more."""
    return st.sampled_from([n, n, n, n - 1, n + 1]).flatmap(lambda k: st.lists(cli_number, min_size=k, max_size=k))


@settings(max_examples=40, deadline=None)
@given(
    st.sampled_from(["plan", "query"]),
    cli_numbers(9),
    cli_numbers(3),
    cli_numbers(3),
    st.sampled_from(["70", "-5", "nan", "95", "45"]),
)
def test_cli_numbers_never_traceback(cmd: str, quad: list[str], pos: list[str], vel: list[str], incl: str) -> None:
    """Whatever numbers (or words) the multi-number options get: exit 0/1/2, errors one line, no traceback."""
    from click.testing import CliRunner
    from lodw_cli.main import cli

    args = [cmd, "--inclination-deg", incl, "--surface-position", *pos, "--surface-velocity", *vel]
    if cmd == "plan":
        args += ["--quad-state", *quad]
    r = CliRunner().invoke(cli, args)
    assert r.exception is None or isinstance(r.exception, SystemExit), (args, r.exception)
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert "Traceback" not in r.stderr and "internal error" not in r.stderr + r.stdout, (args, r.stderr)
    if r.exit_code == 2:
        assert len(err) == 1 and err[0].startswith("lodw: error:"), (args, err)
        counts_ok = len(pos) == 3 and len(vel) == 3 and (cmd == "query" or len(quad) == 9)
        assert counts_ok or "numbers" in err[0], (args, err)
    else:
        assert r.exit_code in (0, 1), (args, r.exit_code)
        assert all(ln.startswith(("lodw: warning:", "lodw: no plan:")) for ln in err), (args, err)
    event(f"exit {r.exit_code}")
