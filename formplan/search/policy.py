r"""Where to go next: formation poses scored by expected information per second, and the lawnmower.

The formation is the instrument: at pose ``(x, y, heading, scale)`` its robots read the field at the
known points ``A r_i + b``, so turning or shrinking it changes the sampling pattern. Each candidate is
a reachable centre of the :class:`~formplan.search.SearchArea` at two headings (the current one and
a quarter turn from it) and the search scale.

The information proxy
---------------------
The expected information gain of a reading is the mutual information between the source's
parameters and the counts. For ``n`` robots counting ``T`` seconds at a candidate pose it is
approximated with ``M`` equally weighted particles drawn from the posterior, robot ``i``'s expected
count under particle ``j`` being ``lambda_ij``, in two parts:

- *Detection.* ``q`` is the fraction of particles under which some robot would see a count
  ``DETECTION_SIGMAS`` standard deviations above the particle's background ``B_j T``. Whether the
  formation detects the source is a binary outcome of entropy ``H(q) = -q log q - (1 - q) log(1 - q)``:
  the information a search gains where it can rule a region in or out, at most ``log 2``, and small
  where few particles are (the mass decides, not how loud those few would be).
- *Localisation, given a detection.* Each robot as a Gaussian channel, the spread of
  ``lambda_ij`` over the particles the signal and Poisson noise of variance ``E_j[lambda_ij]``:
  ``C = sum_i 1/2 log(1 + Var_j[lambda_ij] / E_j[lambda_ij])`` (the channel-capacity bound; the robots'
  readings are treated as independent, which overcounts for robots close together), weighted by ``q``.

.. math::  I \approx H(q) + q\, C

It is cheap, one ``(robots x candidates) x M`` array of expected counts, shielding included, and it is
zero where the particles agree on the reading. A candidate's score is ``I / (t_drive + T)``: information per second,
``t_drive`` the geodesic driving time at the reference speed. Candidates whose predicted dose (the
posterior-mean dose rate of the most exposed robot over ``t_drive + T``) exceeds half the dose a robot
has left are dropped.

The lawnmower
-------------
:func:`lawnmower_waypoints`: horizontal lanes ``spacing`` apart over the region's bounding box, each
from its westmost to its eastmost reachable centre, driven in alternating directions (boustrophedon).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formplan.search.area import SearchArea

#: Counting time [s] a candidate's information is predicted for (the readings near the target).
GAIN_TIME = 10.0
#: Posterior samples a candidate's information is predicted with.
GAIN_PARTICLES = 300
#: A count this many standard deviations (Poisson, of the background) above the background is a detection.
DETECTION_SIGMAS = 3.0
#: A new target replaces the previous one, not reached yet, only when it scores this many times higher.
HYSTERESIS = 1.5


def wrap(angle: np.ndarray | float) -> np.ndarray | float:
    """Angle(s) wrapped into ``[-pi, pi)`` [rad]."""
    return (np.asarray(angle, float) + math.pi) % (2 * math.pi) - math.pi


def information_gain(posterior, positions: np.ndarray, count_time: float, samples: np.ndarray) -> np.ndarray:
    """``(C,)`` the information proxy (module docstring) [nats] of ``C`` candidate poses.

    Parameters
    ----------
    posterior:
        A :class:`~formplan.sensing.SourcePosterior` (its count model).
    positions:
        ``(C, n, 2)`` the robots' positions at each candidate [m].
    count_time:
        Counting time ``T`` [s].
    samples:
        ``(M, 4)`` equally weighted posterior samples (:meth:`~formplan.sensing.SourcePosterior.draw`).
    """
    p = np.asarray(positions, float)
    c, n = p.shape[:2]
    lam = posterior.expected_counts(p.reshape(-1, 2), count_time, particles=samples)   # (C n, M)
    mean = lam.mean(axis=1)
    var = lam.var(axis=1)
    channel = (0.5 * np.log1p(var / np.maximum(mean, 1e-12))).reshape(c, n).sum(axis=1)
    bg = samples[:, 3] * count_time                                                       # (M,)
    excess = (lam.reshape(c, n, -1) - bg).max(axis=1)                                     # (C, M)
    detect = np.mean(excess > DETECTION_SIGMAS * np.sqrt(bg + 1.0), axis=1)               # (C,)
    q = np.clip(detect, 1e-12, 1 - 1e-12)
    entropy = -(q * np.log(q) + (1 - q) * np.log1p(-q))
    return np.where((detect > 0) & (detect < 1), entropy, 0.0) + detect * channel


@dataclass
class Candidates:
    """Scored candidate poses of one decision.

    Attributes
    ----------
    poses:
        ``(C, d)`` valid formation poses.
    drive:
        ``(C,)`` driving distance [m].
    gain:
        ``(C,)`` information proxy [nats].
    score:
        ``(C,)`` information per second (-inf where dropped).
    kept:
        Row of the previous target, when it was scored again.
    """

    poses: np.ndarray
    drive: np.ndarray
    gain: np.ndarray
    score: np.ndarray
    kept: int | None = None


def fit_scale(checker, poses: np.ndarray, scales: np.ndarray, clearance: float = 0.0) -> np.ndarray:
    """``(C,)`` the largest of ``scales`` (tried in the order given, largest first) at which each pose
    ``(C, d)`` is valid with every robot at least ``clearance`` [m] from the obstacles and the map's
    edge, NaN where none is; the poses' scale entries are ignored."""
    poses = np.asarray(poses, float)
    out = np.full(len(poses), np.nan)
    todo = np.arange(len(poses))
    for s in scales:
        if not len(todo):
            break
        trial = poses[todo].copy()
        trial[:, 3:] = s
        ok = np.asarray(checker.is_valid_batch(trial), bool)
        if clearance > 0 and ok.any():
            (x0, x1), (y0, y1) = checker.world.bounds
            p = checker.positions_batch(trial[ok])
            edge = np.min(np.minimum.reduce([p[..., 0] - x0, x1 - p[..., 0], p[..., 1] - y0, y1 - p[..., 1]]),
                          axis=1) - checker.radius
            clr = np.asarray(checker.clearance_batch(trial[ok], cutoff=clearance), float)
            ok[ok] = np.minimum(clr, edge) >= clearance
        out[todo[ok]] = s
        todo = todo[~ok]
    return out


class InformationPolicy:
    """Next target by expected information per second (module docstring).

    Parameters
    ----------
    area:
        Where targets may lie.
    checker:
        The formation's footprint checker (its ``positions_batch`` places the robots).
    scales:
        Scales to try, largest first (the search scale down to the smallest allowed).
    heading_range:
        ``(low, high)`` headings allowed [rad].
    speed:
        Reference speed of the formation's centre [m/s].
    candidates:
        Number of candidate centres per decision.
    dose_per_count:
        [µSv/h per count/s], for the dose prediction.
    rng:
        Generator of the candidate draw.
    anisotropic:
        Poses carry ``scale_y``.
    clearance:
        Distance [m] every robot keeps from obstacles and the map's edge at a target.
    """

    name = "information"

    def __init__(self, area: SearchArea, checker, scales: np.ndarray,
                 heading_range: tuple[float, float], speed: float, candidates: int, dose_per_count: float,
                 rng: np.random.Generator, anisotropic: bool = False, clearance: float = 0.0) -> None:
        self.area = area
        self.clearance = float(clearance)
        self.checker = checker
        self.scales = np.asarray(scales, float)
        self.heading_range = heading_range
        self.speed = float(speed)
        self.k = int(candidates)
        self.dose_per_count = float(dose_per_count)
        self.rng = rng
        self.dim = 5 if anisotropic else 4
        self.rejected: set[int] = set()
        self.current: np.ndarray | None = None

    def candidates(self, posterior, pose: np.ndarray, dose_left: float, keep: np.ndarray | None = None) -> Candidates:
        """The scored candidates from ``pose`` with ``dose_left`` [µSv] (the least any robot has left);
        ``keep``, a pose not reached yet, is scored among them (:attr:`Candidates.kept` its row)."""
        area = self.area
        drive = area.distances_from(pose[:2])
        reach = np.flatnonzero(np.isfinite(drive) & (drive > 0.5 * area.spacing))
        reach = reach[~np.isin(reach, np.fromiter(self.rejected, np.int64, len(self.rejected)))]
        if not len(reach):
            return Candidates(np.zeros((0, self.dim)), np.zeros(0), np.zeros(0), np.zeros(0))
        half = self.k - self.k // 2
        pick = self.rng.choice(reach, size=min(half, len(reach)), replace=False)
        # the other half near where the posterior puts the source
        near = area.nearest(posterior.draw(self.k - len(pick))[:, :2])
        near = near[np.isfinite(drive[near]) & (drive[near] > 0.5 * area.spacing)]
        idx = np.unique(np.r_[pick, near]).astype(np.int64)
        lo, hi = self.heading_range
        heads = np.array([pose[2], wrap(pose[2] + math.pi / 2)])
        heads = np.clip(heads, lo, hi)
        c = area.centres[idx]
        poses = np.zeros((2 * len(idx), self.dim))
        poses[:, :2] = np.repeat(c, 2, axis=0)
        poses[:, 2] = np.tile(heads, len(idx))
        s = fit_scale(self.checker, poses, self.scales, self.clearance)
        ok = np.isfinite(s)
        poses, dist = poses[ok], np.repeat(drive[idx], 2)[ok]
        poses[:, 3:] = s[ok, None]
        kept = None
        if keep is not None:
            d_keep = float(drive[int(area.nearest(keep[:2])[0])])
            if np.isfinite(d_keep) and d_keep > area.spacing:
                poses, dist, kept = np.r_[poses, keep[None]], np.r_[dist, d_keep], len(poses)
        if not len(poses):
            return Candidates(poses, dist, np.zeros(0), np.zeros(0))
        robots = self.checker.positions_batch(poses)
        samples = posterior.draw(GAIN_PARTICLES)
        gain = information_gain(posterior, robots, GAIN_TIME, samples)
        t = dist / self.speed + GAIN_TIME
        score = gain / t
        rate = posterior.expected_counts(robots.reshape(-1, 2), 1.0, particles=samples).mean(axis=1)
        dose = rate.reshape(len(poses), -1).max(axis=1) * self.dose_per_count * t / 3600.0
        score[dose > 0.5 * dose_left] = -np.inf
        return Candidates(poses, dist, gain, score, kept)

    def next_target(self, posterior, pose: np.ndarray, dose_left: float) -> np.ndarray | None:
        """The best candidate pose, or None when no candidate is reachable and within the dose budget.

        The target of the previous decision, when not reached yet, is scored again with the others and
        kept unless the best new one scores :data:`HYSTERESIS` times higher: a search that re-decides
        every ``replan_interval`` does not zig-zag between far targets of similar worth.
        """
        cands = self.candidates(posterior, pose, dose_left, keep=self.current)
        if not len(cands.score) or not np.isfinite(cands.score).any():
            self.current = None
            return None
        best = int(np.argmax(cands.score))
        if self.current is not None and cands.kept is not None and np.isfinite(cands.score[cands.kept]) \
                and cands.score[best] < HYSTERESIS * cands.score[cands.kept]:
            best = cands.kept
        self.current = cands.poses[best].copy()
        return self.current

    def reject(self, target: np.ndarray) -> None:
        """Never offer the centre of ``target`` again (the planner found no way there)."""
        self.rejected.add(int(self.area.nearest(target[:2])[0]))
        self.current = None


def lawnmower_waypoints(area: SearchArea, spacing: float, start: np.ndarray) -> np.ndarray:
    """``(K, 2)`` the sweep's lane ends (module docstring), from the lane nearest ``start``'s side.

    Parameters
    ----------
    area:
        The reachable centres.
    spacing:
        Distance between lanes [m].
    start:
        ``(2,)`` where the formation starts [m]: the sweep begins at the end of the region nearest it.
    """
    c = area.centres
    y0, y1 = float(c[:, 1].min()), float(c[:, 1].max())
    n = max(1, int(math.floor((y1 - y0) / spacing)) + 1)
    lanes = y0 + (y1 - y0 - (n - 1) * spacing) / 2 + spacing * np.arange(n)
    if abs(lanes[-1] - start[1]) < abs(lanes[0] - start[1]):
        lanes = lanes[::-1]
    west_first = abs(float(c[:, 0].min()) - start[0]) <= abs(float(c[:, 0].max()) - start[0])
    out = []
    for y in lanes:
        row = c[np.abs(c[:, 1] - y) <= area.spacing / 2 + 1e-9]
        if not len(row):
            continue
        a, b = row[np.argmin(row[:, 0])], row[np.argmax(row[:, 0])]
        out.extend([a, b] if west_first else [b, a])
        west_first = not west_first
    return np.array(out, float).reshape(-1, 2)


class LawnmowerPolicy:
    """The baseline: the lane ends of :func:`lawnmower_waypoints` in order, whatever the posterior says.

    A lane end where the formation does not fit (at any of the scales, heading along the lane or
    across it, with ``clearance``) moves inward along the lane in steps of a metre, at most 20 m.

    Parameters
    ----------
    waypoints:
        ``(K, 2)`` lane ends [m].
    checker, scales, heading_range, anisotropic, clearance:
        As :class:`InformationPolicy`'s.
    """

    name = "lawnmower"

    def __init__(self, waypoints: np.ndarray, checker, scales: np.ndarray, heading_range: tuple[float, float],
                 anisotropic: bool = False, clearance: float = 0.0) -> None:
        self.waypoints = np.asarray(waypoints, float)
        self.checker = checker
        self.scales = np.asarray(scales, float)
        self.heading_range = heading_range
        self.dim = 5 if anisotropic else 4
        self.clearance = float(clearance)
        self.k = 0

    def next_target(self, posterior, pose: np.ndarray, dose_left: float) -> np.ndarray | None:
        """The next lane end at which the formation fits, or None when the sweep is done."""
        while self.k < len(self.waypoints):
            w = self.waypoints[self.k]
            other = self.waypoints[self.k ^ 1] if (self.k ^ 1) < len(self.waypoints) else pose[:2]
            self.k += 1
            u = other - w
            length = float(np.hypot(*u))
            u = u / length if length > 1e-9 else np.zeros(2)
            along = math.atan2(u[1], u[0]) if length > 1e-9 else float(pose[2])
            steps = np.arange(0.0, min(20.0, length) + 1e-9, 1.0)
            heads = wrap(np.array([along, along + math.pi / 2, along + math.pi, along - math.pi / 2]))
            q = np.zeros((len(steps) * len(heads), self.dim))
            q[:, :2] = w + np.repeat(steps, len(heads))[:, None] * u
            q[:, 2] = np.clip(np.tile(heads, len(steps)), *self.heading_range)
            s = fit_scale(self.checker, q, self.scales, self.clearance)
            ok = np.flatnonzero(np.isfinite(s))
            if len(ok):
                best = q[ok[0]]
                best[3:] = s[ok[0]]
                return best
        return None

    def reject(self, target: np.ndarray) -> None:
        """The sweep moves on to the next lane end (nothing to remember)."""


class DosePenalty:
    """The planner's view of the dose: the centre's cost grows where the posterior predicts a high dose rate.

    The posterior-mean dose rate ``r(x)`` [µSv/h] is predicted once per leg on a grid of ``spacing``
    over the map, from equally weighted posterior samples (shielding included), and interpolated
    bilinearly. The penalty is ``r(x) D / (3600 v B)``: the fraction of the dose ``B`` [µSv] a robot has
    left that driving the map's diagonal ``D`` at speed ``v`` through that dose rate would use. It is 1
    (the motion costs twice its length) where that crossing would use the whole budget.

    Parameters
    ----------
    posterior:
        The :class:`~formplan.sensing.SourcePosterior`.
    bounds:
        ``(2, 2)`` the map's bounds [m].
    dose_per_count:
        [µSv/h per count/s].
    speed:
        Reference speed of the centre [m/s].
    dose_left:
        The least dose any robot has left [µSv], positive.
    samples:
        ``(M, 4)`` posterior samples.
    spacing:
        Grid step [m].
    """

    def __init__(self, posterior, bounds: np.ndarray, dose_per_count: float, speed: float, dose_left: float,
                 samples: np.ndarray, spacing: float = 2.0) -> None:
        (x0, x1), (y0, y1) = np.asarray(bounds, float)
        self.xs = np.linspace(x0, x1, max(2, int(math.ceil((x1 - x0) / spacing)) + 1))
        self.ys = np.linspace(y0, y1, max(2, int(math.ceil((y1 - y0) / spacing)) + 1))
        gx, gy = np.meshgrid(self.xs, self.ys)
        pts = np.c_[gx.ravel(), gy.ravel()]
        rate = posterior.expected_counts(pts, 1.0, particles=samples).mean(axis=1) * dose_per_count
        diag = math.hypot(x1 - x0, y1 - y0)
        #: ``(ny, nx)`` the penalty at the grid's nodes [-].
        self.grid = (rate * diag / (3600.0 * speed * max(dose_left, 1e-12))).reshape(gy.shape)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """``(k,)`` the penalty at ``points`` ``(k, 2)`` [-] (bilinear; the edge values outside the grid)."""
        p = np.atleast_2d(np.asarray(points, float))
        fx = np.clip((p[:, 0] - self.xs[0]) / (self.xs[1] - self.xs[0]), 0, len(self.xs) - 1 - 1e-9)
        fy = np.clip((p[:, 1] - self.ys[0]) / (self.ys[1] - self.ys[0]), 0, len(self.ys) - 1 - 1e-9)
        j, i = fx.astype(np.int64), fy.astype(np.int64)
        u, v = fx - j, fy - i
        g = self.grid
        return ((1 - v) * ((1 - u) * g[i, j] + u * g[i, j + 1]) + v * ((1 - u) * g[i + 1, j] + u * g[i + 1, j + 1]))
