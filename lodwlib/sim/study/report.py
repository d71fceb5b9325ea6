"""The text of the reproduction study: ``results.md`` and ``results.json`` from the data of :func:`run_study`.

Everything ``results.md`` shows is in the data first, so :func:`render_markdown` can rewrite the text from a
stored ``results.json`` without running a trial.  The goals (issue 12's on the px4 plant, issue 5's on the
idealised references) are re-evaluated from the stored summaries and tests by :func:`refresh_goals`
(their wording may change between runs).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .. import SUCCESS_BOX, wilson_interval
from .px4 import holm_across, seed_kind
from .runner import MAP_METHODS, terminal_window

__all__ = [
    "GOAL_SIGNIFICANCE",
    "PAPER_LABEL",
    "PX4_GOAL_RATES",
    "envelope_table",
    "px4_section",
    "seed_text",
    "evaluate_goals",
    "read_results",
    "refresh_goals",
    "render_markdown",
    "tables_text",
    "write_results",
]

#: The paper's row labels for our methods.
PAPER_LABEL = {"ow+tr": "OW+TR", "ow+at": "OW", "te+at": "TE", "te+tr": "TE+TR", "oracle": "oracle"}
#: Issue 12's goals on OW+TR's success rate, by px4 block (:data:`~lodwlib.sim.study.runner.PX4_BLOCKS`):
#: (rate, short name of the configuration).
PX4_GOAL_RATES = {"headline": (0.90, "the paper's conditions"), "headwind": (0.85, "2 m/s headwind"),
                  "fast": (0.90, "3.5 m/s into 60 deg")}
#: Level of the px4 goals' tests (Holm-adjusted p of the non-inferiority test; one-sided p of "TR worse").
GOAL_SIGNIFICANCE = 0.05


def seed_text(seed: int) -> str:
    """The seed and its kind: fresh (never tuned on) or development (tuned on)."""
    kind = seed_kind(seed)
    if kind == "fresh":
        return f"seed {seed}: fresh (seeds >= 10^6, never tuned on)"
    if kind == "development":
        return f"seed {seed}: development (seed < 1000, tuned on)"
    return f"seed {seed}: neither a development seed (< 1000, tuned on) nor a fresh one (>= 10^6)"


def _stage_feedback_text(sc: dict[str, Any]) -> str:
    """The attitude stage's position feedback of a recorded scenario, for the report's prose."""
    if "stage_kp" not in sc:
        return "the attitude stage's position feedback not recorded"
    if sc["stage_kp"] == 0.0 and sc["stage_kd"] == 0.0:
        return "the attitude stage open loop in position (`stage_kp = stage_kd = 0`)"
    return (f"the attitude stage's position feedback `stage_kp = {sc['stage_kp']:g}`, `stage_kd = {sc['stage_kd']:g}` "
            "(`docs/controller.md`)")


def fmt(x: Any, nd: int = 2) -> str:
    """``x`` with ``nd`` decimals, ``-`` for None or a non-finite value."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{nd}f}"


def low_incl_text(mp: dict[str, Any]) -> str:
    """The sentence on the inclinations below the map (empty when none were run)."""
    low = mp.get("low_inclination") or {}
    if not low:
        return ""
    parts = []
    for m, cells in low.items():
        parts.append(f"{m.upper()} " + ", ".join(
            f"{inc} deg: {c['successes']}/{c['trials']}"
            + (f" ({'; '.join(f'{k} {v}' for k, v in c['failures_by_reason'].items())})" if c["failures_by_reason"]
               else "") + (f", {c['never_planned']} never solved a plan" if c["never_planned"] else "")
            for inc, c in cells.items()))
    return (" Below the map, at the frozen speed (3 m/s), the same number of trials per inclination: "
            + "; ".join(parts) + ".")



def _px4_goals(summ: dict[str, Any], tests: list[dict[str, Any]], block: str,
               family_p: Sequence[float] | None = None) -> list[dict[str, Any]]:
    goals = []
    target, where = PX4_GOAL_RATES.get(block, (None, block))
    if target is not None and "ow+tr" in summ:
        s = summ["ow+tr"]
        goals.append({"goal": f"OW+TR >= {100 * target:.0f} % at {where}", "plant": f"px4, {block}",
                      "measured": f"{100 * s['success_rate']:.1f} % ({s['successes']}/{s['trials']}, Wilson 95 % "
                                  f"{100 * s['ci95'][0]:.1f}-{100 * s['ci95'][1]:.1f} %)",
                      "status": "met" if s["success_rate"] >= target else "missed"})
        if "oracle" in summ:
            o = summ["oracle"]
            goals.append({"goal": f"the oracle at {where} (OW+TR told the car's true state: what a perfect "
                                  "surface estimate reaches)", "plant": f"px4, {block}",
                          "measured": f"{100 * o['success_rate']:.1f} % ({o['successes']}/{o['trials']}, Wilson "
                                      f"95 % {100 * o['ci95'][0]:.1f}-{100 * o['ci95'][1]:.1f} %)",
                          "status": "REPORTED"})
    if block != "headline":
        return goals
    adjusted = [t["p_holm"] for t in tests] if family_p is None else list(family_p)
    over = "this configuration's tests" if family_p is None else "every px4 test reported"
    i = next((i for i, t in enumerate(tests)
              if t["kind"] == "noninferiority" and (t["a"], t["b"]) == ("ow+tr", "ow+at")), None)
    if i is not None:
        ni, p = tests[i], adjusted[i]
        goals.append({"goal": f"OW+TR not worse than OW+AT by {100 * ni['margin']:g} points (paired "
                              f"non-inferiority, Holm p < {GOAL_SIGNIFICANCE:g})", "plant": "px4, headline",
                      "measured": f"{ni['a_only']} OW+TR only, {ni['b_only']} OW+AT only, difference "
                                  f"{100 * ni['difference']:+.1f} points, p = {ni['p_value']:.2g}, Holm p = "
                                  f"{p:.2g} (over {over})",
                      "status": "met" if p < GOAL_SIGNIFICANCE else "missed"})
    i = next((i for i, t in enumerate(tests) if (t["a"], t["b"]) == ("ow+tr", "te+at")), None)
    if i is not None:
        te, p = tests[i], adjusted[i]
        a, b = summ["ow+tr"], summ["te+at"]
        verdict = ("OW+TR better" if te["a_only"] > te["b_only"] else "TE+AT better") \
            if p < GOAL_SIGNIFICANCE else "no significant difference"
        goals.append({"goal": "OW+TR tested against TE+AT (exact McNemar, Holm)", "plant": "px4, headline",
                      "measured": f"OW+TR {100 * a['success_rate']:.1f} %, TE+AT {100 * b['success_rate']:.1f} %; "
                                  f"{te['a_only']} / {te['b_only']} discordant, Holm p = {p:.2g} (over {over}): "
                                  f"{verdict}",
                      "status": "met"})
    return goals


def _thrust_goal(checks: list[dict[str, Any]]) -> dict[str, Any]:
    worse = [c for c in checks if c["p_value"] < GOAL_SIGNIFICANCE]
    return {"goal": f"TR never significantly worse than AT (OW+TR vs OW+AT, one-sided exact McNemar, "
                    f"p < {GOAL_SIGNIFICANCE:g} in no configuration)", "plant": "px4, every configuration with both",
            "measured": "; ".join(f"{c['block']}: {c['a_only']} TR only / {c['b_only']} AT only, p = {c['p_value']:.2g}"
                                  for c in checks) or "no configuration ran both",
            "status": ("missed" if worse else "met") if checks else "missed"}


def evaluate_goals(summ: dict[str, Any], tests: list[dict[str, Any]], plant: str,
                   block: str | None = None, family_p: Sequence[float] | None = None) -> list[dict[str, Any]]:
    """The goals of one plant's comparison with the measured numbers and their status.

    On the idealised references (``plant`` ``"sagittal"`` or RotorPy) the goals of issue 5, PASS /
    MISS / REPORTED, from summaries and McNemar tests (:func:`~lodwlib.sim.study.runner.pair_tests`).
    On ``plant="px4"`` issue 12's goals of the px4 ``block`` (:data:`PX4_GOAL_RATES`; at the
    headline also the non-inferiority of OW+TR against OW+AT and the test against TE+AT), met /
    missed, from the block's summaries and its tests, Holm-corrected over ``family_p`` when given (the tests'
    adjusted p over a larger family, :func:`~lodwlib.sim.study.px4.holm_across`), else over the block's own
    family (``p_holm``, :func:`~lodwlib.sim.study.px4.holm_family`).
    """
    if plant == "px4":
        return _px4_goals(summ, tests, block or "headline", family_p)
    rate = {m: s["success_rate"] for m, s in summ.items()}
    goals = []
    t = next((x for x in tests if x["a"] == "ow+tr" and x["b"] == "te+at"), None)
    if t is not None:
        ok = t["difference"] >= 0.30 and t["p_value"] < 0.01
        goals.append({"goal": "OW+TR beats TE+AT by >= 30 points with McNemar p < 0.01", "plant": plant,
                      "measured": f"{100 * t['difference']:+.1f} points (OW+TR {100 * t['rate_a']:.1f} %, "
                                  f"TE+AT {100 * t['rate_b']:.1f} %), p = {t['p_value']:.2g}",
                      "status": "PASS" if ok else "MISS"})
    if all(m in rate for m in ("ow+tr", "ow+at", "te+at")):
        ok = rate["ow+tr"] >= rate["ow+at"] >= rate["te+at"]
        sig = {f"{x['a']} vs {x['b']}": x["p_value"] for x in tests
               if (x["a"], x["b"]) in (("ow+tr", "ow+at"), ("ow+at", "te+at"))}
        goals.append({"goal": "OW+TR >= OW >= TE (as in the paper)", "plant": plant,
                      "measured": f"{100 * rate['ow+tr']:.1f} % >= {100 * rate['ow+at']:.1f} % >= "
                                  f"{100 * rate['te+at']:.1f} % (McNemar " +
                                  ", ".join(f"{k}: p = {v:.2g}" for k, v in sig.items()) + ")",
                      "status": ("PASS (trivially: all 0 %)" if ok and rate["ow+tr"] == 0.0 else "PASS") if ok
                      else "MISS"})
    if "ow+tr" in summ and plant == "sagittal":
        s = summ["ow+tr"]
        goals.append({"goal": "OW+TR success >= 90 % at the frozen scenario (sagittal plant)", "plant": plant,
                      "measured": f"{100 * s['success_rate']:.1f} % ({s['successes']}/{s['trials']}, Wilson 95 % "
                                  f"{100 * s['ci95'][0]:.1f}-{100 * s['ci95'][1]:.1f} %)",
                      "status": "PASS" if s["success_rate"] >= 0.90 else "MISS"})
    if "oracle" in summ:
        s = summ["oracle"]
        t2 = next((x for x in tests if x["a"] == "oracle" and x["b"] == "ow+tr"), None)
        extra = f"; oracle - OW+TR = {100 * t2['difference']:+.1f} points, p = {t2['p_value']:.2g}" if t2 else ""
        goals.append({"goal": "the oracle's rate (information bound of the planner; reported)", "plant": plant,
                      "measured": f"{100 * s['success_rate']:.1f} % ({s['successes']}/{s['trials']}, Wilson 95 % "
                                  f"{100 * s['ci95'][0]:.1f}-{100 * s['ci95'][1]:.1f} %){extra}",
                      "status": "REPORTED"})
    return goals



def _pct(s: Mapping[str, Any]) -> str:
    return (f"{s['successes']}/{s['trials']} = {100 * s['success_rate']:.0f} % "
            f"[{100 * s['ci95'][0]:.0f}, {100 * s['ci95'][1]:.0f}]")


def envelope_table(env: Mapping[str, Any], heading_index: int) -> list[str]:
    """Markdown table (lines) of one heading of :func:`~lodwlib.sim.study.px4.run_envelope`'s result: inclination
    rows, car speed columns, ``successes/trials`` and the Wilson 95 % interval in every cell."""
    cells = {tuple(c["index"]): c for c in env["cells"]}
    L = ["| inclination \\ speed | " + " | ".join(f"{v:g} m/s" for v in env["speeds"]) + " |",
         "|---" * (len(env["speeds"]) + 1) + "|"]
    for i, incl in enumerate(env["inclinations"]):
        row = []
        for k in range(len(env["speeds"])):
            c = cells[heading_index, i, k]
            row.append(f"{c['successes']}/{c['trials']} ({100 * c['ci95'][0]:.0f}-{100 * c['ci95'][1]:.0f} %)")
        L.append(f"| {incl:g} deg | " + " | ".join(row) + " |")
    return L


def px4_section(P: Mapping[str, Any], figure: str | None = None) -> list[str]:
    """Markdown of the px4 part (:func:`~lodwlib.sim.study.runner.run_px4`): every block's table and tests, the
    TR-vs-AT check, the envelope (``figure``: its image, relative to results.md), and issue 12's goals
    (``P["goals"]``, from :func:`refresh_goals`)."""
    sc = P["scenario"]
    family = holm_across(P["blocks"])
    L = ["## Realistic flight, px4 plant", "",
         "`Scenario()`, the realistic world of issue 12: the car's speed wanders (Ornstein-Uhlenbeck, std "
         f"{sc['fluct_std']:g} m/s, {sc['fluct_tau']:g} s) and its body bumps (std {sc['bump_std']:g} m); the "
         f"controller is told what a flight controller knows: a state {1000 * sc['state_latency']:.0f} ms old "
         f"with noise (position {sc['position_noise']:g} m, velocity {sc['velocity_noise']:g} m/s, attitude "
         f"{sc['attitude_noise_deg']:g} deg), detections at {sc['detection_rate']:g} Hz "
         f"{1000 * sc['detection_latency']:.0f} ms late, and its setpoint acts "
         f"{1000 * sc['compute_delay']:.0f} ms later. The plant is the px4 plant (`docs/px4-plant.md`: PX4's "
         f"attitude P, rate PID and mixer on RotorPy's rotor-level model), offboard mode `{P['offboard_mode']}`, "
         f"PX4's default parameters, its hover-thrust estimate wrong by up to +-{100 * sc['hover_thrust_error']:.0f} "
         f"%; trajectory family `{sc['trajectory_family']}`, `past_contact = \"{sc['past_contact']}\"`, "
         f"{_stage_feedback_text(sc)}. Trial `i` "
         "has the same car, sensors and wind for every method and every configuration (paired). Success with its "
         "Wilson 95 % interval; phi error: the roll error where the contact point crosses the surface plane "
         "(mean +- sd over the trials that crossed it). The tests: OW+TR not worse than OW+AT by the margin "
         "(one-sided paired non-inferiority), and the exact two-sided McNemar test of OW+TR against TE+AT and of "
         "the thrust-stage variants; a test runs when both its methods ran. Each is Holm-corrected twice: within "
         f"its configuration, and over all {sum(map(len, family.values()))} px4 tests of this report as one "
         "family (the goals use the latter). Programmatic: `lodwlib.sim.study.run_comparison`, `run_envelope`; "
         "`scripts/px4_study.py` and `scripts/envelope.py` run single configurations.", ""]
    for key, b in P["blocks"].items():
        L += [f"### {b['title'][0].upper() + b['title'][1:]}", "",
              f"{b['trials']} paired trials per method"
              + (", `Scenario(" + ", ".join(f"{k}={v!r}" for k, v in b["changes"].items()) + ")`"
                 if b["changes"] else ", `Scenario()`") + f" (block `{key}`).", "",
              "| method | success (Wilson 95 %) | phi error (rad) | failures by reason |", "|---|---|---|---|"]
        for m, sm in b["summaries"].items():
            phi = b["phi_error"].get(m)
            fails = "; ".join(f"{k}: {v}" for k, v in sm["failures_by_reason"].items()) or "-"
            L.append(f"| {m.upper()} | {_pct(sm)} | "
                     + (f"{phi['mean']:+.3f} +- {phi['sd']:.3f} ({phi['n']})" if phi else "-") + f" | {fails} |")
        L.append("")
        if b["tests"]:
            wide = family[key]
            L += ["| test (a vs b) | a only | b only | p | p (Holm, this configuration) | p (Holm, all px4 tests) |",
                  "|---|---|---|---|---|---|"]
            for t, p in zip(b["tests"], wide, strict=True):
                L.append(f"| {t['a'].upper()} vs {t['b'].upper()} ({t['test']}) | {t['a_only']} | {t['b_only']} | "
                         f"{t['p_value']:.2g} | {t['p_holm']:.2g} | {p:.2g} |")
            L.append("")
    checks = P.get("thrust_never_hurts", [])
    if checks:
        L += ["### Does thrust regulation hurt?", "",
              "For every configuration above with both OW+TR and OW+AT: is TR significantly worse than AT? "
              "One-sided exact McNemar test (H1: OW+TR's rate below OW+AT's) on the discordant trials, "
              f"uncorrected (the stricter choice for a claim that TR never hurts), at {GOAL_SIGNIFICANCE:g}.", "",
              "| configuration | OW+TR | OW+AT | TR only | AT only | one-sided p | TR significantly worse |",
              "|---|---|---|---|---|---|---|"]
        for c in checks:
            b = P["blocks"][c["block"]]
            L.append(f"| {c['block']} | {_pct(b['summaries']['ow+tr'])} | {_pct(b['summaries']['ow+at'])} | "
                     f"{c['a_only']} | {c['b_only']} | {c['p_value']:.2g} | "
                     f"{'**yes**' if c['p_value'] < GOAL_SIGNIFICANCE else 'no'} |")
        L.append("")
    env = P.get("envelope")
    if env:
        L += ["### Envelope: inclination x car speed x heading", "",
              f"{env['method'].upper()} in `Scenario()` with each cell's `inclination_deg`, `speed` and `heading_deg` "
              f"and nothing else changed, {env['trials']} paired trials per cell (the same seeds in every cell); "
              "successes with the Wilson 95 % interval.", ""]
        for h, heading in enumerate(env["headings"]):
            L += [f"Heading {heading:g} deg:", "", *envelope_table(env, h), ""]
    if env and figure:
        L += [f"![envelope success maps]({figure})", ""]
    L += ["## Goals (issue 12)", "", "| goal | configuration | measured | status |", "|---|---|---|---|"]
    for g in P.get("goals", []):
        L.append(f"| {g['goal']} | {g['plant']} | {g['measured']} | **{g['status']}** |")
    L.append("")
    return L


def ablation_rows(rows: list[dict[str, Any]], base: dict[str, Any]) -> list[str]:
    """Markdown table of one plant's ablations beside the study's rows."""
    L = ["| variant | success | Wilson 95 % | vs the method it varies, as studied | vs OW+TR |",
         "|---|---|---|---|---|"]
    for m in sorted({_ablation_base(r) for r in rows}, key=list(PAPER_LABEL).index):
        if m in base:
            b = base[m]
            L.append(f"| {m.upper()} (as studied) | {b['successes']}/{b['trials']} = {100 * b['success_rate']:.1f} % | "
                     f"{100 * b['ci95'][0]:.1f}-{100 * b['ci95'][1]:.1f} | | |")
    for row in rows:
        s, t1, t2 = row["summary"], _ablation_test(row), row["vs_ow+tr"]
        L.append(f"| {row['label']} | {s['successes']}/{s['trials']} = {100 * s['success_rate']:.1f} % | "
                 f"{100 * s['ci95'][0]:.1f}-{100 * s['ci95'][1]:.1f} | "
                 f"{t1['a_only']} won, {t1['b_only']} lost, p = {t1['p_value']:.2g} | "
                 f"{t2['a_only']} won, {t2['b_only']} lost, p = {t2['p_value']:.2g} |")
    return L


def _ablation_base(row: Mapping[str, Any]) -> str:
    """The studied method an ablation row is paired with (rows before the method ablations: its own)."""
    return str(row.get("base", row["method"]))


def _ablation_test(row: Mapping[str, Any]) -> dict[str, Any]:
    """The McNemar test of an ablation row against the method it varies."""
    test = row["vs_base"] if "vs_base" in row else row["vs_" + row["method"]]
    return dict(test)


#: The diagnostics that patch the simulation inside the worker: (kind, plant, methods).
PATCH_DIAGNOSTICS = (
    ("sagittal_no_drag", "sagittal", ("ow+tr", "ow+at", "te+at", "oracle")),
    ("rotorpy_no_aero", "rotorpy", ("ow+tr", "ow+at", "te+at")),
)



def _rate(s: dict[str, Any]) -> str:
    return f"{s['successes']}/{s['trials']} = {100 * s['success_rate']:.1f} % [{100 * s['ci95'][0]:.1f}, " \
           f"{100 * s['ci95'][1]:.1f}]"


def _paper_row(table: dict[str, Any], label: str) -> dict[str, Any] | None:
    row = table.get(label)
    return dict(zip(table["columns"], row, strict=True)) if row else None


def table_rows(summ: dict[str, Any], paper: dict[str, Any], rows: Sequence[tuple[str, str | None]],
               table_key: str | None) -> list[str]:
    """Markdown rows: ours, then the paper's (when it has that row)."""
    head = ["| method | | success (Wilson 95 %) | avg min T_f (s) | avg min Dis (m) | RMS p_ry (m) | "
            "RMSE v_ry (m/s) | RMSE v_rz (m/s) | touched | failures by reason |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    out = list(head)
    for m, plabel in rows:
        s = summ.get(m)
        if s is None:
            continue
        fails = "; ".join(f"{k}: {v}" for k, v in s["failures_by_reason"].items()) or "-"
        out.append(f"| {m.upper()} | sim | {_rate(s)} | {fmt(s['avg_min_tf'])} | {fmt(s['avg_min_dis'])} | "
                   f"{fmt(s['rms_p_ry'], 3)} | {fmt(s['rmse_v_ry'])} | {fmt(s['rmse_v_rz'])} | {s['touched']} | "
                   f"{fails} |")
        p = _paper_row(paper[table_key], plabel) if (table_key and plabel) else None
        if p is not None:
            lo, hi = wilson_interval(int(p["success"]), int(p["trials"]))
            pk, pn = int(p["success"]), int(p["trials"])
            out.append(f"| {plabel} | paper | {pk}/{pn} = {100 * pk / pn:.0f} % "
                       f"[{100 * lo:.0f}, {100 * hi:.0f}] | {fmt(p.get('avg_min_tf_s'))} | "
                       f"{fmt(p.get('avg_min_dis_m'))} | {fmt(p.get('rms_p_ry_m'), 3)} | "
                       f"{fmt(p.get('rmse_v_ry_mps'))} | "
                       f"{fmt(p.get('rmse_v_rz_mps'))} | | |")
    return out


def mcnemar_rows(tests: list[dict[str, Any]]) -> list[str]:
    """Markdown table of the paired McNemar tests."""
    out = ["| pair (a vs b) | rate a | rate b | a - b (points) | a only | b only | exact McNemar p |",
           "|---|---|---|---|---|---|---|"]
    for t in tests:
        out.append(f"| {t['a'].upper()} vs {t['b'].upper()} | {100 * t['rate_a']:.1f} % | {100 * t['rate_b']:.1f} % | "
                   f"{100 * t['difference']:+.1f} | {t['a_only']} | {t['b_only']} | {t['p_value']:.2g} |")
    return out


def impact_rows(summ: dict[str, Any]) -> list[str]:
    """Markdown table of the impact statistics per method."""
    out = ["| method | touched | p_ry mean +- std (m) | v_r_tau mean +- std (m/s) | v_rn mean +- std (m/s) | "
           "phi error mean +- std (rad) | box violations among touched | never solved a plan |",
           "|---|---|---|---|---|---|---|---|"]
    for m, s in summ.items():
        st = s["impact_stats"]

        def ms(key: str, nd: int = 2, st: dict[str, Any] = st) -> str:
            v = st[key]
            return "-" if v is None else f"{v['mean']:+.{nd}f} +- {v['std']:.{nd}f}"

        viol = "; ".join(f"{k}: {v}" for k, v in st["violations"].items()) or "-"
        out.append(f"| {m.upper()} | {st['touched']} | {ms('p_ry', 3)} | {ms('v_r_tau')} | {ms('v_rn')} | "
                   f"{ms('phi_error', 3)} | {viol} | {st['never_planned']} |")
    return out


def render_markdown(R: Mapping[str, Any]) -> str:
    """The text of results.md from the study's data (stored or fresh)."""
    cfg = R["config"]
    paper = R["paper"]
    sag = R["sagittal"]
    wall = R["wall_time_s"]
    mach = R["machine"]
    L: list[str] = []
    add = L.append
    add("# Realistic flight (issue 12) and the paper's Section V (Tables I-II, Figs. plannercomp and ocpcomp)")
    add("")
    add("Generated by `scripts/reproduce_paper.py` from `results.json` (same directory). The simulation is "
        "`lodwlib.sim` (see `docs/simulation.md`). The headline is realistic flight on the px4 plant, in "
        "`Scenario()` (the realistic world: the car's speed error and bumps, a noisy and late state, late "
        "detections, a compute delay). The sagittal and RotorPy parts that follow are the idealised "
        "references: `Scenario.idealised()` (70 deg window at 1.2 m on a car reaching 3 m/s, detection noise "
        "U(+-0.1) m, velocity fluctuation U(+-0.3)/U(+-0.1) m/s, 30 Hz; an exact, immediate state and "
        "detections), identical for every method. Trial `i` has the same car, noise and wind for every method "
        f"and every variant ({seed_text(cfg['seed'])}), so every difference is paired.")
    add("")
    if cfg["label"] != "full":
        add(f"**This is a `{cfg['label']}` run (reduced sizes); the numbers are not the study's.**")
        add("")
    add("## How to reproduce")
    add("")
    add("```bash")
    add("pip install -e '.[rotorpy,plot]'            # or the test extra, which has both")
    add("python scripts/reproduce_paper.py           # full study (this document), --jobs 2 by default")
    add("python scripts/reproduce_paper.py --quick   # reduced sizes, minutes on 2 cores, to a temp directory")
    add("python scripts/reproduce_paper.py --render-only   # rewrite results.md from results.json")
    add("python -m pytest tests/test_reproduce.py    # the CI smoke test (a few trials)")
    add("```")
    add("")
    if cfg.get("px4_trials") is not None:
        envc = (len(cfg["envelope_inclinations"]) * len(cfg["envelope_speeds"]) * len(cfg["envelope_headings"]))
        add(f"Sizes of the px4 part: {cfg['px4_trials']} paired trials per method at the paper's conditions "
            f"({', '.join(cfg['px4_methods'])}) and in its ablations (hold: "
            f"{', '.join(cfg['px4_hold_methods']) or '-'}; ruckig: {', '.join(cfg['px4_ruckig_methods']) or '-'}; "
            f"open-loop stage: {', '.join(cfg.get('px4_open_methods', ())) or '-'}); "
            f"headwind {cfg['px4_wind_trials'] or 'skipped'} "
            f"({', '.join(cfg['px4_wind_methods'])}); 3.5 m/s into 60 deg {cfg['px4_fast_trials'] or 'skipped'} "
            f"({', '.join(cfg['px4_fast_methods'])}); envelope {envc} cells x {cfg['envelope_trials']} trials "
            f"({cfg['envelope_method']}).")
        add("")
    add(f"Sizes of the idealised references: {cfg['trials']} paired trials per method on the sagittal plant "
        f"({', '.join(cfg['methods'])}); maps {len(cfg['map_inclinations'])} inclinations x "
        f"{len(cfg['map_speeds'])} speeds x {cfg['map_trials']} trials per cell per method; RotorPy "
        f"{cfg['rotorpy_trials']} trials per method ({', '.join(cfg['rotorpy_methods'])}) at each wind "
        f"({', '.join(f'{w:g}' for w in cfg['rotorpy_winds'])} m/s); sensitivity {cfg['sensitivity_trials']} "
        f"trials per method; diagnostics {cfg['diag_trials']} logged trials per method, "
        f"{cfg['plant_diag_trials']} (sagittal) and {cfg['rotorpy_diag_trials']} (RotorPy) per method on "
        "the diagnostic plants" + (f"; heading check {cfg['heading_trials']} trials per heading "
                                   f"({', '.join(f'{h:g}' for h in cfg['headings'])} deg) per method "
                                   f"({', '.join(cfg['heading_methods'])})" if cfg.get("heading_trials") else "")
        + ".")
    add("")
    add(f"Machine: {mach['cpu']} ({mach['cpu_count']} cores), {mach['platform']}, Python {mach['python']}; "
        + ", ".join(f"{k} {v}" for k, v in mach["versions"].items() if v) +
        f"; commit `{mach['git_commit']}`" + (" (lodwlib/cli/data modified)" if mach["lodwlib_tree_modified"] else "")
        + f"; run {mach['date_utc']} UTC.")
    add("")
    add(f"Wall time (s, {cfg['jobs']} worker processes): " + ", ".join(f"{k} {v:.0f}" for k, v in wall.items()) + ".")
    add("")
    for note in R.get("notes", []):
        add(f"Note: {note}.")
        add("")

    if R.get("px4"):
        L.extend(px4_section(R["px4"], R.get("figures", {}).get("envelope")))
    elif R.get("px4_skipped"):
        add(f"## Realistic flight, px4 plant\n\nSkipped ({R['px4_skipped']}).")
        add("")

    sc = R["scenario"]
    add("## Idealised references: the paper's Section V")
    add("")
    add("The sections below fly `Scenario.idealised()` on the sagittal and RotorPy plants: the paper's car and an "
        "exact, immediate flight controller, with the defaults of the realistic world otherwise (trajectory family "
        f"`{sc.get('trajectory_family', 'not recorded')}`, `past_contact = "
        f"\"{sc.get('past_contact', 'not recorded')}\"`, {_stage_feedback_text(sc)}, the attitude lead "
        + ("derived from the plant" if sc.get("attitude_lead") is None else f"{sc['attitude_lead']:g} s")
        + "). They are references for the method comparisons of the paper, not flight results.")
    add("")
    add("## Table I: planner, OW vs TE (sagittal plant)")
    add("")
    add("OW is `ow+at`, TE is `te+at` (attitude tracking without thrust regulation in both, as in the paper's "
        "Table I). Success with its Wilson 95 % interval (also for the paper's 10 trials). Avg min T_f / min Dis: "
        "time-to-go and distance to the contact point when the last feasible trajectory was solved. RMS p_ry, "
        "RMSE v_ry / v_rz (about the centres 0.6 and -1.25 m/s of the allowed ranges) over the trials that "
        "touched the surface plane (`touched`).")
    add("")
    L.extend(table_rows(sag, paper, [("ow+at", "OW"), ("te+at", "TE")], "table_I_planner"))
    add("")
    add("## Table II: thrust, OW+TR vs OW (sagittal plant)")
    add("")
    L.extend(table_rows(sag, paper, [("ow+tr", "OW+TR"), ("ow+at", "OW")], "table_II_thrust"))
    add("")
    add("The paper's Table II has no min Dis column. Beyond the paper: TE+TR (TE planner with thrust "
        "regulation) and the oracle (OW+TR told the true current surface position and velocity):")
    add("")
    L.extend(table_rows(sag, paper, [("te+tr", None), ("oracle", None)], None))
    add("")
    add("### McNemar tests of the paired differences (sagittal)")
    add("")
    L.extend(mcnemar_rows(R["sagittal_mcnemar"]))
    add("")
    add("`a only` / `b only`: trials that only a / only b perched; the two-sided exact binomial test on them.")
    add("")
    add("### Impact statistics (sagittal)")
    add("")
    add("Over the trials whose contact point crossed the surface plane; the box is p_ry in [-0.15, 0.15] m, "
        "v_r_tau in [-1, 2.2], v_rn in [-2, -0.5] m/s, phi error in [-0.31, 0.31] rad.")
    add("")
    L.extend(impact_rows(sag))
    add("")

    add("## Goals (issue 5, idealised references)")
    add("")
    add("| goal | plant | measured | status |")
    add("|---|---|---|---|")
    for g in evaluate_goals(sag, R["sagittal_mcnemar"], "sagittal"):
        add(f"| {g['goal']} | {g['plant']} | {g['measured']} | **{g['status']}** |")
    for block in R.get("rotorpy", {}).values():
        for g in evaluate_goals(block["summaries"], block["mcnemar"], f"rotorpy, wind {block['wind']:g} m/s"):
            if "90" not in g["goal"]:
                add(f"| {g['goal']} | {g['plant']} | {g['measured']} | {g['status']} |")
    add("")
    add("The scenario was not changed for any method; shortfalls are explained under *What limits the numbers*.")
    add("")

    add("## Figures")
    add("")
    figs = R.get("figures", {})
    if "plannercomp_a" in figs:
        st = R.get("solved_tf", {})
        add("**Fig. plannercomp (a)**: the durations T_f of every solved trajectory, as a share of each "
            "planner's solved trajectories (" + ", ".join(
                f"{m}: {v['n']} solved, T_f {v['min']:.2f}-{v['max']:.2f} s" for m, v in st.items()) + ").")
        add("")
        add(f"![solved durations]({figs['plannercomp_a']})")
        add("")
        add("**Fig. plannercomp (b)**: min T_f vs min Dis per trial (dashed: means).")
        add("")
        add(f"![min T_f vs min Dis]({figs['plannercomp_b']})")
        add("")
    if "ocpcomp" in figs:
        o = R["ocp_trial"]
        add(f"**Fig. ocpcomp**: trial {o['index']} with TR (OW+TR, solid) and without (OW+AT, dashed). Rule: the "
            "first trial index whose OW+TR and OW+AT outcomes differ (else 0); both runs are identical until the "
            f"attitude stage (t = 0). OW+TR: {o['ow+tr']['reason']}; OW+AT: {o['ow+at']['reason']}.")
        add("")
        add(f"![thrust and velocities with and without TR]({figs['ocpcomp']})")
        add("")
    if "maps" in R:
        mp = R["maps"]
        lo, hi = wilson_interval(mp["trials_per_cell"] // 2, mp["trials_per_cell"])
        add(f"**Success-rate maps**: inclination {mp['inclinations'][0]}-{mp['inclinations'][-1]} deg x car speed "
            f"{mp['speeds'][0]} to {mp['speeds'][-1]} m/s, {mp['trials_per_cell']} paired trials per cell (the same "
            "seeds in every cell and for both methods), every other parameter the frozen scenario's; the red "
            "box is the frozen scenario (70 deg, 3 m/s). The Wilson half-width of one cell is up to about "
            f"{50 * (hi - lo):.0f} points.")
        add("")
        add(f"![success-rate maps]({figs['maps']})")
        add("")
        add(map_reasons(mp))
        add("")

    if R.get("headings"):
        L.extend(heading_section(R["headings"]))

    if R.get("rotorpy"):
        add("## RotorPy plant (Tables I-II rows, idealised world)")
        add("")
        add("RotorPy's multirotor model (AscTec Hummingbird, 0.5 kg, rotor dynamics, aerodynamic drag, "
            "`cmd_ctatt`), driven by the same controllers; `Scenario.idealised(wind=2.0)` is a 2 m/s mean "
            "headwind with RotorPy gusts. Paper rows as above for reference (the paper used Gazebo).")
        add("")
        for w, block in R["rotorpy"].items():
            add(f"### RotorPy, wind {w} m/s")
            add("")
            rows = [(m, PAPER_LABEL.get(m) if m in ("ow+at", "te+at") else None) for m in block["summaries"]]
            L.extend(table_rows(block["summaries"], paper, rows, "table_I_planner"))
            add("")
            if block["mcnemar"]:
                L.extend(mcnemar_rows(block["mcnemar"]))
                add("")
            L.extend(impact_rows(block["summaries"]))
            add("")
    elif R.get("rotorpy_skipped"):
        add(f"RotorPy: skipped ({R['rotorpy_skipped']}).")
        add("")

    if R.get("ablations"):
        add("## Ablations: the disturbance estimate in the attitude stage, and the trajectory family")
        add("")
        add("Every method's tracking controller subtracts the disturbance observer's estimate `d` (drag, wind). "
            "In the attitude stage TR's model also holds `d` constant over its horizon, while the paper's AT "
            "(`f = f_p`) cannot use it. "
            + _variants(len({r["label"] for rows in R["ablations"].values() for r in rows}))
            + ", paired with the study's trials (nothing else changed): the methods `tr-paper` (TR without `d` "
            "in its model: the paper's model) and `at+d` (AT that cancels `d` along the body axis, "
            "`f = f_p - m d.b3`), and the planners with the ruckig family "
            "(`Scenario(trajectory_family=\"ruckig\")`: ruckig's jerk-limited segments instead of the default "
            "minimum-jerk quintics). "
            "Wins and losses are trials where only the variant, or only the compared row, succeeded.")
        add("")
        bases = {"sagittal": R["sagittal"], "rotorpy": R.get("rotorpy", {}).get("0", {}).get("summaries", {})}
        for plant, rows in R["ablations"].items():
            add(f"### {'Sagittal plant' if plant == 'sagittal' else 'RotorPy, wind 0 m/s'}")
            add("")
            L.extend(ablation_rows(rows, bases[plant]))
            add("")

    add(render_caveats(R))
    return "\n".join(L) + "\n"


def te_tr_ablation_text(R: Mapping[str, Any]) -> str:
    """Caveat 9's evidence from the study's own ablation (TE+TR without the estimate), when it was run."""
    row = next((r for r in R.get("ablations", {}).get("sagittal", [])
                if r["method"] == "te+tr-paper"
                or (r["method"] == "te+tr" and r["changes"] == {"regulator_disturbance": False})), None)
    tt = R["sagittal"].get("te+tr")
    if tt is None:
        return ""
    if row is None:
        return (" (This results.json predates the study's ablation of TE+TR without the disturbance estimate; "
                "`python scripts/reproduce_paper.py` runs it.)" if R.get("ablations") else "")
    s, t = row["summary"], _ablation_test(row)
    return (f" Without the disturbance estimate in TR's model (ablations above) TE+TR perches in "
            f"{s['successes']}/{s['trials']} trials, with it in {tt['successes']}/{tt['trials']} "
            f"(McNemar p = {t['p_value']:.2g}).")


def heading_section(H: Mapping[str, Any]) -> list[str]:
    """Markdown of the heading check: per method and heading, success with its Wilson interval, and the verdict."""
    first = next(iter(H.values()))
    L = ["## Heading check (success maps)", "",
         f"The frozen scenario ({first['inclination_deg']:g} deg, {first['speed']:g} m/s) with the car driving at "
         "several headings (`Scenario.idealised(heading_deg=h)`, yaw of the direction of travel from "
         "+x; the maps and tables use 90 deg), the same trial seeds at every heading (paired). **Equal** means: "
         "each heading's success rate lies inside every other heading's Wilson 95 % interval. Cochran's Q "
         "(paired, chi-square with k - 1 degrees of freedom) is given beside it; p = 1 when no trial's outcome "
         "differs between headings. Programmatic: `lodwlib.sim.study.heading_check(method, scenario, headings, "
         "trials)`.", ""]
    heads = [r["heading_deg"] for r in first["rows"]]
    L.append("| method | " + " | ".join(f"{h:g} deg" for h in heads) + " | equal (Wilson) | Cochran's Q p |")
    L.append("|---|" + "---|" * (len(heads) + 2))
    for m, hc in H.items():
        cells = [f"{r['successes']}/{r['trials']} [{100 * r['ci95'][0]:.0f}, {100 * r['ci95'][1]:.0f}]"
                 for r in hc["rows"]]
        L.append(f"| {m.upper()} | " + " | ".join(cells) + f" | {'yes' if hc['consistent'] else '**no**'} | "
                 f"{hc['cochran_q']['p_value']:.2g} |")
    L.append("")
    return L


def map_reasons(mp: dict[str, Any]) -> str:
    """One paragraph: the dominant failure per method over the map, and the cells where no plan was solved."""
    parts = []
    for m in MAP_METHODS:
        if m not in mp:
            continue
        total: dict[str, int] = {}
        for row in mp[m]["failures_by_reason"]:
            for cell in row:
                for k, v in cell.items():
                    total[k] = total.get(k, 0) + v
        never = sum(sum(r) for r in mp[m]["never_planned"])
        rate = np.array(mp[m]["rate"], dtype=float)
        best = np.unravel_index(int(np.argmax(rate)), rate.shape)
        parts.append(f"{m.upper()}: mean over the map {100 * rate.mean():.1f} %, best cell "
                     f"{100 * rate[best]:.0f} % at {mp['inclinations'][best[0]]} deg / {mp['speeds'][best[1]]} m/s; "
                     "failures " + ", ".join(f"{k} {v}" for k, v in sorted(total.items(), key=lambda kv: -kv[1]))
                     + f"; trials that never solved a plan: {never}.")
    return "Failures over the whole map: " + " ".join(parts)


def render_caveats(R: Mapping[str, Any]) -> str:
    """What limits the numbers, what the simulation does not model; measured numbers from ``R``."""
    sag = R["sagittal"]
    D = R.get("diagnostics", {})
    L: list[str] = ["## Caveats", ""]
    add = L.append
    tw = D.get("terminal_window")
    hold = R.get("scenario", {}).get("past_contact", "hold") == "hold"
    add("The caveats are about the idealised references (sagittal and RotorPy); the px4 part's open questions are "
        "in `docs/simulation.md` (\"The realistic world\").")
    add("")
    add("### What limits the numbers")
    add("")
    if tw and hold:
        add(f"1. **The terminal window along the surface normal is about 10 cm wide on the late side.** Eq. (1) ends "
            f"every plan at thrust `m g` and roll `phi_s`, where the relative acceleration along `Z_s` is "
            f"`g (1 - cos phi_s)` = {tw['normal_deceleration']:.2f} m/s^2 away from the surface (70 deg). In the "
            "attitude stage there is no position feedback: a contact point that is still `d` outside the plane when "
            "the plan ends, arriving at `v_n` = 1.25 m/s, touches only if `d` < "
            f"{100 * tw['touch_max_d']:.1f} cm and lands inside the box (`v_rn` <= -0.5 m/s) only if `d` < "
            f"{100 * tw['box_max_d']:.1f} cm (on the early side `v_rn` >= -2 m/s allows {100 * -tw['box_min_d']:.1f} "
            "cm), with the end thrust held past the plan's end (`past_contact = \"hold\"`).")
    elif tw:
        add(f"1. **The terminal window along the surface normal.** Eq. (1) ends every plan at thrust `m g` and roll "
            f"`phi_s`, where the relative acceleration along `Z_s` is `g (1 - cos phi_s)` = "
            f"{tw['normal_deceleration']:.2f} m/s^2 away from the surface (70 deg): held past the plan's end "
            "(`past_contact = \"hold\"`, the behaviour before issue 12) it stops an approach at `v_n` = 1.25 m/s "
            f"within {100 * tw['touch_max_d']:.1f} cm, so a surface later than that is never reached. These "
            "references coast instead (`past_contact = \"coast\"`, `docs/controller.md`): past the plan's end "
            "without a contact the thrust's normal component cancels gravity's and the disturbance estimate's, so a "
            "late surface is still met at the planned normal speed, while gravity's tangential component keeps "
            "acting. In the attitude stage there is no position feedback either way.")
    lg = D.get("logged_sagittal", {})
    if lg:
        rows = []
        for m, s in lg.items():
            de = s.get("d_plan_end")
            da = s.get("d_attitude")
            ok, bad = s.get("d_plan_end_success"), s.get("d_plan_end_failed")
            rows.append(f"| {m.upper()} | {s['trials']} | {fmt(100 * da['mean'], 1) if da else '-'} | "
                        f"{fmt(100 * de['mean'], 1) if de else '-'} +- {fmt(100 * de['std'], 1) if de else '-'} | "
                        f"{fmt(100 * ok['mean'], 1) if ok else '-'} | "
                        f"{fmt(100 * bad['mean'], 1) if bad else '-'} | "
                        f"{s['untouched']} | "
                        + (f"{100 * s['untouched_closest_d']['min']:.1f}-"
                           f"{100 * s['untouched_closest_d']['max']:.1f} cm, "
                           f"{s['untouched_closest_after_end']['mean']:.2f} s after the plan's end"
                           if s["untouched_closest_d"] else "-") + " |")
        add("")
        add("   Logged trials (the first trials of the study, re-run with `TrialLog`; `d` is the contact point's "
            "distance to the true surface plane along `Z_s`, positive outside):")
        add("")
        add("   | method | trials | mean d at the attitude-stage entry (cm) | d when the plan ends (cm), mean +- std "
            "| mean d, successes | mean d, failures | never touched | their closest approach |")
        add("   |---|---|---|---|---|---|---|---|")
        L.extend("   " + r for r in rows)
        add("")
        untouched = sum(s["untouched"] for s in lg.values())
        reached = sum(s["reached_attitude_stage"] for s in lg.values())
        add("   Where the contact point is when the plan ends depends on the target (predicted 0.25 s ahead from "
            "+-0.1 m detections of a car whose velocity jumps by up to +-0.3 m/s every 1/30 s) and on the tracking "
            f"error. Of the {reached} logged trials that reached the attitude stage, {untouched} never touched the "
            "plane" + (" (closest approach in the last column): see caveat 3." if untouched else "."))
    nd = D.get("sagittal_no_drag")
    if nd and "summaries" in nd:
        s0 = nd["summaries"]
        n = next(iter(s0.values()))["trials"]
        base = nd["baseline"]
        add("")
        add("2. **Drag.** The sagittal plant has a linear drag of "
            "0.05 kg/s (about 0.3 m/s^2 at the 6-7 m/s of the approach). Every method's tracking subtracts the "
            "disturbance observer's estimate of it; in the attitude stage (no position feedback) only TR's model "
            "uses the estimate, and AT flies `f_p` open loop. Diagnostic, same trials "
            f"(the first {n}), the same controllers, the plant swapped for `SagittalParams(drag=0)`: "
            + "; ".join(f"{m.upper()} {s0[m]['successes']}/{n} without drag vs {base[m]}/{n} with "
                        f"(McNemar p = {nd['mcnemar_vs_plant'][m]['p_value']:.2g})" if m in base
                        else f"{m.upper()} {s0[m]['successes']}/{n}" for m in s0) + ". This is a diagnostic, "
            "not a result: the frozen plant keeps its drag.")
    add("")
    ground = {m: v["failures_by_reason"].get("hit the ground", 0) for m, v in sag.items()}
    add("3. **`hit the ground` means *never reached the surface*.** Without a sensed contact the attitude stage "
        "lasts until `contact_grace` after the plan's end (past the end: "
        + ("the plan's end thrust held, `past_contact = \"hold\"`" if hold
           else "the coasting thrust, `past_contact = \"coast\"`")
        + "); then the controller levels at hover thrust and a descending vehicle keeps its vertical speed "
        "(arresting it is the flight stack's), so the trial ends as `hit the ground` (the paper commands a hover "
        "once a failure is detected). It is a failure either way, so the rates are unaffected, but the reason "
        "hides the cause, and `RMS p_ry`, `RMSE v_ry/v_rz` only cover the trials that touched. `hit the ground` "
        "on the sagittal plant: " + ", ".join(f"{m.upper()} {k}" for m, k in ground.items()) + ".")
    te, ow = sag.get("te+at"), sag.get("ow+at")
    if te and ow:
        pt = R["paper"]["table_I_planner"]
        te_tf, ow_tf = te["avg_min_tf"], ow["avg_min_tf"]
        early = te_tf is not None and ow_tf is not None and te_tf - ow_tf >= 0.5 * (pt["TE"][2] - pt["OW"][2])
        numbers = (f"The paper's TE solved its last trajectory {pt['TE'][2]:.2f} s / {pt['TE'][3]:.2f} m before "
                   f"impact against OW's {pt['OW'][2]:.2f} s / {pt['OW'][3]:.2f} m. In this simulation TE's last "
                   f"solve is at {fmt(te_tf)} s / {fmt(te['avg_min_dis'])} m and OW's at {fmt(ow_tf)} s / "
                   f"{fmt(ow['avg_min_dis'])} m")
        logged = (f" (logged trials: contact point {100 * lg['te+at']['d_plan_end']['mean']:.1f} cm outside the "
                  f"plane when the plan ends for TE against {100 * lg['ow+at']['d_plan_end']['mean']:.1f} cm for OW)"
                  if lg.get("te+at", {}).get("d_plan_end") and lg.get("ow+at", {}).get("d_plan_end") else "")
        add("")
        if early:
            add(f"4. **TE stops planning earlier than OW, as in the paper.** {numbers}: TE's last solve comes at "
                "least half the paper's gap earlier than OW's (the mechanism the paper credits: OW keeps finding "
                f"feasible trajectories closer to the target){logged}.")
        else:
            add(f"4. **TE does not stop planning early here.** {numbers}: TE's last solve is less than half the "
                "paper's gap earlier than OW's. The planner mechanism the paper credits (OW keeps finding feasible "
                "trajectories closer to the target) is therefore not what separates OW and TE here; their "
                f"difference in success arises in the final approach and the attitude stage{logged}.")
    orc, owtr = sag.get("oracle"), sag.get("ow+tr")
    if orc and owtr:
        lgo, lgt = lg.get("oracle"), lg.get("ow+tr")
        spread = ""
        if lgo and lgt and lgo.get("d_plan_end") and lgt.get("d_plan_end"):
            spread = (f" In the logged trials the spread of `d` at the plan's end is "
                      f"{100 * lgo['d_plan_end']['std']:.1f} cm for the oracle against "
                      f"{100 * lgt['d_plan_end']['std']:.1f} cm with the Kalman filter.")
        add("")
        add(f"5. **The oracle is not a strict information bound.** It is told the car's true position and its "
            "predictable velocity (the frame-to-frame jitter, white, left out) at the world's own time, and "
            "extrapolates them at constant velocity over the remaining T_f (`lodwlib.sim.world.TruthEstimator`): "
            "the best constant-velocity prediction the world allows, but blind to the car's acceleration over the "
            f"horizon.{spread} Oracle {100 * orc['success_rate']:.1f} % vs OW+TR {100 * owtr['success_rate']:.1f} % "
            "(McNemar above).")
    rp = R.get("rotorpy", {})
    if rp:
        rates = "; ".join(f"wind {w} m/s: " + ", ".join(f"{m.upper()} {b['summaries'][m]['successes']}/"
                                                         f"{b['summaries'][m]['trials']}" for m in b["summaries"])
                          for w, b in rp.items())
        lr = D.get("logged_rotorpy", {}).get("ow+tr")
        na = D.get("rotorpy_no_aero")
        ev = ""
        if lr and lr.get("d_plan_end") and lr.get("vn_plan_end") and lg.get("ow+tr", {}).get("d_plan_end"):
            sg = lg["ow+tr"]
            ev += (f" Logged OW+TR trials ({lr['trials']}): the attitude stage starts as on the sagittal plant "
                   f"(contact point {100 * lr['d_attitude']['mean']:.0f} cm outside the plane, sagittal "
                   f"{100 * sg['d_attitude']['mean']:.0f} cm); when the plan ends it is "
                   f"{100 * lr['d_plan_end']['mean']:.1f} cm outside (sagittal {100 * sg['d_plan_end']['mean']:.1f}) "
                   f"and approaching at {-lr['vn_plan_end']['mean']:.2f} m/s along the normal (planned "
                   f"1.25; sagittal {-sg['vn_plan_end']['mean']:.2f})")
            if lr.get("untouched_closest_d"):
                ev += (f", and the ones that never touched came no closer than "
                       f"{100 * lr['untouched_closest_d']['min']:.0f}-{100 * lr['untouched_closest_d']['max']:.0f} cm")
            ev += "."
        if na and "summaries" in na:
            ev += (" Diagnostic: the first trials again with `RotorPyPlant(aero=False)` (no drag, no translational "
                   "lift), no wind: " + ", ".join(
                       f"{m.upper()} {s['successes']}/{s['trials']}"
                       + (f" (with aerodynamics {na['baseline'][m]}/{s['trials']}, McNemar p = "
                          f"{na['mcnemar_vs_plant'][m]['p_value']:.2g})" if m in na["baseline"] else "")
                       for m, s in na["summaries"].items()) + ".")
        add("")
        add(f"6. **RotorPy: drag is the dominant disturbance.** Results: {rates}. "
            "RotorPy's Hummingbird has about 0.46 m/s^2 of horizontal drag per m/s of airspeed (9 times the "
            "sagittal plant's), and the approach flies at 6-7 m/s airspeed even without wind: about 3 m/s^2. "
            "The disturbance observer takes it out of the tracking stage for every method (without the observer "
            "every method failed on RotorPy, 0/50 at both winds, in the study of commit `8d8fbf1`). In the "
            "attitude stage, the last ~0.25 s without position feedback, AT flies the plan's `f_p` open loop and "
            "loses approach speed to the drag, while TR's model includes the estimate: the ablations above "
            "separate the two (TR without the estimate; AT with it fed forward)." + ev)
    sens = R.get("sensitivity_attitude_lead_0")
    if sens:
        ss = sens["summaries"]
        add("")
        lead = R.get("scenario", {}).get("attitude_lead")
        add("7. **Sensitivity to a control timing choice.** `attitude_lead` (identical for all methods; "
            + ("by default derived from the plant's measured attitude delay, `lodwlib.sim.trial.plant_attitude_lag`"
               if lead is None else f"{lead:g} s here")
            + ") was introduced after a 40-trial look at the results "
            "(`docs/simulation.md`). With `Scenario.idealised(attitude_lead=0)` for every method ("
            f"{next(iter(ss.values()))['trials']} trials each): "
            + ", ".join(f"{m.upper()} {100 * s['success_rate']:.1f} %" for m, s in ss.items())
            + " (default lead: " + ", ".join(f"{m.upper()} {100 * sag[m]['success_rate']:.1f} %" for m in ss
                                             if m in sag)
            + "). The tables use the default lead.")
    if "maps" in R:
        add("")
        w30 = terminal_window(math.radians(30.0), 1.25, *SUCCESS_BOX["v_rn"])
        window = (f", touch window with the end thrust held {100 * w30['touch_max_d']:.0f} cm" if hold else "",
                  f" and {100 * tw['touch_max_d']:.0f} cm" if hold else "")
        add("8. **Maps.** The library covers inclinations 0-90 deg and heights 0.5-2.0 m, so every cell of the "
            "maps (height 1.2 m) is inside it. At lower inclinations eq. (1)'s terminal state (roll `phi_s`, "
            f"thrust `m g`) decelerates less along the normal ({w30['normal_deceleration']:.2f} m/s^2 at 30 deg"
            f"{window[0]}, against {tw['normal_deceleration']:.2f} m/s^2{window[1]} at 70 deg) and the terminal "
            "attitude is closer to hover. The start rule "
            "(manoeuvre at 80 % of the nominal speed, at once below 0.5 m/s) and the 10 m start distance are the "
            "frozen scenario's in every cell." + low_incl_text(R["maps"]))
    tt, ta = sag.get("te+tr"), sag.get("te+at")
    if tt and ta and tt["success_rate"] < ta["success_rate"]:
        ground = tt["failures_by_reason"].get("hit the ground", 0)
        add("")
        add(f"9. **Thrust regulation hurts the TE planner.** TE+TR {100 * tt['success_rate']:.1f} % against TE+AT "
            f"{100 * ta['success_rate']:.1f} % (McNemar above); {ground} of TE+TR's failures are `hit the ground`, "
            "i.e. short of the plane: TR adds thrust along the body axis for most of TE's attitude stage. Its "
            "cause is open." + te_tr_ablation_text(R))
    add("")
    add("### What the simulation does not model")
    add("")
    add("* The paper's hardware framework: the master hexacopter, camera detection and its field of view, "
        "RTK, WiFi latency; detection is the true position plus uniform noise, without dropouts (in the idealised "
        "references at the control rate and without delay; in the realistic world late by "
        "`Scenario.detection_latency`).")
    add("* Contact dynamics and the gripper: success is the paper's impact box, evaluated at the first crossing "
        "of the (infinite) surface plane by the contact point; `missed the surface` is a crossing beyond +-0.15 m.")
    add("* Motion out of the sagittal plane on the sagittal plant (x, pitch, yaw); the car's pitch/roll and any "
        "change of the surface attitude; ground effect and the car's wake (the sagittal `--wind` is an "
        "equivalent drag disturbance).")
    add("* Gazebo's multirotor model, which the paper used: the sagittal plant (1 kg, thrust-to-weight 2.5, "
        "20 ms motor lag, PD attitude loop), RotorPy's Hummingbird (0.5 kg, thrust-to-weight 10) and the px4 plant "
        "(PX4's attitude and rate loops on RotorPy's rotor model, `docs/px4-plant.md`) are stand-ins, so absolute "
        "rates are not comparable with the paper's 10-trial numbers; the paired comparisons between methods are "
        "the point.")
    add("* Onboard compute: planning is deterministic without a time budget (`PlannerSettings(time_budget=None)`); "
        "the realistic world delays every setpoint by `Scenario.compute_delay`, the idealised references not.")
    return "\n".join(L)


def _variants(n: int) -> str:
    return {1: "One variant", 2: "Two variants", 3: "Three variants", 4: "Four variants",
            5: "Five variants"}.get(n, f"{n} variants")


def refresh_goals(R: dict[str, Any]) -> dict[str, Any]:
    """Store the goals, evaluated from the stored summaries and tests, in ``R``.

    Issue 5's in ``R["goals"]`` (sagittal) and in every RotorPy wind's block; issue 12's checklist
    in ``R["px4"]["goals"]`` (every px4 block's goals, then "TR never significantly worse than AT"), its tests
    Holm-corrected over every px4 block's (:func:`~lodwlib.sim.study.px4.holm_across`).
    """
    R["goals"] = evaluate_goals(R["sagittal"], R["sagittal_mcnemar"], "sagittal")
    for block in R.get("rotorpy", {}).values():
        block["goals"] = evaluate_goals(block["summaries"], block["mcnemar"], f"rotorpy, wind {block['wind']:g} m/s")
    P = R.get("px4")
    if P:
        wide = holm_across(P["blocks"])
        P["goals"] = [g for key, b in P["blocks"].items()
                      for g in evaluate_goals(b["summaries"], b["tests"], "px4", key, wide[key])]
        P["goals"].append(_thrust_goal(P["thrust_never_hurts"]))
    return R


def tables_text(markdown: str) -> str:
    """The tables and goals of a rendered results.md (from the px4 part, else Table I, up to the figures)."""
    i = markdown.find("## Realistic flight")
    i = i if i >= 0 else markdown.find("## Table I")
    j = markdown.find("## Figures")
    return markdown[i:j] if 0 <= i < j else markdown


def _json_default(x: Any) -> Any:
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def read_results(out: str | os.PathLike[str]) -> dict[str, Any]:
    """``results.json`` of the folder ``out``."""
    with open(os.path.join(os.fspath(out), "results.json")) as f:
        return json.load(f)


def write_results(R: dict[str, Any], out: str | os.PathLike[str]) -> str:
    """Write ``results.json`` (goals refreshed) and ``results.md`` into the folder ``out``; returns the markdown.

    ``R["figures"]`` (names relative to ``out``, from :func:`~lodwlib.sim.study.figures.draw_figures`) is what
    the markdown links.
    """
    out = os.fspath(out)
    os.makedirs(out, exist_ok=True)
    refresh_goals(R)
    with open(os.path.join(out, "results.json"), "w") as f:
        json.dump(R, f, indent=1, default=_json_default)
    md = render_markdown(R)
    with open(os.path.join(out, "results.md"), "w") as f:
        f.write(md)
    return md
