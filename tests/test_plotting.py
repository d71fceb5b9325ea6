"""lodwlib.plotting: the trial view is the manoeuvre's extent, and a synthetic trial draws."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from lodwlib.dynamics import surface_frame
from lodwlib.plotting import TRIAL_VIEW_MARGIN, plot_trial, trial_view
from lodwlib.sim import TrialLog


def _log(n_follow: int = 30, n_move: int = 40) -> TrialLog:
    """Following far behind (y from -40 m), then a straight manoeuvre from y = -5 m to the surface at y = 0."""
    lg = TrialLog()
    n = n_follow + n_move
    for i in range(n):
        moving = i >= n_follow
        y = -5.0 + 5.0 * (i - n_follow) / (n_move - 1) if moving else -40.0 + 30.0 * i / n_follow
        lg.t.append(i / 30.0)
        lg.quad.append(np.array([0.0, y, 2.0 - (0.8 if moving else 0.0), 0.0, 3.0, 0.0, 0.0, 0.0, 0.0]))
        lg.roll.append(0.3 if moving else 0.0)
        lg.thrust.append(9.81)
        lg.surface.append(np.array([0.0, 0.1 * i / n, 1.2]))
        lg.status.append("planned" if moving else "following")
    return lg


def test_trial_view_is_the_manoeuvre_and_the_surface_with_a_margin() -> None:
    lg = _log()
    phi = math.radians(70.0)
    (y0, y1), (z0, z1) = trial_view(lg, phi, margin=0.25)
    # brute force over the manoeuvre samples: the path and both ends of every surface line
    q = np.array(lg.quad)[30:]
    _, y_s = surface_frame(phi)
    ends = np.array([s + h * y_s for s in np.array(lg.surface)[30:] for h in (-0.4, 0.4)])
    pts = np.vstack([q[:, 0:3], ends])
    assert y0 == pytest.approx(pts[:, 1].min() - 0.25) and y1 == pytest.approx(pts[:, 1].max() + 0.25)
    assert z0 == pytest.approx(pts[:, 2].min() - 0.25) and z1 == pytest.approx(pts[:, 2].max() + 0.25)
    assert y0 > -6.0  # the following phase (from y = -40 m) is outside the view


def test_trial_view_without_a_manoeuvre_uses_every_sample() -> None:
    lg = _log(n_follow=20, n_move=0)
    (y0, _), _ = trial_view(lg, math.radians(70.0))
    assert y0 == pytest.approx(-40.0 - TRIAL_VIEW_MARGIN)


def test_plot_trial_writes_a_png(tmp_path) -> None:
    pytest.importorskip("matplotlib")
    out = tmp_path / "trial.png"
    res = SimpleNamespace(method="ow+tr", seed=0, reason="success")
    plot_trial(_log(), res, math.radians(70.0), out, plant="sagittal")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_success_map_writes_a_png_and_checks_the_shape(tmp_path) -> None:
    from lodwlib.errors import LodwError
    from lodwlib.plotting import plot_success_map

    rates = np.array([[[0.0, 0.5], [1.0, np.nan], [0.25, 0.75]]] * 2)  # 2 headings, 3 inclinations, 2 speeds
    counts = np.stack([np.nan_to_num(rates) * 4, np.full(rates.shape, 4.0)], axis=-1)
    out = tmp_path / "map.png"
    plot_success_map(rates, [40, 70, 85], [1, 5], [90, 0], out, title="t", counts=counts)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(LodwError, match="shape"):
        plot_success_map(rates[:, :2], [40, 70, 85], [1, 5], [90, 0], tmp_path / "bad.png")
