"""The reproduction study (lodwlib.sim.study) at smoke size, its statistics, and the script over it.

The full study (``python scripts/reproduce_paper.py``) is not run here; see docs/results.md.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.stats import chi2
from script_module import load_script

from lodwlib.errors import InvalidInputError
from lodwlib.sim import METHODS, Scenario, mcnemar, outcomes, run_trials, wilson_interval
from lodwlib.sim.stats import holm, noninferiority
from lodwlib.sim.study import (
    ABLATIONS,
    HEADINGS,
    MARGIN,
    PAIRS,
    PX4_BLOCKS,
    StudyConfig,
    cochran_q,
    draw_figures,
    evaluate_goals,
    holm_across,
    holm_family,
    read_results,
    render_markdown,
    run_envelope,
    run_study,
    seed_kind,
    tables_text,
    wilson_consistent,
    write_results,
)
from lodwlib.sim.study.report import ablation_rows, seed_text
from lodwlib.sim.study.runner import TABLE_METHODS, px4_plant_factory, rotorpy_available, run_ablations

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "scripts", "reproduce_paper.py")


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory: pytest.TempPathFactory):
    pytest.importorskip("matplotlib")
    out = tmp_path_factory.mktemp("reproduce")
    with open(os.path.join(ROOT, "docs", "paper-results.json")) as f:
        paper = json.load(f)
    R = run_study(StudyConfig.preset("smoke"), paper=paper)
    drawn = draw_figures(R, out / "figures")
    R["figures"] = {k: os.path.relpath(v, out) for k, v in drawn.items()}
    write_results(R, out)
    return R, out


def test_outputs_exist(smoke_run) -> None:
    _, out = smoke_run
    for name in ("results.md", "results.json"):
        assert (out / name).stat().st_size > 0
    figs = ["plannercomp_a_durations.png", "plannercomp_b_min_tf_dis.png", "ocpcomp_trial.png", "success_maps.png"]
    for fig in figs + (["envelope.png"] if rotorpy_available() else []):
        data = (out / "figures" / fig).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", fig


def test_tables_have_the_methods(smoke_run) -> None:
    _, out = smoke_run
    md = (out / "results.md").read_text()
    R = read_results(out)
    assert set(R["sagittal"]) == set(TABLE_METHODS) and set(TABLE_METHODS) <= set(METHODS)
    for m in TABLE_METHODS:
        assert f"| {m.upper()} | sim |" in md
        s = R["sagittal"][m]
        assert s["trials"] == 3 and 0 <= s["successes"] <= 3
        lo, hi = s["ci95"]
        assert lo - 1e-12 <= s["success_rate"] <= hi + 1e-12  # the Wilson bound at 0 successes is ~1e-17
        assert sum(R["sagittal_outcomes"][m]) == s["successes"]
    for label in ("| OW | paper |", "| TE | paper |", "| OW+TR | paper |"):
        assert label in md
    assert "## Table I" in md and "## Table II" in md and "## Goals" in md and "## Caveats" in md
    pairs = {(t["a"], t["b"]) for t in R["sagittal_mcnemar"]}
    assert pairs == set(PAIRS)
    for t in R["sagittal_mcnemar"]:  # the stored test is the one of the stored outcomes
        assert t == {**t, **mcnemar(R["sagittal_outcomes"][t["a"]], R["sagittal_outcomes"][t["b"]])}
    statuses = {g["status"] for g in R["goals"]}
    assert all(st.split()[0] in ("PASS", "MISS", "REPORTED") for st in statuses) and len(R["goals"]) == 4


def test_maps_and_figures_are_linked(smoke_run) -> None:
    _, out = smoke_run
    md = (out / "results.md").read_text()
    R = read_results(out)
    mp = R["maps"]
    assert mp["inclinations"] == [50, 70] and mp["speeds"] == [0, 3] and mp["trials_per_cell"] == 1
    for m in ("ow+tr", "te+at"):
        assert len(mp[m]["rate"]) == 2 and all(len(row) == 2 for row in mp[m]["rate"])
    assert set(R["figures"]) == {"plannercomp_a", "plannercomp_b", "ocpcomp", "maps"} | (
        {"envelope"} if rotorpy_available() else set())
    for rel in R["figures"].values():
        assert f"]({rel})" in md


def test_figure_data_matches_the_trials(smoke_run) -> None:
    R, _ = smoke_run
    pc = R["figure_data"]["plannercomp"]
    for m in ("ow+at", "te+at"):
        assert sum(pc[m]["counts"]) == pc[m]["solved"] == R["solved_tf"][m]["n"]
        assert len(pc[m]["min_tf"]) == len(pc[m]["min_dis"]) == 3
    oc = R["figure_data"]["ocpcomp"]
    for m in ("ow+tr", "ow+at"):
        t = np.asarray(oc[m]["t"])
        assert t.size > 0 and np.all(np.diff(t) > 0) and oc["window"][0] <= t[0] and t[-1] <= oc["window"][1]
        assert oc[m]["success"] == R["ocp_trial"][m]["success"]


def test_heading_check_in_the_study(smoke_run) -> None:
    R, out = smoke_run
    md = (out / "results.md").read_text()
    hc = R["headings"]["ow+tr"]
    assert [r["heading_deg"] for r in hc["rows"]] == list(HEADINGS)
    assert all(r["trials"] == 1 and len(hc["outcomes"][f"{r['heading_deg']:g}"]) == 1 for r in hc["rows"])
    assert hc["consistent"] == wilson_consistent([r["successes"] for r in hc["rows"]], [1] * len(HEADINGS))
    assert hc["cochran_q"] == cochran_q([hc["outcomes"][f"{h:g}"] for h in HEADINGS])
    assert "## Heading check" in md and "| OW+TR | " in md.split("## Heading check")[1]


def test_rotorpy_rows_when_installed(smoke_run) -> None:
    R, _ = smoke_run
    try:
        import rotorpy  # noqa: F401
    except ImportError:
        assert "rotorpy_skipped" in R
        return
    assert R["rotorpy"]["0"]["summaries"]["ow+tr"]["trials"] == 1


def test_render_only_reproduces_the_markdown(smoke_run) -> None:
    """The script's --render-only rewrites the same text from results.json (no trial)."""
    _, out = smoke_run
    before = (out / "results.md").read_text()
    assert render_markdown(read_results(out)) == before
    assert load_script("reproduce_paper").main(["--render-only", "--out", str(out)]) == 0
    assert (out / "results.md").read_text() == before


def test_worlds_and_seed_of_the_parts(smoke_run) -> None:
    """The idealised references fly Scenario.idealised(), the px4 part Scenario(); the seed is stated by its kind."""
    R, out = smoke_run
    md = (out / "results.md").read_text()
    assert R["scenario"] == Scenario.idealised().to_dict()
    assert R["config"]["seed"] == 1_000_000 and seed_kind(R["config"]["seed"]) == "fresh"
    assert "fresh (seeds >= 10^6, never tuned on)" in md and "tuned on)" not in md.replace("never tuned on)", "")
    assert "development (seed < 1000, tuned on)" in seed_text(0) and seed_kind(999) == "development"
    assert seed_kind(1000) == "other" and "neither" in seed_text(5000)
    if rotorpy_available():
        assert R["px4"]["scenario"] == Scenario().to_dict()
        assert md.index("## Realistic flight, px4 plant") < md.index("## Idealised references") < md.index(
            "## Table I")
        assert tables_text(md).startswith("## Realistic flight")


@pytest.mark.skipif(not rotorpy_available(), reason="the px4 plant needs rotorpy")
def test_px4_tables_tests_and_goals(smoke_run) -> None:
    """Every px4 block's methods are in the markdown; its tests are the Holm family of the stored outcomes,
    recomputed here from noninferiority/mcnemar and holm(); the TR-vs-AT check and the goals follow the data."""
    R, out = smoke_run
    md = (out / "results.md").read_text()
    P, cfg = R["px4"], StudyConfig.preset("smoke")
    ran = [key for key, _, _, mf, tf in PX4_BLOCKS if getattr(cfg, mf) and getattr(cfg, tf) > 0]
    assert list(P["blocks"]) == ran == ["headline", "ruckig"]
    section = md.split("## Realistic flight, px4 plant")[1].split("## Idealised references")[0]
    for key, title, changes, mf, tf in PX4_BLOCKS:
        if key not in P["blocks"]:
            continue
        b = P["blocks"][key]
        assert b["methods"] == list(getattr(cfg, mf)) and b["changes"] == changes
        assert b["scenario"] == Scenario(**changes).to_dict()
        assert f"### {title[0].upper() + title[1:]}" in section
        for m in b["methods"]:
            s = b["summaries"][m]
            assert s["trials"] == getattr(cfg, tf) == len(b["outcomes"][m]) and s["successes"] == sum(b["outcomes"][m])
            assert f"| {m.upper()} | {s['successes']}/{s['trials']} = " in section
        o = b["outcomes"]
        raw = []
        for a, c, kind in (("ow+tr", "ow+at", "noninferiority"), ("ow+tr", "te+at", "mcnemar"),
                           ("ow+tr", "ow+tr-paper", "mcnemar"), ("ow+at+d", "ow+at", "mcnemar")):
            if a in o and c in o:
                raw.append((a, c, noninferiority(o[a], o[c], MARGIN) if kind == "noninferiority"
                            else mcnemar(o[a], o[c])))
        assert [(t["a"], t["b"]) for t in b["tests"]] == [(a, c) for a, c, _ in raw]
        assert [t["p_value"] for t in b["tests"]] == [r["p_value"] for _, _, r in raw]
        assert [t["p_holm"] for t in b["tests"]] == holm([r["p_value"] for _, _, r in raw])
        assert b["tests"] == holm_family(o)
    assert [c["block"] for c in P["thrust_never_hurts"]] == ["headline"]
    for c in P["thrust_never_hurts"]:
        o = P["blocks"][c["block"]]["outcomes"]
        assert c == {"block": c["block"], "a": "ow+tr", "b": "ow+at", **mcnemar(o["ow+tr"], o["ow+at"], "less")}
    head = P["blocks"]["headline"]["summaries"]["ow+tr"]
    goals = P["goals"]
    assert {g["status"] for g in goals} <= {"met", "missed"} and len(goals) == 4
    assert goals[0]["status"] == ("met" if head["success_rate"] >= 0.90 else "missed")
    assert "## Goals (issue 12)" in section and all(f"| {g['goal']} |" in section for g in goals)


@pytest.mark.skipif(not rotorpy_available(), reason="the px4 plant needs rotorpy")
def test_px4_trials_and_envelope_are_run_trials(smoke_run) -> None:
    """The headline's OW+TR and one envelope cell are run_trials called directly (Scenario(), the px4 plant)."""
    R, out = smoke_run
    P = R["px4"]
    direct = run_trials("ow+tr", Scenario(), trials=1, seed=R["config"]["seed"], plant=px4_plant_factory())
    assert outcomes(direct) == P["blocks"]["headline"]["outcomes"]["ow+tr"]
    env = P["envelope"]
    assert [tuple(c["index"]) for c in env["cells"]] == [(0, 0, 0), (0, 1, 0)]
    cell = env["cells"][1]
    sc = Scenario(inclination_deg=cell["inclination_deg"], speed=cell["speed"], heading_deg=cell["heading_deg"])
    direct = run_trials("ow+tr", sc, trials=1, seed=R["config"]["seed"], plant=px4_plant_factory())
    assert cell["successes"] == sum(outcomes(direct)) and cell["trials"] == 1
    md = (out / "results.md").read_text()
    assert f"| {cell['inclination_deg']:g} deg | {cell['successes']}/1 (" in md


def test_run_envelope_cells_against_run_trials() -> None:
    """run_envelope's cells, heading-major, are run_trials of the cell's scenario (sagittal plant, the same seeds)."""
    base = Scenario.idealised()
    env = run_envelope("te+at", base, [50.0, 70.0], [1.0, 3.0], [90.0, 0.0], 1, 7, "sagittal")
    assert [c["index"] for c in env["cells"]] == [[h, i, s] for h in range(2) for i in range(2) for s in range(2)]
    for c in env["cells"]:
        h, i, s = c["index"]
        assert (c["heading_deg"], c["inclination_deg"], c["speed"]) == ([90.0, 0.0][h], [50.0, 70.0][i], [1.0, 3.0][s])
        sc = base.replace(inclination_deg=c["inclination_deg"], speed=c["speed"], heading_deg=c["heading_deg"])
        assert c["successes"] == sum(outcomes(run_trials("te+at", sc, trials=1, seed=7, plant="sagittal")))


def test_holm_family_is_holm_over_the_tests_that_ran() -> None:
    rng = np.random.default_rng(21)
    for _ in range(20):
        o = {m: list(rng.random(30) < rng.uniform(0.3, 0.9)) for m in ("ow+tr", "ow+at", "te+at", "ow+at+d")}
        rows = holm_family(o)
        assert [(r["a"], r["b"], r["kind"]) for r in rows] == [
            ("ow+tr", "ow+at", "noninferiority"), ("ow+tr", "te+at", "mcnemar"), ("ow+at+d", "ow+at", "mcnemar")]
        raw = [noninferiority(o["ow+tr"], o["ow+at"], MARGIN)["p_value"], mcnemar(o["ow+tr"], o["te+at"])["p_value"],
               mcnemar(o["ow+at+d"], o["ow+at"])["p_value"]]
        assert [r["p_value"] for r in rows] == raw and [r["p_holm"] for r in rows] == holm(raw)
    assert holm_family({"ow+tr": [True]}) == []
    with pytest.raises(ValueError, match="kind"):
        holm_family({"a": [True], "b": [False]}, tests=(("a", "b", "ttest"),))


def test_holm_across_is_holm_over_every_blocks_tests() -> None:
    """One family over the blocks: Holm's step-down written out here (sorted p times the tests left, running
    maximum, capped at 1), put back in each block's order; never below a block's own Holm p; the goals use it."""
    rng = np.random.default_rng(8)
    for _ in range(20):
        blocks = {}
        for key in ("headline", "hold", "fast"):
            o = {m: list(rng.random(40) < rng.uniform(0.3, 0.9)) for m in ("ow+tr", "ow+at", "te+at")}
            blocks[key] = {"tests": holm_family(o) if rng.random() < 0.8 else [], "summaries": {}}
        wide = holm_across(blocks)
        flat = [(key, i, t["p_value"]) for key, b in blocks.items() for i, t in enumerate(b["tests"])]
        order = sorted(range(len(flat)), key=lambda j: flat[j][2])
        ref: dict[tuple[str, int], float] = {}
        running = 0.0
        for rank, j in enumerate(order):
            running = max(running, min(1.0, (len(flat) - rank) * flat[j][2]))
            ref[flat[j][0], flat[j][1]] = running
        assert list(wide) == list(blocks)
        for key, b in blocks.items():
            assert wide[key] == pytest.approx([ref[key, i] for i in range(len(b["tests"]))], abs=1e-12)
            assert all(w >= t["p_holm"] - 1e-12 for w, t in zip(wide[key], b["tests"], strict=True))
    # the headline's goals read the report-wide p: a test made significant in its block alone is not
    tests = [{"a": "ow+tr", "b": "ow+at", "kind": "noninferiority", "margin": MARGIN, "a_only": 9, "b_only": 1,
              "difference": 0.08, "p_value": 0.02, "p_holm": 0.02}]
    summ = {"ow+tr": {"success_rate": 0.9, "successes": 90, "trials": 100, "ci95": [0.83, 0.94]}}
    assert [g["status"] for g in evaluate_goals(summ, tests, "px4", "headline")] == ["met", "met"]
    assert [g["status"] for g in evaluate_goals(summ, tests, "px4", "headline", [0.08])] == ["met", "missed"]


def test_px4_goals_report_the_oracle_beside_each_rate_goal() -> None:
    """Where a block has a rate goal and flew the oracle, its rate follows the goal's row (REPORTED, from its
    own summary); a block without a rate goal, or without the oracle, gets no oracle row."""
    def summary(k: int) -> dict:
        return {"success_rate": k / 60, "successes": k, "trials": 60, "ci95": list(wilson_interval(k, 60))}

    for block in ("headline", "headwind", "fast", "hold"):
        summ = {"ow+tr": summary(47), "oracle": summary(59)}
        goals = evaluate_goals(summ, [], "px4", block)
        rows = [g for g in goals if g["goal"].startswith("the oracle")]
        if block == "hold":
            assert goals == [] and rows == []
            continue
        assert [g["status"] for g in goals] == ["missed", "REPORTED"] and goals[1] is rows[0]
        lo, hi = wilson_interval(59, 60)
        assert rows[0]["measured"] == f"98.3 % (59/60, Wilson 95 % {100 * lo:.1f}-{100 * hi:.1f} %)"
        assert rows[0]["plant"] == goals[0]["plant"] == f"px4, {block}"
        assert [g["status"] for g in evaluate_goals({"ow+tr": summary(59)}, [], "px4", block)] == ["met"]


def test_cochran_q_two_samples_is_mcnemar_chi_square() -> None:
    rng = np.random.default_rng(5)
    for _ in range(50):
        n = int(rng.integers(1, 40))
        a, b = rng.random(n) < rng.random(), rng.random(n) < rng.random()
        t = mcnemar(list(a), list(b))
        got = cochran_q([a, b])
        disc = t["a_only"] + t["b_only"]
        if disc == 0:
            assert got == {"q": 0.0, "df": 1, "p_value": 1.0}
        else:
            q = (t["a_only"] - t["b_only"]) ** 2 / disc
            assert got["q"] == pytest.approx(q) and got["p_value"] == pytest.approx(chi2.sf(q, 1))


def test_cochran_q_against_the_textbook_form() -> None:
    """Q = (k - 1) sum_j (C_j - C_mean)^2 / sum_i R_i (k - R_i) / k, over seeded random tables."""
    rng = np.random.default_rng(11)
    for _ in range(50):
        k, n = int(rng.integers(2, 6)), int(rng.integers(2, 30))
        x = rng.random((k, n)) < rng.random((k, 1))
        c, r = x.sum(axis=1), x.sum(axis=0)
        den = float(np.sum(r * (k - r))) / k
        got = cochran_q(x.tolist())
        if den == 0.0:
            assert got["p_value"] == 1.0
            continue
        q = (k - 1) * float(np.sum((c - c.mean()) ** 2)) / den
        assert got["q"] == pytest.approx(q) and got["df"] == k - 1
        assert got["p_value"] == pytest.approx(chi2.sf(q, k - 1))
        assert cochran_q(x[::-1].tolist())["q"] == pytest.approx(q)  # treatment order does not matter


def test_cochran_q_rejects_bad_shapes() -> None:
    with pytest.raises(InvalidInputError, match="samples"):
        cochran_q([[True, False]])
    with pytest.raises(InvalidInputError, match="samples"):
        cochran_q([[True], [False, True]])


def test_wilson_consistent() -> None:
    assert wilson_consistent([10, 10, 10], [20, 20, 20])
    assert not wilson_consistent([0, 20], [20, 20])
    rng = np.random.default_rng(3)
    for _ in range(100):  # brute force: every rate inside every other interval
        n = [int(v) for v in rng.integers(1, 50, size=int(rng.integers(2, 5)))]
        k = [int(rng.integers(0, m + 1)) for m in n]
        want = all(wilson_interval(k[j], n[j])[0] <= k[i] / n[i] <= wilson_interval(k[j], n[j])[1]
                   for i in range(len(n)) for j in range(len(n)) if i != j)
        assert wilson_consistent(k, n) == want


def test_config_presets_and_validation() -> None:
    assert StudyConfig.preset("smoke").trials == 3 and StudyConfig.preset("full") == StudyConfig()
    assert StudyConfig.preset("quick", trials=7).trials == 7
    with pytest.raises(InvalidInputError, match="preset"):
        StudyConfig.preset("huge")
    with pytest.raises(InvalidInputError, match="trials"):
        StudyConfig(trials=0)
    with pytest.raises(InvalidInputError, match="heading_methods"):
        StudyConfig(heading_methods=("ow+xx",))
    with pytest.raises(InvalidInputError, match="headings"):
        StudyConfig(headings=(90.0, 90.0))
    full = StudyConfig()
    assert full.seed == 1_000_000 and (full.px4_trials, full.px4_wind_trials, full.px4_fast_trials) == (100, 60, 100)
    assert full.envelope_trials == 8 and len(full.envelope_inclinations) * len(full.envelope_speeds) * len(
        full.envelope_headings) == 24
    assert StudyConfig(px4_methods=["ow+tr"]).px4_methods == ("ow+tr",)
    assert StudyConfig(envelope_speeds=[1, 2]).envelope_speeds == (1.0, 2.0)
    bad_values = {"px4_trials": -1, "px4_wind_trials": 1.5, "px4_fast_trials": True, "envelope_trials": -2,
                  "px4_methods": ("ow+tr", "xx"), "px4_hold_methods": "ow+tr", "px4_ruckig_methods": ("te",),
                  "px4_wind_methods": ("zz",), "px4_fast_methods": (1,), "envelope_method": "ow",
                  "envelope_speeds": (), "envelope_headings": ("a",), "envelope_inclinations": (95.0,)}
    for field, value in bad_values.items():
        with pytest.raises(InvalidInputError, match=field):
            StudyConfig(**{field: value})
    with pytest.raises(InvalidInputError, match="envelope_inclinations"):
        StudyConfig(envelope_inclinations=(float("nan"),))
    assert StudyConfig(envelope_trials=0, envelope_speeds=()).envelope_speeds == ()


def test_the_study_is_not_imported_with_the_library() -> None:
    code = ("import sys, lodwlib, lodwlib.sim\n"
            "assert 'lodwlib.sim.study' not in sys.modules and 'matplotlib' not in sys.modules\n"
            "import lodwlib.sim.study\n"
            "assert 'matplotlib' not in sys.modules\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_ablations_pair_each_variant_with_its_method() -> None:
    """One trial of every ablation: the thrust-stage methods and the polynomial family, each paired with the
    studied method it varies (and with OW+TR), and the markdown rows."""
    base = {"ow+tr": [True], "ow+at": [False], "te+at": [True], "te+tr": [False]}
    rows = run_ablations(StudyConfig.preset("smoke", trials=1), {"sagittal_outcomes": base})["sagittal"]
    assert [(r["method"], r["changes"], r["base"]) for r in rows] == [(m, c, b) for m, c, b, _ in ABLATIONS]
    for r in rows:
        got = [r["summary"]["successes"] == 1]
        assert r["vs_base"] == mcnemar(got, base[r["base"]]) and r["vs_ow+tr"] == mcnemar(got, base["ow+tr"])
    summaries = {m: {"successes": int(v[0]), "trials": 1, "success_rate": float(v[0]), "ci95": [0.0, 1.0]}
                 for m, v in base.items()}
    md = "\n".join(ablation_rows(rows, summaries))
    for _, _, _, label in ABLATIONS:
        assert f"| {label} |" in md
