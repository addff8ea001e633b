r"""Radiation: point sources, Poisson detectors and dose rates.

The live estimate of a source from the robots' counts is :mod:`formplan.sensing.estimator`'s.

The count model
---------------
A point source of strength ``S`` [Bq, photons/s] at ``s`` seen by a detector at ``p`` gives the
expected count rate (DESIGN.md, "Radiation")

.. math::  \lambda(p) = \sum_k \frac{S_k \eta}{4 \pi d_k^2} e^{-\mu d_k} + B, \qquad
           d_k = \max(\lVert p - s_k \rVert, r_d)

with ``eta`` the detector efficiency [m², effective area times intrinsic efficiency], ``mu`` the air
attenuation [1/m] (0.0100 for the 662 keV line of Cs-137), ``B`` the background [counts/s] and
``r_d`` the detector's own radius: a detector never sits closer to a source than its own size.
Counts in a step of ``dt`` are Poisson with mean ``lambda dt``, drawn from a seeded
:class:`numpy.random.Generator`. By default obstacles do not shield (the paper's field has no
shielding either); with a :class:`~formplan.sensing.Shielding` each source's term is multiplied by
its ray's transmission ``exp(-sum_k mu_k L_k)`` (:mod:`formplan.sensing.shielding`).

Dose-rate calibration (MR-10-J)
-------------------------------
The paper's robots carry an MR-10-J radiation module and display a dose rate. We convert linearly,
``H = k * n / dt`` [µSv/h] with ``k = dose_per_count`` [µSv/h per count/s]. The defaults
``eta = 1e-4 m²`` and ``k = 0.01 µSv/h per cps`` make the modelled dose rate ``k S eta / (4 pi d²)`` =
0.080 µSv/h per MBq at 1 m, the air-kerma rate constant of Cs-137 (about 0.08 µGy m² / (MBq h),
0.33 R m² / (Ci h)), so a 1 GBq leak reads ~80 µSv/h at 1 m, the order a Geiger module of the
MR-10-J class is built for. The module's datasheet is not in the reference; ``k`` is a scenario
parameter (``radiation.dose_per_count``). Readings above :attr:`DetectorSpec.max_dose_rate` (the
module's range) are out of range: :meth:`Detectors.read` flags them as saturated and
:func:`check_readings` rejects malformed readings with a :class:`RadiationError`.

Sources inside obstacles
------------------------
A source may sit inside an obstacle (DESIGN.md puts the leak inside a small tank at the goal so no
detector sits on it) but at most ``max_depth`` = 1.5 m inside its surface; deeper (say at the centre
of a 10 m containment building) is rejected by :func:`check_sources`: without shielding the model
would see the source through metres of concrete as through air.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from formplan.errors import RadiationError, ScenarioError
from formplan.sensing.shielding import Shielding

if TYPE_CHECKING:  # annotations only: formplan.scenario pulls in pydantic, FCL and OMPL, a measured
    # import-time cost that importing formplan.sensing does not otherwise pay
    from formplan.scenario import RadiationSpec

_FOUR_PI = 4.0 * math.pi


#: Largest source strength [Bq] (a scenario's ``radiation.sources[k].strength`` too): far above any
#: real source, and far enough from the float range that the count model's products stay finite.
MAX_STRENGTH = 1.0e30


def _positive(name: str, v: float, allow_zero: bool = False) -> float:
    v = float(v)
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise RadiationError(f"{name}: must be {'>= 0' if allow_zero else 'positive'} and finite, got {v}")
    return v


@dataclass(frozen=True)
class PointSource:
    """A point source.

    Parameters
    ----------
    position:
        ``(2,)`` source position [m].
    strength:
        ``S`` [Bq] (photons per second), positive and at most :data:`MAX_STRENGTH`.
    """

    position: np.ndarray
    strength: float

    def __post_init__(self) -> None:
        p = np.asarray(self.position, float).reshape(-1)
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            raise RadiationError(f"source position: expected two finite numbers, got {self.position!r}")
        p.setflags(write=False)
        object.__setattr__(self, "position", p)
        s = _positive("source strength", self.strength)
        if s > MAX_STRENGTH:
            raise RadiationError(f"source strength: must be at most {MAX_STRENGTH:g} Bq, got {s:g}")
        object.__setattr__(self, "strength", s)


@dataclass(frozen=True)
class RadiationField:
    """Point sources in air seen by detectors of one kind: the expected count rate model.

    Parameters
    ----------
    sources:
        The point sources (may be empty: background only).
    efficiency:
        ``eta`` [m²], detector effective area times intrinsic efficiency.
    attenuation:
        ``mu`` [1/m], air attenuation (0.0100 for 662 keV).
    background:
        ``B`` [counts/s] added to every detector.
    detector_radius:
        ``r_d`` [m]; the smallest distance the model uses.
    shielding:
        Obstacles' attenuation along each source-to-detector ray (:class:`~formplan.sensing.Shielding`);
        None (the default): obstacles do not shield.
    """

    sources: tuple[PointSource, ...] = ()
    efficiency: float = 1.0e-4
    attenuation: float = 0.0100
    background: float = 0.5
    detector_radius: float = 0.1
    shielding: Shielding | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "sources", tuple(self.sources))
        object.__setattr__(self, "efficiency", _positive("efficiency", self.efficiency))
        object.__setattr__(self, "attenuation", _positive("attenuation", self.attenuation, allow_zero=True))
        object.__setattr__(self, "background", _positive("background", self.background, allow_zero=True))
        object.__setattr__(self, "detector_radius", _positive("detector_radius", self.detector_radius))

    @property
    def positions(self) -> np.ndarray:
        """``(k, 2)`` source positions [m]."""
        return np.array([s.position for s in self.sources]).reshape(-1, 2)

    @property
    def strengths(self) -> np.ndarray:
        """``(k,)`` source strengths [Bq]."""
        return np.array([s.strength for s in self.sources], float)

    def geometry(self, d: np.ndarray) -> np.ndarray:
        """Counts per second per becquerel at distance ``d`` [m]: ``eta exp(-mu d) / (4 pi d²)``, ``d >= r_d``."""
        d = np.maximum(d, self.detector_radius)
        return self.efficiency * np.exp(-self.attenuation * d) / (_FOUR_PI * d * d)

    def rate(self, points: np.ndarray) -> np.ndarray:
        """Expected count rate ``lambda`` [counts/s] at detector positions.

        Parameters
        ----------
        points:
            ``(..., 2)`` detector positions [m].

        Returns
        -------
        ``(...,)`` expected counts per second, background included.
        """
        p = np.asarray(points, float)
        out = np.full(p.shape[:-1], self.background)
        for s in self.sources:
            g = self.geometry(np.linalg.norm(p - s.position, axis=-1))
            if self.shielding is not None:
                g = g * self.shielding.transmission(s.position, p)
            out = out + s.strength * g
        return out


@dataclass(frozen=True)
class DetectorSpec:
    """How a count becomes a dose rate (the MR-10-J calibration, see the module docstring).

    Parameters
    ----------
    dose_per_count:
        ``k`` [µSv/h per count/s].
    max_dose_rate:
        Top of the detector's range [µSv/h]; higher readings are flagged saturated.
    """

    dose_per_count: float = 0.01
    max_dose_rate: float = 1.0e5

    def __post_init__(self) -> None:
        object.__setattr__(self, "dose_per_count", _positive("dose_per_count", self.dose_per_count))
        object.__setattr__(self, "max_dose_rate", _positive("max_dose_rate", self.max_dose_rate))

    def dose_rate(self, counts: np.ndarray, dt: float) -> np.ndarray:
        """Dose rate [µSv/h] from counts in a window of ``dt`` [s]."""
        return self.dose_per_count * np.asarray(counts, float) / dt


@dataclass(frozen=True)
class Reading:
    """One step's readings of ``n`` detectors.

    Attributes
    ----------
    counts:
        ``(n,)`` Poisson counts in the step.
    dose_rate:
        ``(n,)`` dose rate [µSv/h] (clipped at the range's top).
    saturated:
        ``(n,)`` True where the true reading was above the range.
    valid:
        ``(n,)`` which readings exist (None: all of them; a faulty detector's missing reading has
        count 0 and dose rate NaN).
    """

    counts: np.ndarray
    dose_rate: np.ndarray
    saturated: np.ndarray
    valid: np.ndarray | None = None


class Detectors:
    """The robots' detectors: Poisson counts from the field with one seeded generator.

    Parameters
    ----------
    field:
        The radiation field.
    spec:
        Dose calibration and range.
    seed:
        Seed of the :class:`numpy.random.Generator` (PCG64).
    """

    def __init__(self, field: RadiationField, spec: DetectorSpec | None = None, seed: int | None = 0) -> None:
        self.field = field
        self.spec = spec or DetectorSpec()
        self.rng = np.random.default_rng(seed)

    def read(self, positions: np.ndarray, dt: float) -> Reading:
        """Draw one step's counts ``~ Poisson(lambda(p_i) dt)``.

        Parameters
        ----------
        positions:
            ``(n, 2)`` detector positions [m].
        dt:
            Counting time [s].
        """
        counts = self.rng.poisson(self.field.rate(positions) * dt)
        dose = self.spec.dose_rate(counts, dt)
        sat = dose > self.spec.max_dose_rate
        return Reading(counts, np.minimum(dose, self.spec.max_dose_rate), sat)


def check_readings(positions: np.ndarray, counts: np.ndarray,
                   exposure: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate detector data before it enters the estimator.

    Parameters
    ----------
    positions:
        ``(m, 2)`` finite positions [m].
    counts:
        ``(m,)`` non-negative integer counts.
    exposure:
        ``(m,)`` or scalar positive counting times [s].

    Returns
    -------
    The three arrays as float arrays of matching length.

    Raises
    ------
    RadiationError
        Naming the first bad reading.
    """
    p = np.asarray(positions, float).reshape(-1, 2)
    c = np.asarray(counts, float).reshape(-1)
    t = np.broadcast_to(np.asarray(exposure, float), c.shape).astype(float)
    if len(p) != len(c):
        raise RadiationError(f"readings: {len(p)} positions but {len(c)} counts")
    bad = ~np.isfinite(p).all(axis=1)
    if bad.any():
        raise RadiationError(f"reading {int(np.flatnonzero(bad)[0])}: non-finite detector position")
    bad = ~np.isfinite(c) | (c < 0) | (c != np.round(c))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise RadiationError(f"reading {i}: count {c[i]!r} out of range (expected a non-negative integer)")
    bad = ~np.isfinite(t) | (t <= 0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise RadiationError(f"reading {i}: counting time {t[i]!r} s must be positive")
    return p, c, t


def check_sources(field: RadiationField, world, names: list[str] | None = None, max_depth: float = 1.5,
                  path: str = "radiation.sources") -> None:
    """Reject sources the count model cannot describe.

    The rule (the scenario key ``radiation.max_source_depth``, see ``docs/scenarios.md``): a source may
    sit *inside* an obstacle -- DESIGN.md puts the leak inside a small tank at the goal, so no detector
    sits on it -- but only within ``max_depth`` [m] of that obstacle's surface. Without shielding
    (the default), a source buried deep in a building (say at the centre of the 10 m reactor
    containment) would be seen through metres of concrete as through air: that scenario is an error,
    not a measurement. The rule holds with shielding too.

    Parameters
    ----------
    field:
        The radiation field whose sources are checked.
    world:
        The :class:`~formplan.geometry.World` whose obstacles may hold a source.
    names:
        Obstacle names for the message, in the world's order (default: ``obstacles[i]``).
    max_depth:
        Deepest a source may sit inside an obstacle [m].
    path:
        Key path of the sources in the scenario, for the message.

    Raises
    ------
    ScenarioError
        With the source's key path, the obstacle's name and the depth.
    """
    if not field.sources:
        return
    pos = field.positions
    if world.obstacles:
        near = world.nearest(pos)
        for k in range(len(pos)):
            depth = -float(near.distance[k])
            if depth > max_depth:
                name = (names or [])[int(near.obstacle[k])] if names else f"obstacles[{int(near.obstacle[k])}]"
                raise ScenarioError(
                    f"source at {pos[k].tolist()} is {depth:.2f} m inside obstacle '{name}'; a source may sit at most "
                    f"{max_depth:g} m inside an obstacle (a leaking tank; radiation.max_source_depth)",
                    f"{path}[{k}].position")


def field_from_spec(spec: RadiationSpec, world, names: list[str] | None = None) -> tuple[RadiationField, DetectorSpec]:
    """The field and detector calibration of a scenario's ``radiation`` section, its sources checked.

    Obstacles shield only when the section has ``shielding`` (:class:`~formplan.sensing.Shielding`).

    Parameters
    ----------
    spec:
        The ``radiation`` section.
    world:
        The map the sources are checked against (:func:`check_sources`).
    names:
        The obstacles' names, for the error message.
    """
    shielding = None
    if spec.shielding is not None:
        try:
            shielding = Shielding(world, dict(spec.shielding.obstacles), spec.shielding.default)
        except RadiationError as exc:
            raise ScenarioError(str(exc), "radiation.shielding.obstacles") from None
    fld = RadiationField(tuple(PointSource(s.position, s.strength) for s in spec.sources), spec.efficiency,
                         spec.attenuation, spec.background, spec.detector_radius, shielding)
    check_sources(fld, world, names, max_depth=spec.max_source_depth)
    return fld, DetectorSpec(spec.dose_per_count, spec.max_dose_rate)
