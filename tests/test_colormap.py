"""Colour maps read from matplotlib's tables against matplotlib itself."""

from __future__ import annotations

import numpy as np
import pytest

from paintopt._colormap import colormap_rgb


@pytest.mark.parametrize("name", ["viridis", "magma", "cividis", "coolwarm"])
def test_colours_equal_matplotlibs(name):
    matplotlib = pytest.importorskip("matplotlib")
    x = np.r_[np.linspace(-0.2, 1.2, 20_001), 0.0, 1.0, 255.5 / 256, np.nan]
    want = np.asarray(matplotlib.colormaps[name](np.clip(x, 0.0, 1.0)))[..., :3]
    np.testing.assert_array_equal(colormap_rgb(name, x), want)  # the same entries, not just close


def test_table_lookup_shape_and_ends():
    rgb = colormap_rgb("viridis", np.array([[0.0, 1.0], [0.5, 2.0]]))
    assert rgb.shape == (2, 2, 3)
    np.testing.assert_array_equal(rgb[0, 1], rgb[1, 1])  # clipped to 1
    assert not np.array_equal(rgb[0, 0], rgb[1, 0])
