"""LibrarySpec: presets, grid checks, TOML and dict round trips."""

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
