"""The shipped default library matches the code that should have built it."""

from __future__ import annotations

import os

import numpy as np
import pytest

import lodwlib
from lodwlib import CellStatus, Library, LibrarySpec
from lodwlib.build import edge_compatibility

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
