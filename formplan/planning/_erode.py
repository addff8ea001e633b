"""The centre map's erosion compiled (numba, parallel over the cells): for each open cell, the best
footprint's clearance, with no ``(footprints, robots, cells)`` temporaries.

This module imports numba at its top, so :class:`~formplan.planning.cspace.CentreMap` imports it when it
builds its first map. The arithmetic is that of the numpy version it replaces, in float32 and in the same
order: each robot's bilinear interpolation of the distance grid at its sub-cell offset, the smallest over
the robots minus the radius, the largest over the footprints (the first footprint wins a tie).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, nogil=True, parallel=True)
def erode_cells(flat, base, shift, fx, fy, width, radius, out, which):
    """``out[k]`` = max over footprints ``f`` of min over robots ``i`` of the bilinearly interpolated distance
    at cell ``base[k]`` shifted by ``shift[f, i]`` (weights ``fx[f, i]``, ``fy[f, i]``), minus ``radius``;
    ``which[k]`` the first ``f`` reaching it. ``flat`` is the padded distance grid (float32, row width
    ``width``), ``radius`` a float32."""
    F, n = shift.shape
    for k in prange(base.shape[0]):
        best = np.float32(-np.inf)
        arg = 0
        for f in range(F):
            lo = np.float32(np.inf)
            for i in range(n):
                idx = base[k] + shift[f, i]
                wx, wy = fx[f, i], fy[f, i]
                a = flat[idx]
                a = a + wx * (flat[idx + 1] - a)
                c = flat[idx + width]
                c = c + wx * (flat[idx + width + 1] - c)
                a = a + wy * (c - a)
                if a < lo:
                    lo = a
            v = lo - radius
            if v > best:
                best, arg = v, f
        out[k] = best
        which[k] = arg
