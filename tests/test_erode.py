"""The centre map's compiled erosion against the numpy arithmetic it replaced, bit for bit."""

from __future__ import annotations

import numpy as np

from formplan.planning._erode import erode_cells


def _reference(flat, base, shift, fx, fy, width, radius):
    """The (footprints, robots, cells) numpy version: float32 bilinear interpolation, min over robots,
    first largest over footprints."""
    idx = base[None, None, :] + shift[:, :, None]
    wx, wy = fx[:, :, None], fy[:, :, None]
    a = flat[idx]
    a += wx * (flat[idx + 1] - a)
    c = flat[idx + width]
    c += wx * (flat[idx + width + 1] - c)
    a += wy * (c - a)
    m = a.min(axis=1) - radius
    k = np.argmax(m, axis=0)
    return m[k, np.arange(len(base))], k


def test_erode_cells_equals_the_numpy_arithmetic():
    rng = np.random.default_rng(5)
    width, height = 60, 50
    flat = rng.normal(1.0, 2.0, width * height).astype(np.float32)
    flat[::7] = flat[3]  # ties between footprints
    for F, n in ((1, 1), (6, 7), (24, 12)):
        shift = rng.integers(-5, 6, (F, n)) * width + rng.integers(-5, 6, (F, n))
        fx = rng.random((F, n)).astype(np.float32)
        fy = rng.random((F, n)).astype(np.float32)
        rows, cols = rng.integers(8, height - 8, 500), rng.integers(8, width - 8, 500)
        base = rows * width + cols
        out, which = np.empty(500, np.float32), np.empty(500, np.int16)
        erode_cells(flat, base, shift, fx, fy, width, np.float32(0.3), out, which)
        ref, k = _reference(flat, base, shift, fx, fy, width, np.float32(0.3))
        np.testing.assert_array_equal(out, ref)
        np.testing.assert_array_equal(which, k)
