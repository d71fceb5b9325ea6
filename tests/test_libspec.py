"""LibrarySpec: presets, grid checks, TOML and dict round trips; docs/library-format.md followed to the letter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lodwlib import InvalidInputError, LibrarySpec, ScanSpec, VehicleLimits


def test_presets() -> None:
    tiny = LibrarySpec.preset("tiny")
    assert tiny.n_cells <= 8 and tiny.axes == ("height", "inclination")
    d = LibrarySpec.preset("default")
    assert d.n_cells >= 150
    assert d.height[0] <= 0.5 and d.height[-1] >= 2.0
    assert d.inclination[0] == 0.0 and d.inclination[-1] == pytest.approx(math.pi / 2)
    with pytest.raises(InvalidInputError, match="unknown library preset"):
        LibrarySpec.preset("huge")


def test_toml_and_dict_round_trip(tmp_path) -> None:
    spec = LibrarySpec(height=(1.5, 0.9), inclination=(0.2, 1.2), surface_speed=(3.0, 1.0),
                       scan=ScanSpec(n_waypoints=3), limits=VehicleLimits(max_jerk=(50, 50, 50)))
    assert spec.height == (0.9, 1.5) and spec.surface_speed == (1.0, 3.0)  # sorted
    assert spec.axes == ("height", "inclination", "surface_speed") and spec.shape == (2, 2, 2)
    path = tmp_path / "lib.toml"
    spec.save(path, header="test")
    assert LibrarySpec.load(path) == spec
    assert LibrarySpec.from_dict(spec.to_dict()) == spec
    assert spec.digest() == LibrarySpec.from_dict(spec.to_dict()).digest()
    assert spec.digest() != spec.__class__(height=spec.height, inclination=spec.inclination).digest()


def test_cell_surface_and_speed_axis() -> None:
    spec = LibrarySpec(height=(1.0,), inclination=(0.5,), surface_speed=(1.0, 2.0),
                       scan=ScanSpec(surface_velocity=(0.0, 3.0, 4.0)))
    h, phi, v = spec.cell_surface((0, 0, 1))
    assert (h, phi) == (1.0, 0.5)
    np.testing.assert_allclose(v, [0.0, 1.2, 1.6])
    assert np.linalg.norm(spec.speed_direction) == pytest.approx(1.0)
    assert list(spec.cells()) == [(0, 0, 0), (0, 0, 1)]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"height": (1.0,), "inclination": (0.0, 2.0)}, "inclination values"),
        ({"height": (1.0, 1.0), "inclination": (0.5,)}, "must not repeat"),
        ({"height": (), "inclination": (0.5,)}, "shape"),
        ({"height": (float("nan"),), "inclination": (0.5,)}, "finite"),
        ({"height": (1.0,), "inclination": (0.5,), "surface_speed": (1.0,),
          "scan": ScanSpec(surface_velocity=(0.0, 0.0, 0.0))}, "nonzero"),
        ({"height": (1.0,), "inclination": (0.5,), "scan": {"segment_time": 1}}, "ScanSpec"),
    ],
)
def test_bad_specs(kwargs, match) -> None:
    with pytest.raises(InvalidInputError, match=match):
        LibrarySpec(**kwargs)


def test_bad_toml(tmp_path) -> None:
    p = tmp_path / "a.toml"
    p.write_text("[grid]\nheight = [1.0]\n")
    with pytest.raises(InvalidInputError, match="missing \\['inclination'\\]"):
        LibrarySpec.load(p)
    p.write_text("[grid]\nheight = [1.0]\ninclination = [0.5]\nspeed = [1]\n")
    with pytest.raises(InvalidInputError, match="unknown \\['speed'\\]"):
        LibrarySpec.load(p)
    p.write_text("[grid]\nheight = [1.0]\ninclination = [0.5]\n[scan]\nsegmenttime = 1\n")
    with pytest.raises(InvalidInputError, match="segmenttime"):
        LibrarySpec.load(p)
    p.write_text("[scan]\nsegment_time = 1\n")
    with pytest.raises(InvalidInputError, match="grid"):
        LibrarySpec.load(p)
    with pytest.raises(InvalidInputError, match="cannot read"):
        LibrarySpec.load(tmp_path / "missing.toml")


# ------------------------------------------------ docs/library-format.md, followed to the letter
# A reader written from the document alone (no lodwlib internals) must agree with lodwlib.

def _synthetic(spec: LibrarySpec, seed: int, covers: tuple[float, ...] = (0.4, 0.7), invalid: float = 0.3):
    """A library's arrays without Algorithm 1: random chains, a fraction ``invalid`` of invalid cells,
    random edge flags.

    ``cover[..., 1]`` takes few values so that fallback ties happen; some flags are 2 (nonzero).
    """
    import lodwlib
    from lodwlib.libspec import CellStatus
    from lodwlib.storage import LibraryData

    rng = np.random.default_rng(seed)
    shape, n = spec.shape, spec.scan.n_waypoints
    status = np.where(rng.random(shape) < invalid, rng.integers(1, 4, shape), 0).astype(np.uint8)
    target = np.empty(shape + (9,))
    for c in spec.cells():
        h, phi, v = spec.cell_surface(c)
        target[c] = lodwlib.terminal_state([0.0, 0.0, h], v, phi, spec.scan)
    lodw = target[..., None, :] + rng.normal(0.0, 1.0, shape + (n + 1, 9))
    lodw[..., 0, :] = target
    cover = rng.uniform(0.05, 1.0, shape + (n + 1,))
    cover[..., 0] = 1.0
    cover[..., 1] = rng.choice(covers, shape)
    bad = status != CellStatus.VALID
    lodw[bad], cover[bad] = np.nan, np.nan
    compatible = {}
    for ax, name in enumerate(spec.axes):
        lo = [slice(None)] * len(shape)
        hi = [slice(None)] * len(shape)
        lo[ax], hi[ax] = slice(0, shape[ax] - 1), slice(1, shape[ax])
        both = ~bad[tuple(lo)] & ~bad[tuple(hi)]
        compatible[name] = (both * rng.choice([0, 1, 1, 2], both.shape)).astype(np.uint8)
    counts = rng.integers(0, 50, shape + (n,)).astype(np.int32)
    return LibraryData(spec=spec, lodw=lodw, cover=cover, target=target, status=status,
                       failed_link=np.zeros(shape, np.int16), candidates=counts, feasible=counts // 2,
                       fallback=counts // 5, compatible=compatible,
                       meta={"lodwlib_version": "test", "created_utc": "", "build_seconds": 0.0})


def _doc_query(data, p, v, phi):
    """``Library.query`` as docs/library-format.md states it, from the arrays alone.

    Returns ``(states, cover, cells, lookup, extrapolated, counts)`` or ``None`` (no chain);
    ``lookup`` is ``"fallback tie"`` when the fallback had exact ties of cover and weight.
    """
    import bisect
    import itertools

    spec, T = data.spec, data.spec.scan.segment_time
    axes = list(spec.axes)
    grids = [list(getattr(spec, a)) for a in axes]
    x = [p[2], phi]
    if spec.surface_speed is not None:
        u = np.asarray(spec.scan.surface_velocity) / np.linalg.norm(spec.scan.surface_velocity)
        x.append(float(u @ v))
    extrapolated = any(xi < g[0] or xi > g[-1] for xi, g in zip(x, grids, strict=True))
    pairs = []
    for xi, g in zip(x, grids, strict=True):
        xi = min(max(xi, g[0]), g[-1])
        if len(g) == 1:
            pairs.append([(0, 1.0)])
            continue
        i = min(max(bisect.bisect_right(g, xi) - 1, 0), len(g) - 2)
        t = (xi - g[i]) / (g[i + 1] - g[i])
        pairs.append([q for q in ((i, 1.0 - t), (i + 1, t)) if q[1] > 0.0])
    corners = [(tuple(i for i, _ in c), math.prod(w for _, w in c)) for c in itertools.product(*pairs)]
    valid = [data.status[c] == 0 for c, _ in corners]

    def edge_ok(a, b):
        diff = [k for k in range(len(a)) if a[k] != b[k]]
        if len(diff) != 1:
            return True  # not an edge
        lower = min(a, b)
        return data.compatible[axes[diff[0]]][lower] != 0

    if all(valid) and all(edge_ok(a, b) for (a, _), (b, _) in itertools.combinations(corners, 2)):
        used, lookup = corners, "interpolated"
    else:
        best = None
        for (c, w), ok in zip(corners, valid, strict=True):
            if ok and (best is None or (data.cover[c][1], w) > (data.cover[best[0]][1], best[1])):
                best = (c, w)  # strictly better only: the first of equals stays
        if best is None:
            return None
        key = (data.cover[best[0]][1], best[1])
        tied = sum(ok and (data.cover[c][1], w) == key for (c, w), ok in zip(corners, valid, strict=True)) > 1
        used, lookup = [(best[0], 1.0)], "fallback tie" if tied else "fallback"
    s, c_ = math.sin(phi), math.cos(phi)
    sc = spec.scan
    xT = np.array([p[0], p[1] - sc.contact_offset * s, p[2] + sc.contact_offset * c_,
                   v[0], v[1] + sc.normal_speed * s + sc.tangential_speed * c_,
                   v[2] - sc.normal_speed * c_ + sc.tangential_speed * s, 0.0, -9.81 * s, 9.81 * c_ - 9.81])
    chain = sum(w * data.lodw[c] for c, w in used)
    d = xT - sum(w * data.target[c] for c, w in used)
    states = np.array([chain[k] + np.r_[d[0:3] - k * T * d[3:6], d[3:6], 0, 0, 0] for k in range(len(chain))])
    states[0] = xT
    cover = sum(w * data.cover[c] for c, w in used)
    main = max(used, key=lambda cw: cw[1])[0]
    return states, cover, used, lookup, extrapolated, data.candidates[main]


@pytest.mark.filterwarnings("ignore::lodwlib.LodwWarning")  # random queries: many clamped or below the ground
@pytest.mark.parametrize("speed_axis", [False, True])
def test_doc_lookup_reproduces_query(speed_axis: bool) -> None:
    from lodwlib import Library
    from lodwlib.library import NoLibraryEntryError

    spec = LibrarySpec(height=(0.5, 1.0, 1.5, 2.5), inclination=(0.0, 0.5, 1.0, 1.5),
                       surface_speed=(1.0, 2.0, 4.0) if speed_axis else None)
    kinds = {"interpolated": 0, "fallback": 0, "fallback tie": 0, "none": 0}
    for seed in range(3):
        data = _synthetic(spec, seed)
        lib = Library(data)
        rng = np.random.default_rng(100 + seed)
        for _ in range(300):
            # on grid values, at exact midpoints (ties), inside, and outside the grid
            h = rng.choice([rng.uniform(0.0, 3.0), rng.choice(spec.height), 0.75, 1.25, 2.0])
            phi = float(rng.choice([rng.uniform(0.0, math.pi / 2), rng.choice(spec.inclination), 0.25, 0.75]))
            speed = rng.choice([rng.uniform(0.0, 5.0), 1.5, 3.0, 2.0])
            p = [float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)), float(h)]
            v = [float(rng.normal()), float(speed), float(rng.normal())]
            want = _doc_query(data, p, v, phi)
            if want is None:
                with pytest.raises(NoLibraryEntryError, match="no chain"):
                    lib.query(p, v, phi)
                kinds["none"] += 1
                continue
            got = lib.query(p, v, phi)
            states, cover, used, lookup, extrapolated, counts = want
            np.testing.assert_allclose(got.states, states, rtol=0, atol=1e-12)
            np.testing.assert_allclose(got.cover, cover, rtol=0, atol=1e-14)
            assert [c for c, _ in got.cells] == [c for c, _ in used]
            np.testing.assert_allclose([w for _, w in got.cells], [w for _, w in used], rtol=0, atol=1e-15)
            assert str(got.lookup) == lookup.split()[0] and got.extrapolated == extrapolated
            np.testing.assert_array_equal(got.candidates, counts)
            kinds[lookup] += 1
    assert min(kinds.values()) >= 20, kinds


def test_doc_fallback_tie_is_first_in_corner_order() -> None:
    from lodwlib import Library

    # exact binary grid values: the centre query has t = 0.5 on both axes, all corner weights 0.25
    spec = LibrarySpec(height=(1.0, 1.5), inclination=(0.5, 1.0))

    def fallback_cell(h: float, invalid: tuple = (), better: tuple = ()) -> tuple:
        data = _synthetic(spec, 0, invalid=0.0)
        for comp in data.compatible.values():
            comp[:] = 0  # nothing blends: always the fallback
        data.cover[..., 1] = 0.6
        for c in invalid:
            data.status[c] = 1
        for c in better:
            data.cover[c + (1,)] = 0.61
        got = Library(data).query([0.0, 0.0, h], [0.0, 3.0, 0.0], 0.75)
        assert str(got.lookup) == "fallback" and len(got.cells) == 1 and got.cells[0][1] == 1.0
        return got.cells[0][0]

    assert fallback_cell(1.25) == (0, 0)  # four-way tie of cover and weight: the first corner
    assert fallback_cell(1.25, invalid=((0, 0),)) == (0, 1)  # the next valid one in C order
    assert fallback_cell(1.25, better=((1, 1),)) == (1, 1)  # cover[1] first
    assert fallback_cell(1.3) == (1, 0)  # cover tied: the larger weight (nearer height 1.5)


def _doc_seal(path, upper: bool = False) -> None:
    """Seal a file as the document says: magic, 64 lowercase hex digits, newline, zero bytes to 512."""
    import hashlib

    with open(path, "rb") as fh:
        fh.seek(512)
        digest = hashlib.sha256(fh.read()).hexdigest()
    head = b"LODWLIB-LIBRARY sha256=" + (digest.upper() if upper else digest).encode() + b"\n"
    with open(path, "r+b") as fh:
        fh.write(head.ljust(512, b"\0"))


def test_doc_reading_rules(tmp_path) -> None:
    import hashlib

    import h5py

    from lodwlib import Library, LibraryError
    from lodwlib.storage import write_library

    spec = LibrarySpec(height=(1.0, 1.5), inclination=(0.5, 1.0))
    data = _synthetic(spec, 1)
    path = tmp_path / "lib.h5"
    write_library(path, data)
    with h5py.File(path, "r") as f:
        assert "units" not in f["compatible/height"].attrs and "units" in f["grid/height"].attrs
        assert f.attrs["spec_digest"] == hashlib.sha256(f.attrs["spec_json"].encode()).hexdigest()
    head = path.read_bytes()[:512]
    _doc_seal(path)
    assert path.read_bytes()[:512] == head  # the document's seal is lodwlib's, byte for byte
    want = Library.open(path).query([0, 0, 1.2], [0, 3, 0], 0.7).states
    # status_codes_json and units_json are informational: changed or missing, the file still opens
    with h5py.File(path, "r+") as f:
        f.attrs["status_codes_json"] = "{}"
        del f.attrs["units_json"]
    _doc_seal(path)
    np.testing.assert_array_equal(Library.open(path).query([0, 0, 1.2], [0, 3, 0], 0.7).states, want)
    _doc_seal(path, upper=True)
    with pytest.raises(LibraryError, match="checksum"):
        Library.open(path)
    # a grid value one ulp off the spec (its sha256 updated) is refused
    with h5py.File(path, "r+") as f:
        g = f["grid/height"][()]
        g[1] = np.nextafter(g[1], 2.0)
        f["grid/height"][...] = g
        f["grid/height"].attrs["sha256"] = hashlib.sha256(g.astype("<f8").tobytes()).hexdigest()
    _doc_seal(path)
    with pytest.raises(LibraryError, match="grid/height disagrees with the spec"):
        Library.open(path)
