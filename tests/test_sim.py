"""Closed-loop simulation: plant, car world, statistics, trials through the controller, runner and `lodw sim`."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.stats import binom

from lodwlib import GRAVITY, InvalidInputError, Library
from lodwlib.observer import DisturbanceObserver
from lodwlib.sim import (
    SUCCESS_BOX,
    SagittalPlant,
    Scenario,
    TrialLog,
    mcnemar,
    resolve_method,
    run_trial,
    run_trials,
    summarize,
    wilson_interval,
)
from lodwlib.sim.plant import roll_heading_quaternion as rq
from lodwlib.sim.world import CarWorld


@pytest.fixture(scope="module")
def library() -> Library:
    return Library.open()


# ---------------------------------------------------------------------------------------------- plant
def test_sagittal_hover_and_tilt() -> None:
    plant = SagittalPlant()
    m = plant.mass
    plant.reset(np.array([0.0, 0.0, 2.0]), np.zeros(3), rq(0.0), m * GRAVITY)
    for _ in range(600):
        plant.step(m * GRAVITY, rq(0.0), 1 / 600, np.zeros(3))
    st = plant.state()
    np.testing.assert_allclose(st.position, [0, 0, 2.0], atol=1e-9)
    np.testing.assert_allclose(st.acceleration, 0.0, atol=1e-9)
    # a constant tilt phi with thrust m g / cos(phi): level flight accelerating at -g tan(phi) in y
    phi = 0.2
    for _ in range(1200):
        plant.step(m * GRAVITY / math.cos(phi), rq(phi), 1 / 600, np.zeros(3))
    st = plant.state()
    assert abs(st.roll - phi) < 1e-3 and abs(st.roll_rate) < 1e-2
    drag = plant.params.drag * st.velocity[1] / m
    assert abs(st.acceleration[1] - (-GRAVITY * math.tan(phi) - drag)) < 2e-2
    assert abs(st.acceleration[2]) < 2e-2 and abs(st.thrust - m * GRAVITY / math.cos(phi)) < 1e-3
    np.testing.assert_allclose(st.body_axis, [0, -math.sin(st.roll), math.cos(st.roll)], atol=1e-15)


def test_sagittal_plant_at_any_heading_is_the_canonical_one_rotated() -> None:
    """The plant in the vertical plane of heading psi flies the canonical trajectory turned by psi - 90 deg."""
    rng = np.random.default_rng(0)
    for psi in rng.uniform(-math.pi, math.pi, 4):
        yaw = psi - math.pi / 2
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        a, b = SagittalPlant(), SagittalPlant(heading=psi)
        m = a.mass
        a.reset(np.array([0.0, 1.0, 2.0]), np.array([0.0, 3.0, 0.0]), rq(0.1), m * GRAVITY)
        b.reset(R @ [0.0, 1.0, 2.0], R @ [0.0, 3.0, 0.0], rq(0.1, yaw), m * GRAVITY)
        for k in range(300):
            roll = 0.4 * math.sin(k / 30)
            wind = np.array([0.0, -2.0, 0.3])
            a.step(m * GRAVITY * 1.1, rq(roll), 1 / 600, wind)
            b.step(m * GRAVITY * 1.1, rq(roll, yaw), 1 / 600, R @ wind)
        sa, sb = a.state(), b.state()
        np.testing.assert_allclose(sb.position, R @ sa.position, atol=1e-9)
        np.testing.assert_allclose(sb.velocity, R @ sa.velocity, atol=1e-9)
        np.testing.assert_allclose(sb.body_axis, R @ sa.body_axis, atol=1e-9)
        assert sb.plane_angle(R @ [0.0, 1.0, 0.0]) == pytest.approx(sa.roll, abs=1e-9)


def test_sagittal_limits_and_lag() -> None:
    plant = SagittalPlant()
    p = plant.params
    plant.reset(np.zeros(3), np.zeros(3), rq(0.0), 0.0)
    plant.step(1e3, rq(0.0), p.motor_time_constant, np.zeros(3))  # thrust command clipped to max_thrust
    st = plant.state()
    assert 0.5 * p.max_thrust < st.thrust < (1 - math.exp(-1.0)) * p.max_thrust * 1.05
    plant.reset(np.zeros(3), np.zeros(3), rq(0.0), p.mass * GRAVITY)
    plant.step(p.mass * GRAVITY, rq(3.0), 1e-3, np.zeros(3))  # huge roll step: moment saturates
    assert abs(plant.state().roll_rate - p.max_moment / p.inertia * 1e-3) < 1e-6


def test_wind_drags_towards_the_wind() -> None:
    plant = SagittalPlant()
    m = plant.mass
    plant.reset(np.zeros(3), np.zeros(3), rq(0.0), m * GRAVITY)
    plant.step(m * GRAVITY, rq(0.0), 1 / 600, np.array([0.0, -4.0, 0.0]))
    st = plant.state()
    assert st.velocity[1] < 0.0
    assert st.acceleration[1] == pytest.approx((-4.0 - st.velocity[1]) * plant.params.drag / m, rel=1e-9)


def test_disturbance_observer_finds_the_drag() -> None:
    """In a constant headwind at hover the observer (told the commanded thrust only) converges to the drag."""
    plant = SagittalPlant()
    m = plant.mass
    plant.reset(np.array([0.0, 0.0, 2.0]), np.zeros(3), rq(0.0), m * GRAVITY)
    obs = DisturbanceObserver(0.1, plant.thrust_time_constant)
    wind = np.array([0.0, -5.0, 0.0])
    for _ in range(30):
        obs.command(m * GRAVITY)
        for _ in range(20):
            plant.step(m * GRAVITY, rq(0.0), 1 / 600, wind)
        st = plant.state()
        d = obs.update(1 / 30, st.acceleration, st.body_axis, m)
    st = plant.state()
    want = plant.params.drag * (wind - st.velocity) / m
    np.testing.assert_allclose(d, want, atol=2e-3)
    assert d[1] < -0.2


# ---------------------------------------------------------------------------------------------- world
def test_car_ramps_to_speed_with_bounded_fluctuation() -> None:
    sc = Scenario.idealised(speed=3.0)  # the paper's car: the jitter only (the slow processes: test_world.py)
    car = CarWorld(sc, np.random.default_rng(1))
    t = 0.0
    speeds = []
    while t < 5.0:
        car.redraw()
        assert abs(car.offset[1]) <= sc.vel_fluct_y and abs(car.offset[2]) <= sc.vel_fluct_z
        for _ in range(sc.substeps):
            car.advance(sc.dt)
            t += sc.dt
        speeds.append(car.nominal)
    assert speeds[0] == pytest.approx(1.5 / 30, rel=1e-9)
    assert speeds[-1] == 3.0 and min(speeds) > 0
    # position integrates the velocity: 3 m/s after 2 s of ramp -> y = 3 + 3 (t - 2) + fluctuation
    assert abs(car.position[1] - (3.0 + 3.0 * (t - 2.0))) < 0.3
    back = CarWorld(Scenario(speed=-1.0), np.random.default_rng(1))
    for _ in range(60):
        back.advance(0.05)
    assert back.nominal == -1.0


def test_car_world_at_any_heading() -> None:
    """The world at heading psi is the canonical one turned about z: same draws, rotated vectors."""
    for psi_deg in (0.0, 37.0, 180.0, -120.0):
        a = CarWorld(Scenario(), np.random.default_rng(7))
        b = CarWorld(Scenario(heading_deg=psi_deg), np.random.default_rng(7))
        yaw = math.radians(psi_deg - 90.0)
        c, s_ = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
        assert a.wind_seed == b.wind_seed
        for k in range(90):
            a.redraw(), b.redraw()
            for _ in range(20):
                a.advance(1 / 600), b.advance(1 / 600)
            da, db = a.detect(k / 30), b.detect(k / 30)
            np.testing.assert_allclose(db.position - [0, 0, 1.2], R @ (da.position - [0, 0, 1.2]), atol=1e-9)
            np.testing.assert_allclose(db.normal, R @ da.normal, atol=1e-12)
        np.testing.assert_allclose(b.velocity, R @ a.velocity, atol=1e-12)
        np.testing.assert_allclose(b.normal, R @ a.normal, atol=1e-12)
        # the window faces backwards: its normal's horizontal part is against the direction of travel
        assert b.normal @ b.direction < 0 and abs(b.tangent @ b.normal) < 1e-12


# ---------------------------------------------------------------------------------------------- stats
def test_wilson_interval_known_values() -> None:
    lo, hi = wilson_interval(7, 10)
    assert lo == pytest.approx(0.3968, abs=1e-4) and hi == pytest.approx(0.8922, abs=1e-4)
    z = 1.959963984540054  # the score interval's closed form, as Wilson (1927) has it
    for n in (1, 7, 50, 301):
        for k in range(n + 1):
            p, den = k / n, 1.0 + z * z / n
            centre = (p + z * z / (2 * n)) / den
            half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
            assert wilson_interval(k, n) == pytest.approx((centre - half, centre + half), abs=1e-12)
    for n in (3, 20, 500):
        assert wilson_interval(0, n)[0] == 0.0 and wilson_interval(n, n)[1] == 1.0
    rng = np.random.default_rng(3)
    for _ in range(50):  # coverage sanity: the interval contains the point estimate
        n = int(rng.integers(1, 300))
        k = int(rng.integers(0, n + 1))
        lo, hi = wilson_interval(k, n)
        assert lo <= k / n <= hi


def test_mcnemar_against_brute_force() -> None:
    rng = np.random.default_rng(4)
    for _ in range(30):
        a = rng.random(60) < rng.uniform(0.2, 0.9)
        b = rng.random(60) < rng.uniform(0.2, 0.9)
        r = mcnemar(list(a), list(b))
        n10, n01 = int(np.sum(a & ~b)), int(np.sum(b & ~a))
        assert (r["a_only"], r["b_only"]) == (n10, n01)
        n = n10 + n01
        # brute force: probability of a split at least as extreme, under p = 1/2
        probs = [binom.pmf(i, n, 0.5) for i in range(n + 1)]
        extreme = sum(p for i, p in enumerate(probs) if p <= probs[n10] * (1 + 1e-9))
        assert r["p_value"] == pytest.approx(min(1.0, extreme), rel=1e-6, abs=1e-12)
    assert mcnemar([True] * 5, [True] * 5)["p_value"] == 1.0


def test_one_sided_mcnemar_against_brute_force() -> None:
    """``less``: the probability, under p = 1/2, of at most a's discordant wins; ``greater``: at least."""
    rng = np.random.default_rng(9)
    for _ in range(30):
        a = rng.random(40) < rng.uniform(0.2, 0.9)
        b = rng.random(40) < rng.uniform(0.2, 0.9)
        n10, n01 = int(np.sum(a & ~b)), int(np.sum(b & ~a))
        n = n10 + n01
        probs = [math.comb(n, i) / 2 ** n for i in range(n + 1)]
        less, greater = mcnemar(list(a), list(b), "less"), mcnemar(list(a), list(b), "greater")
        assert (less["a_only"], less["b_only"]) == (n10, n01)
        assert less["p_value"] == pytest.approx(sum(probs[: n10 + 1]), rel=1e-9)
        assert greater["p_value"] == pytest.approx(sum(probs[n10:]), rel=1e-9)
        assert mcnemar(list(b), list(a), "less")["p_value"] == pytest.approx(greater["p_value"], rel=1e-9)
    assert mcnemar([True, False], [True, False], "less")["p_value"] == 1.0
    with pytest.raises(InvalidInputError, match="alternative"):
        mcnemar([True], [False], "worse")


def test_methods_and_scenario_validation() -> None:
    assert resolve_method("ow") == "ow+at" and resolve_method("te") == "te+at"
    with pytest.raises(InvalidInputError):
        resolve_method("fast")
    for bad in ({"inclination_deg": 95}, {"substeps": 5}, {"detect_noise": -1}, {"speed": math.nan},
                {"trajectory_family": "quintic"}):
        with pytest.raises(InvalidInputError):
            Scenario(**bad)
    assert Scenario.from_dict(Scenario().to_dict()) == Scenario()


# ---------------------------------------------------------------------------------------------- trials
def test_trial_is_deterministic_and_paired(library: Library) -> None:
    sc = Scenario()
    a = run_trial("ow+tr", sc, 5, 3, library)
    b = run_trial("ow+tr", sc, 5, 3, library)
    assert a == b
    # the same trial index of another method sees the same car: identical until the planners differ
    log_ow, log_te = TrialLog(), TrialLog()
    run_trial("ow+at", sc, 5, 3, library, log=log_ow)
    run_trial("te+at", sc, 5, 3, library, log=log_te)
    n = 40  # following mode (before the manoeuvre) is the same for every method
    np.testing.assert_array_equal(np.array(log_ow.surface[:n]), np.array(log_te.surface[:n]))
    np.testing.assert_array_equal(np.array(log_ow.quad[:n]), np.array(log_te.quad[:n]))


def test_thrust_stage_methods_change_only_the_attitude_stage(library: Library) -> None:
    """In wind, ``tr-paper`` flies differently from ``tr`` and ``at+d`` from ``at``, but only from the
    attitude stage on: the same plans (every solved ``T_f``) up to it."""
    sc = Scenario.idealised(wind=3.0)  # reaches the attitude stage and regulates
    for variant, base in (("ow+tr-paper", "ow+tr"), ("ow+at+d", "ow+at"), ("te+at+d", "te+at")):
        a, b = run_trial(variant, sc, 0, 1, library), run_trial(base, sc, 0, 1, library)
        assert a.impact != b.impact, variant
        assert a.solved_tf == b.solved_tf and a.min_tf == b.min_tf, variant


def test_trajectory_family_is_a_scenario_field(library: Library) -> None:
    """``Scenario(trajectory_family="ruckig")`` flies TE and OW with ruckig's segments, not the default
    quintics (a different flight)."""
    jerk = Scenario.idealised(trajectory_family="ruckig")
    assert Scenario().trajectory_family == "polynomial"
    for m in ("te+at", "ow+tr"):
        a, b = run_trial(m, jerk, 0, 2, library), run_trial(m, Scenario.idealised(), 0, 2, library)
        assert a.solved_tf and a.solved_tf != b.solved_tf, m
        assert a.impact is not None, m


def test_trial_verdicts_follow_the_success_box(library: Library) -> None:
    results = [run_trial(m, Scenario(), 0, i, library) for m in ("ow+tr", "te+at") for i in range(6)]
    for r in results:
        if r.impact is not None and r.reason != "missed the surface":
            inside = all(lo <= r.impact[k] <= hi for k, (lo, hi) in SUCCESS_BOX.items())
            assert r.success == inside
        assert r.success == (r.reason == "success")
        if r.solved_tf:
            assert r.min_tf == r.solved_tf[-1] and r.min_dis > 0
    assert any(r.success for r in results)


def test_perfect_world_perches(library: Library) -> None:
    """No noise, no fluctuation, no latency: the oracle-informed OW+TR perches in every trial."""
    sc = Scenario.idealised(detect_noise=0.0, vel_fluct_y=0.0, vel_fluct_z=0.0)
    res = [run_trial("oracle", sc, 0, i, library) for i in range(3)]
    assert all(r.success for r in res), [r.reason for r in res]
    for r in res:
        assert abs(r.impact["p_ry"]) < 0.05


def test_run_trials_parallel_equals_serial_and_summary(library: Library) -> None:
    serial = run_trials("te", trials=4, seed=1, jobs=1)
    parallel = run_trials("te", trials=4, seed=1, jobs=2)
    assert serial == parallel and [r.seed for r in serial] == [0, 1, 2, 3]
    s = summarize(serial)
    assert s["method"] == "te+at" and s["trials"] == 4 and s["successes"] == sum(r.success for r in serial)
    assert s["ci95"] == list(wilson_interval(s["successes"], 4))
    assert sum(s["failures_by_reason"].values()) == 4 - s["successes"]
    touched = [r.impact for r in serial if r.impact is not None]
    if touched:
        assert s["rms_p_ry"] == pytest.approx(math.sqrt(np.mean([i["p_ry"] ** 2 for i in touched])))
        assert s["rmse_v_rz"] == pytest.approx(math.sqrt(np.mean([(i["v_rn"] + 1.25) ** 2 for i in touched])))
    with pytest.raises(InvalidInputError):
        run_trials("ow", trials=0)
    with pytest.raises(InvalidInputError):
        run_trials("ow", plant="gazebo")


# ---------------------------------------------------------------------------------------------- CLI
def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "lodw_cli", *args], capture_output=True, text=True, timeout=600)


def test_cli_sim_json_log_plot(tmp_path) -> None:
    log, png = tmp_path / "sim.h5", tmp_path / "sim.png"
    r = _run("sim", "--trials", "3", "--jobs", "2", "--json", "--log", str(log), "--plot", str(png))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    keys = {"method", "trials", "successes", "success_rate", "ci95", "avg_min_tf", "avg_min_dis", "rms_p_ry",
            "rmse_v_ry", "rmse_v_rz", "failures_by_reason"}
    assert keys <= set(out) and out["method"] == "ow+tr" and out["trials"] == 3
    import h5py

    with h5py.File(log, "r") as f:
        assert list(f["trials/trial"][()]) == [0, 1, 2]
        assert int(f["trials/success"][()].sum()) == out["successes"]
        assert json.loads(f.attrs["summary_json"])["successes"] == out["successes"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = _run("sim", "--trials", "2", "--method", "te")
    assert r.returncode == 0 and "sim te+at on sagittal" in r.stdout


@pytest.mark.parametrize("args", [["--method", "xx"], ["--trials", "0"], ["--speed", "nan"], ["--plant", "gazebo"],
                                  ["--inclination-deg", "120"], ["--library", "/nonexistent.h5"]])
def test_cli_sim_errors_one_line(args: list[str]) -> None:
    r = _run("sim", "--trials", "1", *args)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("lodw: error:"), r.stderr


def test_holm_against_brute_force() -> None:
    """Holm's step-down adjustment equals its definition, max over j <= rank of (m - j) p_(j), capped at 1."""
    from lodwlib.sim.stats import holm

    rng = np.random.default_rng(5)
    for _ in range(50):
        p = list(rng.uniform(0, 0.3, rng.integers(1, 8)))
        adj = holm(p)
        order = np.argsort(p, kind="stable")
        m = len(p)
        for rank, i in enumerate(order):
            ref = min(1.0, max((m - j) * p[order[j]] for j in range(rank + 1)))
            assert adj[i] == pytest.approx(ref)


def test_noninferiority_analytic_cases() -> None:
    """Identical outcomes: non-inferior with enough trials, not with four; a large deficit is not; the z of a
    case against Tango's statistic with the restricted MLE found by brute force."""
    from lodwlib.sim.stats import noninferiority

    same = [True] * 90 + [False] * 10
    assert noninferiority(same, same, 0.03)["p_value"] < 0.05
    assert noninferiority(same[:4], same[:4], 0.03)["p_value"] > 0.3  # no discordant pair is not evidence
    worse = [False] * 20 + [True] * 80
    better = [True] * 100
    assert noninferiority(worse, better, 0.03)["p_value"] > 0.99
    a = [True] * 50 + [False] * 50
    b = [True] * 45 + [False] * 5 + [True] * 3 + [False] * 47  # a_only 5, b_only 3
    r = noninferiority(a, b, 0.03)
    assert (r["a_only"], r["b_only"]) == (5, 3) and r["difference"] == pytest.approx(0.02)
    # the restricted MLE of the b-only probability q under p10 - p01 = -0.03, by a fine grid of the likelihood
    n, n10, n01, m = 100, 5, 3, 0.03
    q = np.linspace(m + 1e-9, (1 + m) / 2 - 1e-9, 2_000_001)
    loglik = n10 * np.log(q - m) + n01 * np.log(q) + (n - n10 - n01) * np.log(1 - 2 * q + m)
    q_hat = q[np.argmax(loglik)]
    z = (n10 - n01 + n * m) / math.sqrt(n * (2 * q_hat - m - m * m))
    assert r["z"] == pytest.approx(z, rel=1e-5)
    assert r["p_value"] == pytest.approx(0.5 * math.erfc(z / math.sqrt(2)), rel=1e-4)
    with pytest.raises(ValueError):
        noninferiority(a, b, 0.0)


@pytest.mark.parametrize(("n", "m", "p01", "lowest"), [(100, 0.05, 0.15, 0.03), (30, 0.03, 0.05, 0.0)])
def test_noninferiority_keeps_its_level(n, m, p01, lowest) -> None:
    """Under H0's boundary (p_a - p_b = -margin) the test rejects at 0.05 in at most about 5 % of seeded samples,
    also with few discordant pairs (30 pairs, 2 % a-only: the Wald test rejects in 23 % there)."""
    from lodwlib.sim.stats import noninferiority

    rng = np.random.default_rng(7)
    rejections, draws = 0, 2000
    for _ in range(draws):
        cell = rng.choice(3, size=n, p=[p01 - m, p01, 1 - 2 * p01 + m])  # 0: a only, 1: b only, 2: concordant
        rejections += noninferiority(list(cell == 0), list(cell == 1), m)["p_value"] < 0.05
    assert lowest <= rejections / draws < 0.07
