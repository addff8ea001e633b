"""The interior point of this checkout against the one of another git revision, in one process.

Loads ``formplan/formation/stress/ipm.py`` as it was at ``--rev`` beside the current module and times
both on the same problems (``bench_stress.formation``), interleaved, medians: the ratio is what a change
of the solver bought, free of the machine's speed that day.

    python benchmarks/bench_stress_ab.py --rev 5616daa --sizes 7 100 500
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench_stress import formation
from formplan.formation.stress import ipm
from formplan.formation.stress.blas import blas_threads
from formplan.formation.stress.problem import StressProblem


def load_revision(rev: str):
    """The ``ipm`` module of git revision ``rev``, importable beside the current one."""
    src = subprocess.run(["git", "show", f"{rev}:formplan/formation/stress/ipm.py"], capture_output=True,
                         text=True, check=True).stdout
    path = Path(tempfile.mkdtemp()) / "ipm_then.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("ipm_then", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["ipm_then"] = mod
    spec.loader.exec_module(mod)
    return mod


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", required=True, help="git revision to compare against")
    ap.add_argument("--sizes", type=int, nargs="+", default=[7, 100, 500])
    ap.add_argument("--repeats", type=int, default=7, help="repeats per size (1 above 200 robots)")
    args = ap.parse_args()
    then = load_revision(args.rev)
    print(f"{'n':>5} {args.rev + ' [s]':>14} {'now [s]':>10} {'ratio':>6} {'iterations':>11} {'margin rel. diff':>17}")
    with blas_threads(1):
        for n in args.sizes:
            pb = StressProblem.from_formation(formation(n))
            t_then, t_now = [], []
            for _ in range(args.repeats if n <= 200 else 1):
                t0 = time.perf_counter()
                a = then.solve(pb)
                t_then.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                b = ipm.solve(pb)
                t_now.append(time.perf_counter() - t0)
            m0, m1 = float(np.median(t_then)), float(np.median(t_now))
            print(f"{n:>5} {m0:>14.4g} {m1:>10.4g} {m1 / m0:>6.2f} {a.iterations:>5} / {b.iterations:<5}"
                  f" {abs(b.margin - a.margin) / abs(a.margin):>17.1e}")


if __name__ == "__main__":
    main()
