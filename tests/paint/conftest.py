"""Shared helpers for the paint tests: a boustrophedon raster over a flat rectangle."""

from __future__ import annotations

import numpy as np
import pytest


def _raster(lx: float, ly: float, *, z0: float, standoff: float, spacing: float, speed: float,
            lead: float, dt: float = 0.008) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Straight strokes along x, spacing along y, the outer ones on or beyond the edges, gun down."""
    n = int(np.ceil(ly / spacing - 1e-9)) + 1
    ys = (np.arange(n) - (n - 1) / 2) * spacing
    pos, xax, spray = [], [], []
    for i, y in enumerate(ys):
        sgn = 1.0 if i % 2 == 0 else -1.0
        xs = np.arange(-lx / 2 - lead, lx / 2 + lead + 1e-12, speed * dt)[:: int(sgn)]
        pos += [[x, y, z0 + standoff] for x in xs]
        xax += [[sgn, 0.0, 0.0]] * len(xs)
        spray += [True] * (len(xs) - 1) + [False]
    pos, xax = np.array(pos), np.array(xax)
    zax = np.tile([0.0, 0.0, -1.0], (len(pos), 1))
    T = np.zeros((len(pos), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3], T[:, 3, 3] = xax, np.cross(zax, xax), zax, pos, 1.0
    t = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1) / speed)])
    return T, t, np.array(spray)


def _grid(lx: float, ly: float, spacing: float, z0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    gx = np.arange(-lx / 2, lx / 2 + 1e-9, spacing)
    gy = np.arange(-ly / 2, ly / 2 + 1e-9, spacing)
    X, Y = np.meshgrid(gx, gy)
    pts = np.c_[X.ravel(), Y.ravel(), np.full(X.size, z0)]
    return pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1))


@pytest.fixture
def raster():
    return _raster


@pytest.fixture
def grid():
    return _grid
