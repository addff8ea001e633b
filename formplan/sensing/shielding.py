r"""Shielding: attenuation of a source's photons along the ray through every obstacle it crosses.

The ray from a source at ``s`` to a detector at ``p`` crosses obstacle ``k`` along a chord of length
``L_k`` [m]; the uncollided flux is multiplied by the transmission (DESIGN.md, "Radiation")

.. math::  T(s, p) = \exp\Big(-\sum_k \mu_k L_k(s, p)\Big)

with ``mu_k`` the obstacle's linear attenuation coefficient [1/m]. This is the narrow-beam
(uncollided) model: photons scattered in the wall and still reaching the detector (the build-up
factor, 2 to 5 behind a few mean free paths of concrete at 662 keV) are not counted, so behind a
thick wall it under-predicts the count rate.

Chords, all rays at once
------------------------
Every convex obstacle of the :class:`~formplan.geometry.World` (boxes, oriented or not, and convex
polygons) is the intersection of its edges' half-planes ``n_m . x - c_m <= 0``, which the world
keeps packed as arrays. Along the segment ``x(t) = a + t (b - a)``, ``t`` in ``[0, 1]``, each edge
line's value ``h_m(t) = h_m(a) + t (h_m(b) - h_m(a))`` is linear, so the segment is inside that
half-plane on one interval whose end is ``t* = h_m(a) / (h_m(a) - h_m(b))``: the slab method
(for a box the opposite edges are the two slabs) generalised to any convex polygon (Cyrus-Beck).
The chord is ``|b - a| max(0, min_m t_exit - max_m t_enter)``. Only the edge values at the ends
are needed, ``(n_a, E)`` and ``(n_b, E)`` matrix products, and the rest is one broadcast over
``(n_a, n_b, edges)``: no loop over rays or obstacles. A ray parallel to an edge has
``h_m(a) = h_m(b)`` and is inside or outside that half-plane for all ``t``, with no division.
Discs use the closed form: the segment's parameter interval within ``r`` of the centre.

For the case that matters, ``n`` detectors against ``N`` candidate sources (a filter's particles),
:meth:`Shielding.optical_depth_pairs` runs the same arithmetic in one compiled loop over the pairs
(numba, :mod:`formplan.sensing._kernels`, parallel over the sources), with no ``(N, E)`` temporaries:
a pair skips an obstacle when its bounding box misses the segment's, or when the source lies outside
the obstacle's wedge as seen from the detector (between the two rays that graze it) or nearer than
it, and the edge test ends at the first edge line with both ends outside it (the Cohen-Sutherland
rejection).

Obstacles are closed sets: a segment running along a face has the length of its overlap with the
face as its chord, and a segment touching a corner or a tangent point has chord 0.

Default coefficients at 662 keV (Cs-137)
----------------------------------------
``mu = (mu/rho) rho``, with ``mu/rho`` interpolated log-log at 0.6617 MeV between the 0.6 and 0.8 MeV
rows of NIST Standard Reference Database 126 (J. H. Hubbell and S. M. Seltzer, *Tables of X-Ray Mass
Attenuation Coefficients and Mass Energy-Absorption Coefficients*, NISTIR 5632, Tables 3 and 4; the
same values XCOM gives):

=========  ============================  ================  ==============
material   mu/rho [cm²/g] (0.6 / 0.8 MeV)  rho [g/cm³]      mu [1/m]
=========  ============================  ================  ==============
concrete   0.0806 / 0.0707 -> 0.0771     2.30 (ordinary)   17.7
steel      0.0768 / 0.0670 -> 0.0733     7.85 (iron's mu/rho)  57.5
=========  ============================  ================  ==============

So 20 cm of concrete transmits ``exp(-3.54)`` = 2.9 % and 1 cm of steel 56 %.
"""

from __future__ import annotations

import math

import numpy as np

from formplan.errors import RadiationError

#: Linear attenuation coefficient [1/m] of ordinary concrete (2.30 g/cm³) at 662 keV (module docstring).
MU_CONCRETE = 17.7
#: Linear attenuation coefficient [1/m] of steel (7.85 g/cm³) at 662 keV (module docstring).
MU_STEEL = 57.5
#: Named materials accepted wherever a coefficient is asked for: ``mu`` [1/m] at 662 keV.
MATERIALS = {"air": 0.0, "none": 0.0, "concrete": MU_CONCRETE, "steel": MU_STEEL}


def attenuation_coefficient(value: float | str, name: str = "mu") -> float:
    """A linear attenuation coefficient [1/m] from a number or a material name of :data:`MATERIALS`.

    Parameters
    ----------
    value:
        ``mu`` [1/m], finite and ``>= 0``, or ``"concrete"``, ``"steel"``, ``"air"``/``"none"``.
    name:
        The argument's name for the error message.

    Raises
    ------
    RadiationError
        (a ``ValueError``) naming ``name`` for a negative, non-finite or unknown value.
    """
    if isinstance(value, str):
        try:
            return MATERIALS[value.lower()]
        except KeyError:
            raise RadiationError(f"{name}: unknown material {value!r}; expected a number [1/m] or one of "
                                 f"{', '.join(MATERIALS)}") from None
    if isinstance(value, bool):
        raise RadiationError(f"{name}: expected a number [1/m] or a material name, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v < 0:
        raise RadiationError(f"{name}: attenuation coefficient must be >= 0 and finite [1/m], got {v}")
    return v


class Shielding:
    """Chord lengths and transmission of source-to-detector rays through a world's obstacles.

    Built once per world; :meth:`chords`, :meth:`optical_depth` and :meth:`transmission` take any
    number of rays at once (the method is in the module docstring). Obstacles with ``mu = 0`` are
    dropped at construction, so they cost nothing.

    Parameters
    ----------
    world:
        The :class:`~formplan.geometry.World` whose obstacles shield.
    mu:
        Per obstacle, in the world's order: ``(K,)`` coefficients [1/m] or material names (see
        :func:`attenuation_coefficient`), or a mapping from obstacle name to coefficient/material; a
        single number or name applies to every obstacle.
    default:
        Coefficient [1/m] or material for the obstacles a mapping ``mu`` does not name (map-file
        obstacles among them).

    Raises
    ------
    RadiationError
        For a negative or non-finite coefficient, an unknown material or obstacle name, or a
        sequence of the wrong length (the message names ``mu`` or ``default``).
    """

    def __init__(self, world, mu=MU_CONCRETE, default: float | str = MU_CONCRETE) -> None:
        obstacles = list(world.obstacles)
        k = len(obstacles)
        dflt = attenuation_coefficient(default, "default")
        if isinstance(mu, dict):
            names = {o.name for o in obstacles}
            unknown = sorted(set(mu) - names)
            if unknown:
                raise RadiationError(f"mu: no obstacle named {unknown[0]!r} in the world")
            coef = np.array([attenuation_coefficient(mu[o.name], f"mu[{o.name!r}]") if o.name in mu else dflt
                             for o in obstacles], float)
        elif isinstance(mu, str) or np.ndim(mu) == 0:
            coef = np.full(k, attenuation_coefficient(mu, "mu"))
        else:
            vals = list(mu)
            if len(vals) != k:
                raise RadiationError(f"mu: expected {k} coefficients (one per obstacle), got {len(vals)}")
            coef = np.array([attenuation_coefficient(v, f"mu[{i}]") for i, v in enumerate(vals)], float)
        self.world = world
        #: ``(K,)`` coefficient [1/m] of every obstacle, in the world's order.
        self.mu = coef
        self.mu.setflags(write=False)
        kinds = np.array([o.kind for o in obstacles]) if k else np.zeros(0, str)
        poly = np.flatnonzero((kinds != "circle") & (coef > 0)) if k else np.zeros(0, np.int64)
        circ = np.flatnonzero((kinds == "circle") & (coef > 0)) if k else np.zeros(0, np.int64)
        self._poly_ids, self._circ_ids = poly, circ
        m_max = max((len(obstacles[i].vertices) for i in poly), default=3)
        normals = np.zeros((len(poly), m_max, 2))
        offsets = np.zeros((len(poly), m_max))
        for j, i in enumerate(poly):   # once per world: the edge lines of each convex obstacle
            v = np.asarray(obstacles[i].vertices, float)
            e = np.roll(v, -1, axis=0) - v
            n = np.c_[e[:, 1], -e[:, 0]] / np.linalg.norm(e, axis=1, keepdims=True)   # outward (CCW)
            normals[j, :len(v)], normals[j, len(v):] = n, n[0]        # padding repeats a real edge line
            offsets[j, :len(v)] = np.einsum("mi,mi->m", n, v)
            offsets[j, len(v):] = offsets[j, 0]
        verts = np.zeros((len(poly), m_max, 2))
        for j, i in enumerate(poly):
            v = np.asarray(obstacles[i].vertices, float)
            verts[j, :len(v)], verts[j, len(v):] = v, v[-1]
        self._verts = verts                                           # (P, M, 2), padding repeats a vertex
        self._box = (np.c_[verts[..., 0].min(axis=1), verts[..., 0].max(axis=1), verts[..., 1].min(axis=1),
                           verts[..., 1].max(axis=1)] if len(poly) else np.zeros((0, 4)))   # (P, 4) x0 x1 y0 y1
        self._cent = verts.mean(axis=1) if len(poly) else np.zeros((0, 2))   # inside each convex obstacle
        self._n = np.ascontiguousarray(normals.reshape(-1, 2).T)      # (2, P*M), polygon-major
        self._c = offsets.reshape(-1)                                 # (P*M,)
        self._m = m_max
        self._circ = np.ascontiguousarray(np.array([[*obstacles[i].center, obstacles[i].radius]
                                                    for i in circ]).reshape(-1, 3))
        self._mu_poly = np.ascontiguousarray(coef[poly])
        self._mu_circ = np.ascontiguousarray(coef[circ])

    @property
    def active(self) -> bool:
        """True when some obstacle attenuates (``mu > 0``)."""
        return bool(len(self._poly_ids) or len(self._circ_ids))

    @staticmethod
    def _fraction_poly(ha: np.ndarray, hb: np.ndarray) -> np.ndarray:
        """Chord fraction ``(...,)`` of segments given their ends' edge-line values ``(M, ...)`` (Cyrus-Beck).

        Edge ``m`` holds the segment for ``t >= t*`` when ``h`` falls along it (``ha > hb``) and for
        ``t <= t*`` when it rises, ``t* = ha / (ha - hb)``. An edge line parallel to the segment
        (``ha = hb``) gives ``t* = +inf`` when the segment is outside it (no chord), ``-inf`` inside
        (no constraint), NaN on it (no constraint: ``fmax`` skips NaN).
        """
        den = ha - hb
        with np.errstate(divide="ignore", invalid="ignore"):
            ts = ha / den
        t_lo = np.fmax.reduce(np.where(den >= 0.0, ts, 0.0), axis=0)
        t_hi = np.fmin.reduce(np.where(den < 0.0, ts, 1.0), axis=0)
        return np.clip(np.minimum(t_hi, 1.0) - np.maximum(t_lo, 0.0), 0.0, None)

    @staticmethod
    def _fraction_disc(rel: np.ndarray, d: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Chord fraction ``(...,)`` of segments ``a -> a + d`` through discs of radius ``r``, ``rel = c - a``."""
        dd = np.einsum("...i,...i->...", d, d)
        safe = np.where(dd > 0, dd, 1.0)
        tc = np.einsum("...i,...i->...", rel, d) / safe                    # parameter of the closest point
        perp2 = np.einsum("...i,...i->...", rel, rel) - tc * tc * dd       # squared distance to the line
        half2 = (r * r - perp2) / safe
        half = np.sqrt(np.clip(half2, 0.0, None))
        return np.where((half2 > 0) & (dd > 0),
                        np.clip(np.minimum(tc + half, 1.0) - np.maximum(tc - half, 0.0), 0.0, None), 0.0)

    @staticmethod
    def _check(a, b) -> tuple[np.ndarray, np.ndarray]:
        a = np.asarray(a, float)
        b = np.asarray(b, float)
        if a.shape[-1:] != (2,) or b.shape[-1:] != (2,):
            raise RadiationError(f"segment ends: expected (..., 2) arrays, got shapes {a.shape} and {b.shape}")
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            raise RadiationError("segment ends: positions must be finite")
        return a, b

    def _parts(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray]:
        """Chord fractions ``(..., P)`` of the convex obstacles, ``(..., C)`` of the discs, and the lengths."""
        a, b = self._check(a, b)
        d = b - a
        length = np.sqrt(np.einsum("...i,...i->...", d, d))
        fp = fc = None
        if len(self._poly_ids):
            ha, hb = np.broadcast_arrays(a @ self._n - self._c, b @ self._n - self._c)   # (..., P*M)
            shape = ha.shape[:-1] + (len(self._poly_ids), self._m)
            fp = self._fraction_poly(np.moveaxis(ha.reshape(shape), -1, 0), np.moveaxis(hb.reshape(shape), -1, 0))
        if len(self._circ_ids):
            rel = self._circ[:, :2] - a[..., None, :]                                   # (..., C, 2)
            fc = self._fraction_disc(rel, d[..., None, :], self._circ[:, 2])
        return fp, fc, length

    def chords(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Chord length of every segment ``a -> b`` through every obstacle.

        Parameters
        ----------
        a, b:
            ``(..., 2)`` segment ends [m], broadcast against each other (``(n, 1, 2)`` and ``(1, m, 2)``
            give all ``n x m`` pairs).

        Returns
        -------
        ``(..., K)`` chord lengths [m], one per obstacle of the world in its order (0 for obstacles
        with ``mu = 0``, which are not intersected).
        """
        fp, fc, length = self._parts(a, b)
        out = np.zeros(length.shape + (len(self.mu),))
        if fp is not None:
            out[..., self._poly_ids] = fp * length[..., None]
        if fc is not None:
            out[..., self._circ_ids] = fc * length[..., None]
        return out

    def optical_depth(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``(...,)`` ``sum_k mu_k L_k`` [-] of the segments ``a -> b`` (``(..., 2)``, broadcast) [m]."""
        fp, fc, length = self._parts(a, b)
        tau = np.zeros(length.shape)
        if fp is not None:
            tau = tau + fp @ self._mu_poly
        if fc is not None:
            tau = tau + fc @ self._mu_circ
        return tau * length

    def transmission(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``(...,)`` uncollided transmission ``exp(-sum_k mu_k L_k)`` of the segments ``a -> b`` [m]."""
        if not self.active:
            return np.ones(np.broadcast_shapes(np.shape(a), np.shape(b))[:-1])
        return np.exp(-self.optical_depth(a, b))

    def optical_depth_pairs(self, detectors: np.ndarray, sources: np.ndarray) -> np.ndarray:
        """``(n, N)`` optical depth ``sum_k mu_k L_k`` [-] of the ray from every source to every detector.

        The same numbers as ``optical_depth(sources[None], detectors[:, None])`` (to rounding), computed by
        a compiled loop over the pairs, in parallel over the sources (module docstring): a pair skips an
        obstacle whose bounding box its segment's misses, or whose wedge from the detector it misses.

        Parameters
        ----------
        detectors:
            ``(n, 2)`` detector positions [m].
        sources:
            ``(N, 2)`` source positions [m] (the particles of a filter, say).
        """
        p, q = self._check(detectors, sources)
        p, q = np.ascontiguousarray(p.reshape(-1, 2)), np.ascontiguousarray(q.reshape(-1, 2))
        if not self.active or not len(p) or not len(q):
            return np.zeros((len(p), len(q)))
        from formplan.sensing import _kernels

        out = np.empty((len(p), len(q)))   # every entry written; np.zeros' fresh pages fault in the loop
        _kernels.pairs_depth(p, q, *self.pair_terms(), out)
        return out

    def pair_terms(self) -> tuple:
        """The compiled pair loops' obstacle arguments (:mod:`formplan.sensing._kernels`): the polygons'
        unit outward normals ``(2, P*M)`` and offsets ``(P*M,)``, edges per polygon, boxes ``(P, 4)``,
        vertices ``(P, M, 2)`` and coefficients, the discs ``(C, 3)`` and theirs."""
        return (self._n, self._c, self._m, self._box, self._verts, self._mu_poly, self._circ, self._mu_circ)

    def transmission_pairs(self, detectors: np.ndarray, sources: np.ndarray) -> np.ndarray:
        """``(n, N)`` transmission ``exp(-sum_k mu_k L_k)`` from every source ``(N, 2)`` [m] to every
        detector ``(n, 2)`` [m] (:meth:`optical_depth_pairs`)."""
        return np.exp(-self.optical_depth_pairs(detectors, sources))
