"""Particle-filter update speed: one update (likelihood + systematic resampling, shielding included) for
7 robots and 5,000 particles on paper-plant's obstacles.

Run: ``python benchmarks/bench_estimator.py [--repeats 100] [--particles 5000]``. The shielding is the
documented defaults: concrete for the walls and buildings, steel for the tanks. Each timed update is
one likelihood evaluation and one resampling (``resample_threshold = 1``, ``max_stages = 1``), for
two particle clouds: the prior (uniform over the map: rays cross the most obstacles, the worst case for
the chords) and the posterior after 60 readings. Beside it: the same update without shielding, and
the chords by the full broadcast instead of the culled pairs. Prints medians [ms] against the
target of 5 ms per update. The compiled loops run on every core (numba's threads; ``NUMBA_NUM_THREADS=1``
for one).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from formplan.scenario import load_scenario
from formplan.sensing import PointSource, PosteriorSettings, RadiationField, Shielding, SourcePosterior

TARGET_MS = 5.0
TANKS = ("leaking-tank", "coolant-tank-a", "coolant-tank-b")


def median_ms(fn, repeats: int, setup=None) -> float:
    times = []
    for _ in range(repeats):
        if setup is not None:
            setup()
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times) * 1e3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=100)
    ap.add_argument("--particles", type=int, default=5000)
    args = ap.parse_args()
    sc = load_scenario("paper-plant")
    world = sc.world
    sh = Shielding(world, mu={name: "steel" for name in TANKS}, default="concrete")
    source = PointSource((70.0, 60.0), 1.0e9)              # between wall-east and coolant-tank-b
    truth = RadiationField((source,), shielding=sh)
    shape = np.asarray(sc.formation.r, float)
    rng = np.random.default_rng(0)

    def make(shielding):
        return SourcePosterior(RadiationField((), shielding=shielding),
                               PosteriorSettings(world.bounds, n_particles=args.particles, seed=1))

    # a posterior cloud: 60 readings along a path past the source
    warm = make(sh)
    path = np.linspace([55.0, 30.0], [90.0, 75.0], 60)
    for c in path:
        p = shape + c
        warm.update(p, rng.poisson(truth.rate(p)), 1.0)
    p = shape + [80.0, 70.0]
    counts = rng.poisson(truth.rate(p))
    print(f"paper-plant: {len(world.obstacles)} obstacles ({int(np.sum(sh.mu > 0))} shielding), "
          f"{len(shape)} robots, {args.particles} particles, median of {args.repeats} updates")
    print(f"{'particle cloud':<16} {'update [ms]':>12} {'no shielding':>13} {'chords only':>12} "
          f"{'full broadcast':>15} {'target':>7}")
    for label, cloud in (("prior", make(sh).particles), ("after 60 steps", warm.particles)):
        rows = []
        for shielding in (sh, None):
            pf = make(shielding)
            pf.settings.__dict__.update(resample_threshold=1.0, max_stages=1)   # one likelihood, one resampling

            def reset(pf=pf, cloud=cloud):   # not timed
                pf.particles = cloud.copy()
                pf.log_weights = np.full(len(cloud), -np.log(len(cloud)))
            rows.append(median_ms(lambda pf=pf: pf.update(p, counts, 1.0), args.repeats, reset))
        q = cloud[:, :2]
        pairs = median_ms(lambda q=q: sh.optical_depth_pairs(p, q), args.repeats)
        full = median_ms(lambda q=q: sh.optical_depth(q[None], p[:, None]), max(3, args.repeats // 5))
        print(f"{label:<16} {rows[0]:>12.2f} {rows[1]:>13.2f} {pairs:>12.2f} {full:>15.2f} {TARGET_MS:>7.1f}")
    est = warm.credible_region()
    print(f"posterior after 60 steps: mean {np.round(est.center, 2).tolist()} (true {source.position.tolist()}), "
          f"95 % radius {est.radius:.2f} m, S {warm.mean_strength:.3g} Bq (true {source.strength:.3g})")


if __name__ == "__main__":
    main()
