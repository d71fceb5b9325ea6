"""Runtime lookup: exact at grid points, Property 2 shifts, blending, clamping, fallback, bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import lodwlib
from lodwlib import InvalidInputError, Library, LookupKind, NoLibraryEntryError, terminal_state, transform_waypoints
from lodwlib.storage import read_library

#: Property 2 and blending are exact up to float rounding of a few additions (m, m/s, m/s^2).
EXACT = 1e-12
#: The brute-force blend sums in another order.
BLEND_TOL = 1e-10


@pytest.fixture(scope="module")
def lib(tiny_library) -> Library:
    return Library.open(tiny_library)


def test_grid_point_is_the_stored_chain(lib) -> None:
    for index in lib.spec.cells():
        h, phi, v = lib.spec.cell_surface(index)
        q = lib.query([0.0, 0.0, h], v, phi)
        np.testing.assert_allclose(q.states, lib.data.lodw[index], rtol=0, atol=EXACT)
        assert q.cells == ((index, 1.0),) and q.lookup == LookupKind.INTERPOLATED and not q.extrapolated


def test_query_applies_property_2(lib) -> None:
    """At a grid height/inclination, any position and velocity is the stored chain moved by the rule."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        index = (int(rng.integers(2)), int(rng.integers(3)))
        h, phi, _ = lib.spec.cell_surface(index)
        p = np.array([rng.uniform(-2, 2), rng.uniform(-20, 20), h])
        v = np.array([rng.normal(0, 0.2), rng.uniform(1, 3), rng.normal(0, 0.2)])
        q = lib.query(p, v, phi)
        want = transform_waypoints(lib.data.lodw[index], lib.data.target[index], terminal_state(p, v, phi),
                                   lib.segment_time)
        np.testing.assert_allclose(q.states, want, rtol=0, atol=EXACT)


def test_interior_blend_against_brute_force(lib) -> None:
    """Bilinear blend of the four corners, each moved to the query target with da = 0, row 0 exact."""
    g = lib.grid
    rng = np.random.default_rng(3)
    for _ in range(20):
        h = rng.uniform(g["height"][0], g["height"][-1])
        phi = rng.uniform(g["inclination"][0], g["inclination"][-1])
        p, v = np.array([0.4, -3.0, h]), np.array([0.0, 2.2, 0.1])
        q = lib.query(p, v, phi)
        target = terminal_state(p, v, phi)
        i = min(np.searchsorted(g["height"], h) - 1, len(g["height"]) - 2)
        j = min(np.searchsorted(g["inclination"], phi) - 1, len(g["inclination"]) - 2)
        th = (h - g["height"][i]) / (g["height"][i + 1] - g["height"][i])
        tp = (phi - g["inclination"][j]) / (g["inclination"][j + 1] - g["inclination"][j])
        want = np.zeros_like(q.states)
        for di, wi in ((0, 1 - th), (1, th)):
            for dj, wj in ((0, 1 - tp), (1, tp)):
                old = lib.data.target[i + di, j + dj]
                new = target.copy()
                new[6:9] = old[6:9]
                want += wi * wj * transform_waypoints(lib.data.lodw[i + di, j + dj], old, new, lib.segment_time)
        want[0] = target
        np.testing.assert_allclose(q.states, want, rtol=0, atol=BLEND_TOL)
        assert q.lookup == LookupKind.INTERPOLATED and len(q.cells) == 4
        assert sum(w for _, w in q.cells) == pytest.approx(1.0)


def test_extrapolation_is_clamped_and_flagged(lib) -> None:
    top = lib.grid["height"][-1]
    phi = lib.grid["inclination"][1]
    q = lib.query([0.0, 0.0, top + 0.7], [0.0, 3.0, 0.0], phi)
    assert q.extrapolated and q.cells == (((1, 1), 1.0),)
    np.testing.assert_allclose(q.states[:, 2], lib.data.lodw[1, 1, :, 2] + 0.7, atol=EXACT)
    q = lib.query([0.0, 0.0, 1.2], [0.0, 3.0, 0.0], math.radians(89.0))
    assert q.extrapolated and {c[0][1] for c in q.cells} == {2}
    assert not lib.query([0.0, 0.0, 1.2], [0.0, 3.0, 0.0], phi).extrapolated


def test_incompatible_edge_falls_back_to_better_neighbour(tiny_library) -> None:
    data = read_library(tiny_library)
    comp = {a: np.zeros_like(c) for a, c in data.compatible.items()}
    lib = Library(dataclasses.replace(data, compatible=comp))
    h = 1.0 + 0.3 * 0.4
    phi = math.radians(63.0)
    q = lib.query([0.0, 0.0, h], [0.0, 3.0, 0.0], phi)
    assert q.lookup == LookupKind.FALLBACK and len(q.cells) == 1
    corners = [(0, 0), (0, 1), (1, 0), (1, 1)]
    best = max(corners, key=lambda c: data.cover[c][1])
    assert data.cover[q.cells[0][0]][1] == data.cover[best][1]
    assert q.states[0] == pytest.approx(terminal_state([0.0, 0.0, h], [0.0, 3.0, 0.0], phi))


def test_invalid_cells(tmp_path) -> None:
    """Invalid cells keep their status, are never blended, and a query among them only raises."""
    spec = lodwlib.LibrarySpec(height=(0.0, 0.5), inclination=(math.radians(90.0),))
    path = tmp_path / "bad-cells.h5"
    rep = lodwlib.build_library(spec, path, progress=False)
    assert rep.invalid == 2
    lib = Library.open(path)
    assert lib.data.status.tolist() == [[lodwlib.CellStatus.BELOW_GROUND_CLEARANCE],
                                        [lodwlib.CellStatus.NO_FEASIBLE_WAYPOINT]]
    assert lib.data.failed_link[1, 0] == 1
    assert np.all(np.isnan(lib.data.lodw))
    with pytest.raises(NoLibraryEntryError, match="no valid library cell"):
        lib.query([0.0, 0.0, 0.3], [0.0, 3.0, 0.0], math.radians(90.0))
    with pytest.raises(NoLibraryEntryError, match="NO_FEASIBLE_WAYPOINT"):
        lib.chain((1, 0))


@pytest.mark.parametrize(
    "args, match",
    [
        (([0.0, 0.0, float("nan")], [0, 3, 0], 1.0), "surface_position"),
        (([0.0, 0.0, 1.0], [0, 3], 1.0), "surface_velocity"),
        (([0.0, 0.0, 1.0], [0, 3, float("inf")], 1.0), "surface_velocity"),
        (([0.0, 0.0, 1.0], [0, 3, 0], 1.7), "inclination"),
        (([0.0, 0.0, 1.0], [0, 3, 0], float("nan")), "inclination"),
        (("abc", [0, 3, 0], 1.0), "surface_position"),
        ((np.zeros((3, 1)), [0, 3, 0], 1.0), "surface_position"),
    ],
)
def test_bad_queries(lib, args, match) -> None:
    with pytest.raises(InvalidInputError, match=match):
        lib.query(*args)


def test_query_result_is_frozen(lib) -> None:
    p = np.array([0.0, 1.0, 1.2])
    q = lib.query(p, [0.0, 3.0, 0.0], 1.2)
    p[2] = 5.0  # the caller's array is not aliased
    assert q.surface_position[2] == 1.2
    with pytest.raises(ValueError):
        q.states[0, 0] = 1.0


def test_surface_speed_axis(tmp_path) -> None:
    """With a speed axis the speed coordinate is v . u; blending and clamping act on it like on the others."""
    spec = lodwlib.LibrarySpec(height=(1.2,), inclination=(math.radians(70.0),), surface_speed=(1.0, 3.0))
    path = tmp_path / "speed.h5"
    lodwlib.build_library(spec, path, progress=False)
    lib = Library.open(path)
    assert lib.spec.axes == ("height", "inclination", "surface_speed") and lib.data.lodw.shape[:3] == (1, 1, 2)
    np.testing.assert_allclose(lib.data.target[0, 0, 0, 3:6] - lib.data.target[0, 0, 1, 3:6], [0.0, -2.0, 0.0])
    phi = math.radians(70.0)
    q = lib.query([0.0, 0.0, 1.2], [0.0, 2.5, 0.0], phi)
    assert {c[0]: c[1] for c in q.cells} == {(0, 0, 0): pytest.approx(0.25), (0, 0, 1): pytest.approx(0.75)}
    if q.lookup == LookupKind.INTERPOLATED:
        assert lib.data.compatible["surface_speed"][0, 0, 0] == 1
    # exactly on a speed grid value: the stored chain at that speed, moved by the rule (here only by dx)
    q = lib.query([0.5, 0.0, 1.2], [0.0, 3.0, 0.0], phi)
    assert q.cells == (((0, 0, 1), 1.0),)
    want = transform_waypoints(lib.data.lodw[0, 0, 1], lib.data.target[0, 0, 1],
                               terminal_state([0.5, 0.0, 1.2], [0.0, 3.0, 0.0], phi), lib.segment_time)
    np.testing.assert_allclose(q.states, want, atol=EXACT)
    q = lib.query([0.0, 0.0, 1.2], [0.0, 4.0, 0.0], phi)
    assert q.extrapolated and q.cells == (((0, 0, 1), 1.0),)
