"""The shipped default library matches the code that should have built it."""

from __future__ import annotations

import os

import numpy as np
import pytest

import lodwlib
from lodwlib import CellStatus, Library, LibrarySpec
from lodwlib.blending import edge_compatibility

HERE = os.path.dirname(__file__)
#: Tolerances for recomputed cells: ruckig and libm may differ in the last bits across platforms, so
#: bitwise equality is not required; the chosen candidates must be the same.
STATE_TOL = 1e-9  # m, m/s, m/s^2
COVER_TOL = 1e-6


@pytest.fixture(scope="module")
def shipped() -> Library:
    return Library.open()


def test_shipped_file_is_the_default_preset(shipped) -> None:
    assert os.path.isfile(lodwlib.default_library_path())
    assert shipped.spec == LibrarySpec.preset("default")
    toml = os.path.join(HERE, os.pardir, "data", "default.toml")
    if os.path.exists(toml):  # in a checkout
        assert LibrarySpec.load(toml) == shipped.spec
    assert shipped.data.meta["spec_digest"] == shipped.spec.digest()


@pytest.mark.parametrize("index", [(7, 7), (0, 0), (15, 9), (3, 4), (0, 9)])
def test_recomputed_cells_match(shipped, index) -> None:
    spec = shipped.spec
    h, phi, v = spec.cell_surface(index)
    status = CellStatus(int(shipped.data.status[index]))
    try:
        seq = lodwlib.compute_lodws(h, phi, spec.scan.replace(surface_velocity=tuple(v)), limits=spec.limits,
                                    uncertainty=spec.uncertainty)
    except lodwlib.NoFeasibleWaypointError as exc:
        assert status == CellStatus.NO_FEASIBLE_WAYPOINT and shipped.data.failed_link[index] == exc.link
        return
    assert status == CellStatus.VALID
    np.testing.assert_allclose(shipped.data.lodw[index], seq.states, rtol=0, atol=STATE_TOL)
    np.testing.assert_allclose(shipped.data.cover[index], seq.cover, rtol=0, atol=COVER_TOL)
    np.testing.assert_array_equal(shipped.data.feasible[index], seq.feasible)


def test_stored_compatibility_matches_the_code(shipped) -> None:
    d = shipped.data
    again = edge_compatibility(shipped.spec, d.lodw, d.target, d.status)
    for axis, comp in d.compatible.items():
        np.testing.assert_array_equal(again[axis], comp, err_msg=axis)


def test_interpolated_chains_reachable(shipped, full) -> None:
    """The issue's goal: >= 99% of interpolated chains reachable segment by segment (ruckig oracle).

    Random off-grid (height, inclination) and horizontal position, horizontal surface velocity 1-3 m/s.
    (A vertical surface velocity moves early waypoints down by ``k T v_z``, which can break the ground
    clearance that the transformation rule knows nothing of: ``scripts/bench_library.py`` reports that case.)
    """
    rng = np.random.default_rng(11)
    g = shipped.grid
    n = 2000 if full else 300
    ok = 0
    for _ in range(n):
        h = rng.uniform(g["height"][0], g["height"][-1])
        phi = rng.uniform(g["inclination"][0], g["inclination"][-1])
        p = np.array([rng.uniform(-1, 1), rng.uniform(-10, 10), h])
        v = np.array([rng.normal(0, 0.1), rng.uniform(1.0, 3.0), 0.0])
        try:
            q = shipped.query(p, v, phi)
        except lodwlib.NoLibraryEntryError:
            continue
        ok += all(lodwlib.reachable(q.states[k], q.states[k - 1], q.segment_time, shipped.spec.limits)
                  for k in range(1, q.states.shape[0]))
    assert ok / n >= 0.99, ok / n
