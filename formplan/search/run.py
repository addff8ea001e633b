"""A search mission end to end: decide a target, plan the way there, drive it while reading, repeat.

:func:`run_search` is what ``formplan run`` calls when ``mission.mode`` is ``search``. Each leg::

    target = policy.next_target(posterior, pose, dose_left)   # information per second, or the sweep
    path = plan(leg)                                          # the corridor planner, map built once
    reference = time_reference(path)                          # speed limits in turns and scaling
    every sensing_interval:                                   # the robots at their reference targets
        reading = detectors.read(p, dt); posterior.update(p, counts)
        stop the leg when the stopping rule holds or replan_interval has passed

When the ``level`` credible disc's radius is at most ``stop_radius`` the source counts as located and
the formation drives to surround the estimate, every robot at least ``standoff`` from it.

**What the search simulates.** The robots are placed on their timed reference (eq. 4 with the
reference's pose): the search decides, plans and times every leg, and the detectors read at the
reference's positions. The closed loop's tracking (MPC leaders, distributed followers, kinematics)
is what ``mode: formation`` simulates; it is not re-run per leg here. Every leg's path is verified
contact-free by the planner with the footprint checker, and the positions read are on it. Mid-leg
stops happen at a sample of the verified path. Robot losses are not modelled in a search (the loader
refuses ``faults.robot_loss``); detector noise and dropout are (lost readings are skipped).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from formplan.control import time_reference
from formplan.errors import ScenarioError
from formplan.faults import DetectorFaults, FaultyDetectors
from formplan.planning import centre_map
from formplan.planning import plan as plan_scenario
from formplan.planning.cspace import separation_scale
from formplan.search.area import SearchArea
from formplan.search.policy import (GAIN_PARTICLES, DosePenalty, InformationPolicy, LawnmowerPolicy,
                                    lawnmower_waypoints, wrap)
from formplan.sensing import Detectors, PosteriorSettings, SourcePosterior, field_from_spec

#: Seconds between two snapshots of the posterior kept for the figures (the last is kept too).
SNAPSHOT_EVERY = 30.0
#: Particles kept per snapshot.
SNAPSHOT_PARTICLES = 1000
#: The posterior's smallest jitter, per coordinate, as a fraction of the stopping radius (position), in
#: log-strength, and of the background's upper bound: a cloud that collapsed too early can still move.
JITTER_FLOOR = 0.05
#: Readings (of every robot) whose fit is checked before the stopping rule is accepted.
FIT_WINDOW = 30
#: The heaviest particles whose fit to the recent readings is tried (the best of them counts).
FIT_PARTICLES = 200
#: Twice the log-likelihood ratio of "a source" (the best heaviest particle) against "background only",
#: over every reading, below which the stopping rule waits: a cloud collapsed onto a background fluke
#: is no localisation (about 5 sigma for the source's three extra parameters).
MIN_EVIDENCE = 30.0
#: Readings before the evidence is computed again when it fell short (it reads every reading so far).
EVIDENCE_EVERY = 10
#: Simulated replicates of every reading, and the standard deviations of their deviances, of the fit
#: over every reading (:meth:`_Search.evidence`).
FIT_REPLICATES = 40
FIT_SIGMAS = 4.0
#: ... plus this share of the evidence: near a strong source a particle a few centimetres off has a
#: deviance thousands above the bootstrap's yet explains 99 % of the signal; an estimate that misses the
#: source's readings has an excess as large as its evidence. (Measured: 0.7 % and less on a located
#: source behind a wall; 100 % and more on clouds that never explained a tank's counts.)
FIT_SHARE = 0.05
#: Refocusings of the posterior (redrawn around itself and the hot spots) in a search; the stopping
#: rule's misfits get them before a rebuild.
MAX_REFOCUS = 4
#: Rebuilds of the posterior before a misfit ends the search (the readings do not fit one source).
MAX_REBUILDS = 3
#: Readings per batch when the posterior is rebuilt from the prior.
REBUILD_BATCH = 20
#: Consecutive targets the planner may fail to reach before the search gives up.
MAX_FAILED_LEGS = 5


@dataclass
class Leg:
    """One planned leg: ``target`` pose, the planner's ``status``, the driven ``length`` [m], its
    ``start_s`` / ``end_s`` times [s], and ``purpose`` (``search`` or ``surround``)."""

    target: np.ndarray
    status: str
    length: float = 0.0
    start_s: float = 0.0
    end_s: float = 0.0
    purpose: str = "search"
    plan_s: float = 0.0


@dataclass
class SearchResult:
    """What a search produced.

    Attributes
    ----------
    scenario:
        The scenario.
    strategy:
        ``information`` or ``lawnmower``.
    t:
        ``(T,)`` the readings' mid-times [s].
    positions:
        ``(T, n, 2)`` where the robots read [m].
    counts:
        ``(T, n)`` counts (NaN: lost to a fault).
    dose:
        ``(T, n)`` cumulative dose per robot [µSv] after each reading.
    radius:
        ``(T,)`` the credible disc's radius after each reading [m].
    mean:
        ``(T, 2)`` the posterior mean position after each reading [m].
    centre_path:
        ``(K, 2)`` the formation centre's driven path [m].
    legs:
        The legs, in order.
    snapshots:
        ``[(t, particles (k, 4), weights (k,), region)]`` for the figures.
    time_to_localise:
        First time the stopping rule held [s], or None.
    estimate:
        The final ``{"x", "y", "strength", "background", "radius_m", "level", "axes_m", "angle_rad",
        "error_m", "inside_region"}`` (``error_m`` against the nearest true source).
    failure:
        None, or why the search did not locate the source.
    min_clearance:
        Smallest robot-obstacle clearance on the driven legs [m] (footprint checker).
    timings:
        Wall seconds: ``map``, ``plan``, ``estimate``, ``decide``, ``total``.
    """

    scenario: Any
    strategy: str
    t: np.ndarray
    positions: np.ndarray
    counts: np.ndarray
    dose: np.ndarray
    radius: np.ndarray
    mean: np.ndarray
    centre_path: np.ndarray
    legs: list[Leg]
    snapshots: list[tuple[float, np.ndarray, np.ndarray, Any]]
    time_to_localise: float | None
    estimate: dict[str, Any]
    failure: str | None
    min_clearance: float
    dose_budget: float
    sources: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def localised(self) -> bool:
        """The stopping rule held at some time."""
        return self.time_to_localise is not None

    @property
    def duration(self) -> float:
        """Driving time [s]."""
        return float(self.legs[-1].end_s) if self.legs else 0.0

    @property
    def distance(self) -> float:
        """Distance the formation's centre drove [m]."""
        p = self.centre_path
        return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))) if len(p) > 1 else 0.0


def _leg_scenario(scenario, start: np.ndarray, goal: np.ndarray):
    """The scenario of one leg: formation mode from ``start`` to ``goal`` (poses), checker shared."""
    def pose_spec(spec, q):
        upd = {"position": (float(q[0]), float(q[1])), "heading": float(q[2]), "scale": float(q[3])}
        if len(q) == 5:
            upd["scale_y"] = float(q[4])
        return spec.model_copy(update=upd)
    m = scenario.mission
    mission = m.model_copy(update={"mode": "formation", "start": pose_spec(m.start, start),
                                   "goal": pose_spec(m.start, goal)})
    leg = dataclasses.replace(scenario, spec=scenario.spec.model_copy(update={"mission": mission}))
    leg.__dict__["checker"] = scenario.checker
    return leg


def surround_pose(checker, estimate: np.ndarray, pose: np.ndarray, scales: np.ndarray, standoff: float,
                  heading_range: tuple[float, float]) -> np.ndarray | None:
    """The valid pose nearest ``estimate`` ``(2,)`` with every robot at least ``standoff`` [m] from it:
    centred on it if the formation fits there, else on rings of 1 m steps out to 15 m (16 directions);
    heading ``pose``'s, the largest fitting scale. None when no such pose exists."""
    lo, hi = heading_range
    h = float(np.clip(pose[2], lo, hi))
    rings = [np.zeros((1, 2))] + [r * np.c_[np.cos(a), np.sin(a)]
                                  for r in range(1, 16) for a in [np.linspace(0, 2 * np.pi, 16, endpoint=False)]]
    for off in rings:
        q = np.zeros((len(off), len(pose)))
        q[:, :2] = estimate + off
        q[:, 2] = h
        for s in scales:
            q[:, 3:] = s
            ok = np.asarray(checker.is_valid_batch(q), bool)
            far = np.min(np.linalg.norm(checker.positions_batch(q) - estimate, axis=2), axis=1) >= standoff
            good = np.flatnonzero(ok & far)
            if len(good):
                return q[good[0]].copy()
    return None


def run_search(scenario, seed: int | None = None, strategy: str | None = None,
               progress: Callable[[str, float, float | None], None] | None = None,
               plan_kwargs: dict[str, Any] | None = None) -> SearchResult:
    """Search for the scenario's source (module docstring).

    Parameters
    ----------
    scenario:
        A loaded scenario with ``mission.mode: search``; its ``search`` section gives the settings, its
        ``radiation`` section the true field the detectors read (the search does not know it).
    seed:
        Seed of the detectors and the planner (default: the planner's); the posterior and the
        candidates use ``search.seed``.
    strategy:
        Override ``search.strategy`` (``information`` or ``lawnmower``).
    progress:
        ``progress(stage, value, total)``: ``search`` with the driven time and the time budget [s].
    plan_kwargs:
        Extra arguments of :func:`formplan.planning.plan` for every leg.
    """
    if scenario.mission.mode != "search":
        raise ScenarioError("run_search needs mission.mode: search", "mission.mode")
    strategy = strategy or scenario.search.strategy
    if strategy not in ("information", "lawnmower"):
        raise ScenarioError(f"unknown strategy {strategy!r}; expected information or lawnmower", "search.strategy")
    return _Search(scenario, strategy, scenario.planner.seed if seed is None else int(seed),
                   progress or (lambda stage, value=0.0, total=None: None), plan_kwargs or {}).run()


def _deviance(c: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Poisson deviance ``2 sum(c log(c / lam) - (c - lam))`` of counts ``c`` ``(m, k)`` under rates ``lam``
    ``(m, k)`` (broadcast), summed over the rows: ``(k,)``."""
    return 2.0 * np.sum(np.where(c > 0, c * np.log(np.maximum(c, 1e-300) / lam), 0.0) - (c - lam), axis=0)


class _Search:
    """The state of one search: the stages of :func:`run_search`, built once."""

    def __init__(self, scenario, strategy: str, seed: int, say, plan_kwargs: dict[str, Any]) -> None:
        t_total = time.perf_counter()
        self.scenario, self.strategy, self.seed, self.say, self.plan_kwargs = scenario, strategy, seed, say, plan_kwargs
        self.timings = {"map": 0.0, "plan": 0.0, "estimate": 0.0, "decide": 0.0}
        s, m, f, control = scenario.search, scenario.mission, scenario.formation, scenario.control
        self.settings = s
        self.field, self.detector = field_from_spec(scenario.radiation, scenario.world, scenario.obstacle_names)
        self.checker = scenario.checker
        t0 = time.perf_counter()
        self.cmap = centre_map(_leg_scenario(scenario, scenario.pose("start"), scenario.pose("start")))
        self.area = SearchArea(self.cmap, None if s.region is None else np.asarray(s.region, float), spacing=1.0)
        self.timings["map"] = time.perf_counter() - t0
        # scales: the search scale down to the smallest the robots' spacing allows
        lo_s, hi_s = m.scale_range
        s_min = max(lo_s, separation_scale(f.r_centered, f.robot_radius, m.robot_margin))
        top = float(np.clip(s.scale, lo_s, hi_s))
        self.scales = np.unique(np.r_[np.linspace(top, s_min, 6), s_min])[::-1]
        heads = tuple(m.heading_range)
        if strategy == "information":
            self.policy = InformationPolicy(self.area, self.checker, self.scales, heads,
                                            control.reference_speed * control.v_max, s.candidates,
                                            self.detector.dose_per_count, np.random.default_rng(s.seed),
                                            m.anisotropic_scale, m.clearance)
        else:
            width = 2 * float(np.max(np.abs(f.r_centered[:, 1]))) * top + 2 * f.robot_radius
            spacing = s.lane_spacing or max(10.0, width + 2 * m.clearance)
            self.policy = LawnmowerPolicy(lawnmower_waypoints(self.area, spacing, scenario.pose("start")[:2]),
                                          self.checker, self.scales, heads, m.anisotropic_scale, m.clearance)
        bounds = np.array([self.area.polygon.min(axis=0), self.area.polygon.max(axis=0)]).T
        self.posterior = SourcePosterior(self.field, PosteriorSettings(
            bounds=bounds, strength_bounds=tuple(s.strength_bounds), background_bounds=tuple(s.background_bounds),
            n_particles=s.particles, seed=s.seed,
            min_jitter=(JITTER_FLOOR * s.stop_radius, JITTER_FLOOR * s.stop_radius, JITTER_FLOOR,
                        JITTER_FLOOR * s.background_bounds[1])))
        self.n = f.n
        self.detectors = Detectors(self.field, self.detector, seed=seed)
        faults = scenario.faults
        if faults.detectors:
            corrupt = DetectorFaults(faults.detector_noise, faults.detector_dropout, self.detector.dose_per_count,
                                     self.detector.max_dose_rate, faults.generators()[1])
            self.detectors = FaultyDetectors(self.detectors, corrupt, np.ones(self.n, bool))
        self.control = control.replace(hold_time=0.0)   # a leg starts moving at once
        self.records: dict[str, list] = {k: [] for k in "tpcdrmws"}
        self.restarts, self.next_check, self.refocused, self.next_watch = 0, 0, 0, FIT_WINDOW
        self.dose = np.zeros(self.n)
        self.snapshots: list[tuple[float, np.ndarray, np.ndarray, Any]] = []
        self.legs: list[Leg] = []
        self.pose = scenario.pose("start")
        self.centre_path = [self.pose[:2]]
        self.now, self.localised_at, self.failure = 0.0, None, None
        self.min_clear = float(self.checker.clearance(self.pose))
        self.region = self.posterior.credible_region(s.level)
        self.t_total = t_total

    # ------------------------------------------------------------------ the loop
    def run(self) -> SearchResult:
        s = self.settings
        self.snapshot(0.0)
        failed = 0
        while self.now < s.time_budget:
            t0 = time.perf_counter()
            purpose = "search" if self.localised_at is None else "surround"
            target = self.decide(purpose)
            self.timings["decide"] += time.perf_counter() - t0
            if target is None:
                break
            res = self.plan(target, purpose)
            if not res.solved or len(res.path) < 2:
                failed += 1
                self.policy.reject(target)
                if purpose == "surround" or failed >= MAX_FAILED_LEGS:
                    where = "surround the estimate" if purpose == "surround" else "the next targets"
                    self.failure = f"the planner found no way to {where} ({res.status})"
                    break
                continue
            failed = 0
            if not self.drive(res.path, purpose) or purpose == "surround":
                break
        else:
            self.failure = self.failure or f"time budget of {s.time_budget:g} s spent"
        self.snapshot(self.now)
        return self.result()

    def decide(self, purpose: str) -> np.ndarray | None:
        """The next target pose (None: the search ends, :attr:`failure` says why)."""
        s = self.settings
        if purpose == "surround":
            target = surround_pose(self.checker, self.region.center, self.pose, self.scales, s.standoff,
                                   tuple(self.scenario.mission.heading_range))
            if target is None:
                self.failure = "no pose surrounds the estimate at the standoff"
            return target
        target = self.policy.next_target(self.posterior, self.pose, s.dose_budget - float(self.dose.max()))
        if target is None:
            self.failure = ("the sweep is done" if self.strategy == "lawnmower" else
                            "no reachable target within the dose budget") + " and the source is not located"
        return target

    def plan(self, target: np.ndarray, purpose: str):
        """Plan the leg from the current pose to ``target`` with the scenario's planner (map reused); the
        corridor planner's centre cost includes the predicted dose (:class:`~formplan.search.policy.DosePenalty`)."""
        s = self.settings
        t0 = time.perf_counter()
        kw = {"stop_at_first": True, "centre": self.cmap, "seed": self.seed + len(self.legs)}
        kw.update(self.plan_kwargs)
        if kw.get("planner", self.scenario.planner.name) == "corridor":   # its centre cost takes the dose
            c = self.scenario.control
            kw["extra_cost"] = DosePenalty(self.posterior, self.scenario.bounds, self.detector.dose_per_count,
                                           c.reference_speed * c.v_max, s.dose_budget - float(self.dose.max()),
                                           self.posterior.draw(GAIN_PARTICLES))
        res = plan_scenario(_leg_scenario(self.scenario, self.pose, target), **kw)
        dt = time.perf_counter() - t0
        self.timings["plan"] += dt
        self.legs.append(Leg(np.asarray(target, float), res.status, start_s=self.now, end_s=self.now,
                             purpose=purpose, plan_s=dt))
        return res

    def drive(self, path: np.ndarray, purpose: str) -> bool:
        """Drive a planned leg, reading every ``sensing_interval``; False when the search must end."""
        s = self.settings
        ref = time_reference(path, self.scenario.formation, self.control)
        timed = ref.timed
        end = stop_at = ref.end_time
        t_leg, go_on = 0.0, True
        while t_leg < stop_at - 1e-9:
            w = min(s.sensing_interval, stop_at - t_leg)
            if not self.read(ref.targets(t_leg + 0.5 * w), self.now + t_leg + 0.5 * w, w):
                go_on = False
                break
            t_leg += w
            if self.now + t_leg >= s.time_budget:
                go_on = False
                break
            if stop_at < end:
                continue
            if self.localised_at is None and len(self.records["t"]) >= self.next_watch:
                self.watch()
            hit = self.localised_at is None and self.region.radius <= s.stop_radius and self.consistent()
            if self.failure is not None:
                go_on = False
                break
            if hit:
                self.localised_at = self.now + t_leg
            if hit or (purpose == "search" and self.strategy == "information" and t_leg >= s.replan_interval):
                j = int(np.searchsorted(timed.t, t_leg))   # stop at the next sample of the verified path
                if j < len(timed.t) - 1:
                    stop_at = float(timed.t[j])
        self.arrive(timed, path, t_leg)
        return go_on

    def read(self, p: np.ndarray, t_mid: float, w: float) -> bool:
        """One reading of every robot at ``p`` ``(n, 2)`` counting ``w`` [s]; False when a robot would
        exceed its dose budget (the reading is not taken)."""
        s, det = self.settings, self.detector
        step_dose = self.field.rate(p) * det.dose_per_count * w / 3600.0
        if float(np.max(self.dose + step_dose)) > s.dose_budget:
            self.failure = (f"robot {int(np.argmax(self.dose + step_dose))} would exceed its dose budget of "
                            f"{s.dose_budget:g} µSv")
            return False
        self.dose = self.dose + step_dose
        reading = self.detectors.read(p, w)
        valid = np.ones(self.n, bool) if reading.valid is None else np.asarray(reading.valid, bool)
        sat = np.asarray(reading.saturated, bool) & valid
        c = np.where(valid, np.asarray(reading.counts, float), np.nan)
        c[sat] = math.floor(det.max_dose_rate * w / det.dose_per_count)   # the range's top: censored
        t1 = time.perf_counter()
        self.posterior.update(p, c, w, valid=valid, saturated=sat)
        self.region = self.posterior.credible_region(s.level)
        self.timings["estimate"] += time.perf_counter() - t1
        for key, v in zip("tpcdrmws", (t_mid, p, c, self.dose.copy(), self.region.radius, self.region.center, w,
                                       sat)):
            self.records[key].append(v)
        if t_mid + 0.5 * w >= SNAPSHOT_EVERY * len(self.snapshots):
            self.snapshot(t_mid + 0.5 * w)
        self.say("search", t_mid + 0.5 * w, s.time_budget)
        return True

    def rows(self, last: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every robot's reading of the last ``last`` steps (default: all) as rows: positions ``(m, 2)``,
        counts ``(m,)`` (NaN where lost), counting times ``(m,)`` and saturation flags ``(m,)``."""
        rec = self.records
        k = len(rec["t"]) if last is None else min(last, len(rec["t"]))
        return (np.concatenate(rec["p"][-k:]), np.concatenate(rec["c"][-k:]),
                np.repeat(np.asarray(rec["w"][-k:], float), self.n), np.concatenate(rec["s"][-k:]))

    def heaviest(self) -> np.ndarray:
        """The :data:`FIT_PARTICLES` heaviest particles ``(k, 4)``."""
        post = self.posterior
        return post.particles[np.argsort(post.log_weights)[::-1][:FIT_PARTICLES]]

    def misfit(self) -> tuple[float, int]:
        """The smallest Poisson deviance of the last :data:`FIT_WINDOW` readings under the
        :data:`FIT_PARTICLES` heaviest particles, and its degrees of freedom (the readings counted)."""
        p, c, w, sat = self.rows(FIT_WINDOW)
        ok = np.isfinite(c) & ~sat
        lam = np.maximum(self.posterior.expected_counts(p[ok], 1.0, particles=self.heaviest()) * w[ok, None], 1e-300)
        return float(np.min(_deviance(c[ok, None], lam))), int(ok.sum())

    @staticmethod
    def _fits(dev: float, dof: int) -> bool:
        """A deviance within the chi-square bound ``dof + 4 sqrt(2 dof)``."""
        return dev <= dof + 4.0 * math.sqrt(2.0 * dof)

    def consistent(self) -> bool:
        """May the stopping rule hold? The :meth:`evidence` for a source must reach
        :data:`MIN_EVIDENCE`, the estimate must fit every reading so far (:meth:`evidence`) and the last
        :data:`FIT_WINDOW` (:meth:`misfit` within ``dof + 4 sqrt(2 dof)``). A misfit means the cloud
        collapsed onto a wrong place or too narrowly: it is :meth:`refocus`-ed (within the
        :data:`MAX_REFOCUS` budget), then rebuilt from the prior with every reading so far, the
        stopping rule waiting :data:`FIT_WINDOW` readings. After :data:`MAX_REBUILDS` rebuilds a misfit
        ends the search: the readings do not fit one source."""
        rec = self.records
        if len(rec["t"]) < self.next_check:
            return False   # the rebuilt posterior has not seen enough new readings yet
        evidence, fits_all = self.evidence()
        if evidence < MIN_EVIDENCE:
            self.next_check = len(rec["t"]) + EVIDENCE_EVERY
            return False   # no detection behind the estimate yet
        dev, dof = self.misfit()
        if fits_all and self._fits(dev, dof):
            return True
        if self.refocused < MAX_REFOCUS:
            self.refocus()
            self.next_check = len(rec["t"]) + EVIDENCE_EVERY
            return False
        if self.restarts >= MAX_REBUILDS:
            which = (f"Poisson deviance {dev:.0f} for the last {dof} readings" if fits_all else
                     "the estimate misfits the readings taken so far")
            self.failure = (f"the readings do not fit one source ({which}, after {self.restarts} rebuilds of the "
                            "posterior): more than one source, or a model error")
            return False
        self.rebuild()   # (it makes the stopping rule wait FIT_WINDOW readings)
        return False

    def evidence(self) -> tuple[float, bool]:
        """How the best of the :data:`FIT_PARTICLES` heaviest particles (by the likelihood of every
        reading so far) explains the readings: twice its log-likelihood ratio against background alone
        (its rate the readings' mean), how strongly the readings say there is a source at all; and
        whether its Poisson deviance over every reading exceeds the mean deviance of readings simulated
        from it (:data:`FIT_REPLICATES` replicates, a parametric bootstrap: low counts make the
        chi-square bound wrong over thousands of readings) by at most :data:`FIT_SIGMAS` of their
        standard deviations plus :data:`FIT_SHARE` of the evidence.
        The recent readings' fit (:meth:`misfit`) cannot tell either: far from the source every
        particle fits them, and a cloud that never explained the source's readings fits them too."""
        p, c, w, sat = self.rows()
        ok = np.isfinite(c) & ~sat
        if not ok.any():
            return 0.0, False
        p, c, w = p[ok], c[ok], w[ok]
        lam = np.maximum(self.posterior.expected_counts(p, 1.0, particles=self.heaviest()) * w[:, None], 1e-300)
        ll = np.sum(np.where(c[:, None] > 0, c[:, None] * np.log(lam), 0.0) - lam, axis=0)   # (k,)
        j = int(np.argmax(ll))
        b = max(float(c.sum() / w.sum()), 1e-300)                                          # background's MLE
        ll0 = float(np.sum(np.where(c > 0, c * np.log(b * w), 0.0) - b * w))
        lam_j = lam[:, j:j + 1]
        sim = _deviance(np.random.default_rng(len(c)).poisson(lam_j, (len(c), FIT_REPLICATES)).astype(float), lam_j)
        excess = float(_deviance(c[:, None], lam_j)[0]) - float(sim.mean())
        evidence = 2.0 * (float(ll[j]) - ll0)
        return evidence, excess <= FIT_SIGMAS * float(sim.std()) + FIT_SHARE * max(evidence, 0.0)

    def refocus(self) -> None:
        """The cloud redrawn with every reading so far, around itself and the :meth:`hot_spots`
        (:meth:`~formplan.sensing.SourcePosterior.refocus`): a misfit means the cloud is too narrow to
        hold the place that fits, or missed the source when it showed."""
        self.refocused += 1
        self.posterior.refocus(*self.rows(), centres=self.hot_spots())
        self.region = self.posterior.credible_region(self.settings.level)
        self.rerecord()

    def rerecord(self) -> None:
        """The last reading's record holds the estimate after the posterior was redrawn."""
        if self.records["r"]:
            self.records["r"][-1], self.records["m"][-1] = self.region.radius, self.region.center

    def hot_spots(self, k: int = 3, z_min: float = 5.0, apart: float = 5.0) -> np.ndarray:
        """``(<= k, 2)`` where the counts stood highest above the background (the readings' mean rate):
        the positions of the largest ``(c - B w) / sqrt(B w + 1)`` of at least ``z_min``, ``apart`` [m]
        from each other."""
        p, c, w, _ = self.rows()
        ok = np.isfinite(c)
        p, c, w = p[ok], c[ok], w[ok]
        if not len(c):
            return np.zeros((0, 2))
        b = float(np.median(c / w))   # the background: most readings see nothing else
        z = (c - b * w) / np.sqrt(b * w + 1.0)
        out: list[np.ndarray] = []
        for i in np.argsort(z)[::-1]:
            if z[i] < z_min or len(out) == k:
                break
            if all(np.linalg.norm(p[i] - q) >= apart for q in out):
                out.append(p[i])
        return np.array(out).reshape(-1, 2)

    def watch(self) -> None:
        """Every :data:`FIT_WINDOW` readings before the source is located: when the cloud's heaviest
        particles misfit the last readings (:meth:`misfit`), the cloud missed the source when it showed
        (early readings that fit a ring of places, resampled onto the wrong part of it) and jitter
        alone will not bring it back: it is :meth:`refocus`-ed (within the :data:`MAX_REFOCUS` budget)."""
        self.next_watch = len(self.records["t"]) + FIT_WINDOW
        if self.refocused < MAX_REFOCUS and not self._fits(*self.misfit()):
            self.refocus()

    def rebuild(self) -> None:
        """A fresh posterior from the prior, updated with every reading so far in batches."""
        s, old = self.settings, self.posterior
        self.restarts += 1
        self.posterior = SourcePosterior(self.field, dataclasses.replace(old.settings, seed=s.seed + self.restarts))
        rec = self.records
        for i in range(0, len(rec["t"]), REBUILD_BATCH):
            sl = slice(i, i + REBUILD_BATCH)
            for w in np.unique(rec["w"][sl]):
                rows = [j for j in range(i, min(i + REBUILD_BATCH, len(rec["t"]))) if rec["w"][j] == w]
                self.posterior.update(np.concatenate([rec["p"][j] for j in rows]),
                                      np.concatenate([rec["c"][j] for j in rows]), float(w),
                                      saturated=np.concatenate([rec["s"][j] for j in rows]))
        self.region = self.posterior.credible_region(s.level)
        self.next_watch = len(rec["t"]) + FIT_WINDOW
        self.rerecord()

    def arrive(self, timed, path: np.ndarray, t_leg: float) -> None:
        """Where the leg ended: a sample of the verified path (its end pose when it was driven whole)."""
        j = min(int(np.searchsorted(timed.t, t_leg - 1e-9)), len(timed.t) - 1)
        poses = np.c_[timed.position[: j + 1], wrap(timed.heading[: j + 1]), timed.scale[: j + 1]]
        if len(self.pose) == 5:
            poses = np.c_[poses, timed.scale_y[: j + 1]]
        self.pose = np.asarray(path[-1], float).copy() if j == len(timed.t) - 1 else poses[-1]
        driven = timed.position[: j + 1]
        self.centre_path.extend(list(driven[1:]))
        leg = self.legs[-1]
        leg.length = float(np.sum(np.linalg.norm(np.diff(driven, axis=0), axis=1)))
        self.min_clear = min(self.min_clear, float(np.min(self.checker.clearance_batch(poses))))
        self.now += t_leg
        leg.end_s = self.now

    def snapshot(self, t: float) -> None:
        k = min(SNAPSHOT_PARTICLES, len(self.posterior.particles))
        idx = np.argsort(self.posterior.log_weights)[::-1][:k]
        self.snapshots.append((t, self.posterior.particles[idx].copy(), self.posterior.weights[idx].copy(),
                               self.region))

    def result(self) -> SearchResult:
        s, region, post = self.settings, self.region, self.posterior
        est = {"x": float(region.center[0]), "y": float(region.center[1]), "strength": post.mean_strength,
               "background": post.mean_background, "radius_m": float(region.radius), "level": s.level,
               "axes_m": [float(a) for a in region.axes], "angle_rad": float(region.angle),
               "error_m": None, "inside_region": None}
        src = self.field.positions
        if len(src):
            d = np.linalg.norm(src - region.center, axis=1)
            est["error_m"] = float(d.min())
            est["inside_region"] = bool(region.contains(src[int(np.argmin(d))]))
        failure = self.failure
        if self.localised_at is None and failure is None:
            failure = "the source is not located"
        if self.localised_at is not None and failure is not None and failure.startswith("time budget"):
            failure = None   # located; the surround did not finish within the budget
        self.timings["total"] = time.perf_counter() - self.t_total
        n, rec = self.n, self.records

        def arr(key: str, shape: tuple[int, ...]) -> np.ndarray:
            return np.array(rec[key], float) if rec[key] else np.zeros(shape)

        return SearchResult(self.scenario, self.strategy, arr("t", (0,)), arr("p", (0, n, 2)), arr("c", (0, n)),
                            arr("d", (0, n)), arr("r", (0,)), arr("m", (0, 2)), np.array(self.centre_path, float),
                            self.legs, self.snapshots, self.localised_at, est, failure, self.min_clear,
                            float(s.dose_budget), src, self.timings)
