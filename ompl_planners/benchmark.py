"""Benchmark planners against each other and write OMPL's benchmark log format.

The harness runs a set of planners (ours and the stock ``og.*`` planners, by name, with parameter
overrides) on one problem, ``runs`` times each, under a time and a memory limit, with a seed per run,
and writes a log that ``ompl_benchmark_statistics`` / :func:`ompl.tools.readBenchmarkLog` turn into
the SQLite database Planner Arena reads. It does not use :class:`ompl.tools.Benchmark` itself: that
class cannot add per-run properties from Python (its post-run ``RunProperties`` is a copy), cannot
run one run in another process or on a Dask worker, and cannot change the objective between the two
solves a run needs. It follows the same rules instead:

- every planner solves the *same* problem: one space, one validity checker, one motion validator,
  built fresh for every solve by the same factory (OMPL objects do not pickle, so a worker process or
  a Dask worker builds its own);
- ``time`` is the wall time of ``planner.solve(ptc)``; ``setup()`` is not timed (as in OMPL);
- the termination condition is "time limit reached or the process grew by more than the memory
  limit" (OMPL's rule); memory is the growth of the resident set over the solve [MB];
- a run is two solves on fresh problems with the same seed. The *first-solution* solve sets the
  objective's cost threshold to infinity, so any solution satisfies it and RRT*, BIT*, PRM* and
  APF-RRT* return at their first exact solution (RRT*-like planners publish a solution only when
  ``solve`` returns, so this is the only way to time it the same for all); its time is
  ``time to first solution``. The *anytime* solve keeps the objective's threshold and runs to the
  time limit (or until the planner stops by itself); the standard OMPL properties come from it;
- a solve that raises is recorded with ``status`` = Crash and the campaign goes on; with worker
  processes, a run that kills its process is retried once alone and then recorded as Crash.

Per run the log holds OMPL's own properties (``time``, ``memory``, ``solved``, ``status``,
``approximate solution``, ``solution difference``, ``solution length``, ``solution smoothness``,
``solution clearance``, ``solution segments``, ``correct solution``, ``correct solution strict``,
``graph states``, ``graph motions``, ``iterations``, ``best cost``) and ours (``time to first
solution``, ``first solution found``, ``first solution cost``, ``first solution length``,
``first solution iterations``, ``min formation clearance``, ``smoothed length``, ``smoothed min
formation clearance``, ``smoothed correct``, ``planner reported time to first solution``, ``seed``).

This module knows nothing about scenarios: the problem comes from a picklable factory returning a
:class:`BenchmarkProblem` (``formplan.benchmarking`` provides one for scenario files).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import datetime as _dt
import io
import math
import multiprocessing
import os
import platform
import re
import socket
import sys
import time
import traceback
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from ompl_planners.apfrrtstar import APFRRTstar
from ompl_planners.spaces import SpaceMetric, path_to_array
from ompl_planners.stock import make_planner, planner_names

#: OMPL's ``PlannerStatus`` values in enum order (``status`` column of the runs table).
_STATUS_TYPES = ("UNKNOWN", "INVALID_START", "INVALID_GOAL", "UNRECOGNIZED_GOAL_TYPE", "TIMEOUT",
                 "APPROXIMATE_SOLUTION", "EXACT_SOLUTION", "CRASH", "ABORT", "INFEASIBLE")


class BenchmarkError(ValueError):
    """A benchmark cannot be set up as asked (unknown planner or parameter, bad limits)."""


# ============================================================================ settings
@dataclass(frozen=True)
class PlannerConfig:
    """One planner configuration of a benchmark.

    Parameters
    ----------
    name:
        A planner name of :func:`ompl_planners.planner_names` (``apfrrtstar``, ``rrtstar``, ...).
    params:
        Parameter overrides as ``(key, value)`` pairs in snake case: ``range``, ``goal_bias`` and any
        parameter with an OMPL setter (``rewire_factor`` -> ``setRewireFactor``) or, for our
        planners, an attribute (``k_rep``, ``max_iterations``).
    label:
        Name of the configuration in the log and the database (default: the planner's OMPL name,
        followed by the overrides when there are any).
    """

    name: str
    params: tuple[tuple[str, Any], ...] = ()
    label: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise BenchmarkError(f"name: a planner name is required, got {self.name!r}")
        params = tuple(sorted((str(k), v) for k, v in (self.params.items() if isinstance(self.params, Mapping)
                                                        else self.params)))
        for k, _ in params:
            if not re.fullmatch(r"[a-z][a-z0-9_]*", k):
                raise BenchmarkError(f"params: parameter names are snake_case, got {k!r}")
        object.__setattr__(self, "params", params)
        if self.label is not None and (not self.label or any(c in self.label for c in "\n;")):
            raise BenchmarkError(f"label: must be non-empty without ';' or newlines, got {self.label!r}")

    @classmethod
    def parse(cls, text: str) -> PlannerConfig:
        """Parse ``name`` or ``name:key=value,key=value`` (values: numbers, true/false, text).

        ``label=...`` among the pairs sets :attr:`label`.
        """
        name, _, rest = text.strip().partition(":")
        params: dict[str, Any] = {}
        label = None
        for item in filter(None, (s.strip() for s in rest.split(","))):
            key, eq, value = item.partition("=")
            if not eq:
                raise BenchmarkError(f"planner {text!r}: expected key=value, got {item!r}")
            key = key.strip()
            if key == "label":
                label = value.strip()
            else:
                params[key] = _parse_value(value.strip())
        return cls(name.strip(), tuple(params.items()), label)

    @property
    def key(self) -> str:
        """The planner name as :func:`make_planner` normalises it."""
        return self.name.lower().replace("-", "").replace("_", "")


def _parse_value(text: str) -> Any:
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("none", "null"):
        return None
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


@dataclass(frozen=True)
class BenchmarkRequest:
    """Limits and rules of a benchmark.

    Parameters
    ----------
    time_limit:
        Seconds per solve, positive.
    memory_limit:
        Megabytes a solve may grow the process by before it is stopped, positive.
    runs:
        Runs per planner configuration, at least 1.
    seed:
        Base seed; run ``r`` of configuration ``c`` gets a seed derived from ``(seed, c, r)``.
    first_solution:
        Do the first-solution solve (cost threshold infinite) of every run.
    anytime:
        Do the anytime solve (the objective's own threshold) of every run. At least one of the two.
        Without it, the standard properties come from the first-solution solve.
    experiment:
        Experiment name in the log (no newline).
    hang_grace:
        In worker processes (``workers >= 1`` or Dask), a solve still running ``1.25 time_limit +
        hang_grace`` seconds after it started is taken for hung (OMPL's ``Benchmark`` uses 1.25) and
        its process is ended from a C-level watchdog (``faulthandler``, which needs no GIL: a
        deadlock holding the GIL cannot block it); the run is then recorded as Crash. Positive.
    """

    time_limit: float = 10.0
    memory_limit: float = 4096.0
    runs: int = 10
    seed: int = 1
    first_solution: bool = True
    anytime: bool = True
    experiment: str = "benchmark"
    hang_grace: float = 5.0

    def __post_init__(self) -> None:
        for name in ("time_limit", "memory_limit", "hang_grace"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise BenchmarkError(f"{name}: must be a positive number, got {v!r}")
        if not (isinstance(self.runs, int) and self.runs >= 1):
            raise BenchmarkError(f"runs: must be a positive integer, got {self.runs!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise BenchmarkError(f"seed: must be a non-negative integer, got {self.seed!r}")
        if not (self.first_solution or self.anytime):
            raise BenchmarkError("first_solution, anytime: at least one solve per run is needed, got both False")
        if not self.experiment or "\n" in self.experiment:
            raise BenchmarkError(f"experiment: must be a one-line name, got {self.experiment!r}")


@dataclass
class BenchmarkProblem:
    """One planning problem as the harness needs it; built by a factory for every solve.

    Attributes
    ----------
    setup:
        The ``og.SimpleSetup`` with start, goal, objective, validity checker and motion validator.
    objective:
        Its optimization objective (the harness sets its cost threshold for the first-solution solve).
    metric:
        Numpy twin of the state space (:class:`~ompl_planners.spaces.SpaceMetric`).
    checker:
        The validity checker object (``is_valid_batch``; ``clearance_batch`` or ``clearance``).
    planner_options:
        Options given to every planner that has them (``range``, ``goal_bias``); ``None`` values
        keep the planner's default.
    apf_options:
        Extra constructor options of our planners (``obstacle_info``, gains, ...); stock planners
        ignore them.
    verify:
        ``verify(path) -> (valid, min_clearance)``: a fine re-check of a ``(k, d)`` path, giving
        ``correct solution strict`` and ``min formation clearance`` [m]; ``None`` skips them.
    smoother:
        ``smoother(path) -> (m, d)`` smoothed path, or ``None``; gives ``smoothed length`` and the
        smoothed path's re-check.
    complete:
        ``complete(path) -> (k, d)`` states appended to an exact solution before it is measured
        (e.g. the turn in place from a goal's twin onto the goal), or ``None``.
    setup_info:
        Text describing the problem, written into the log's setup block.
    experiment_properties:
        ``{name: (type, value)}`` written as experiment properties (types INTEGER, REAL, BOOLEAN).
    keep:
        Objects OMPL holds by raw pointer; kept alive with the problem.
    """

    setup: og.SimpleSetup
    objective: ob.OptimizationObjective
    metric: SpaceMetric
    checker: Any
    planner_options: dict[str, Any] = field(default_factory=dict)
    apf_options: dict[str, Any] = field(default_factory=dict)
    verify: Callable[[np.ndarray], tuple[bool, float]] | None = None
    smoother: Callable[[np.ndarray], np.ndarray] | None = None
    complete: Callable[[np.ndarray], np.ndarray] | None = None
    setup_info: str = ""
    experiment_properties: dict[str, tuple[str, Any]] = field(default_factory=dict)
    keep: tuple = ()


ProblemFactory = Callable[[], BenchmarkProblem]


# ============================================================================ results
#: Every per-run property the harness writes, with its OMPL type; one fixed schema for all planners.
RUN_PROPERTIES: dict[str, str] = {
    "approximate solution": "BOOLEAN",
    "best cost": "REAL",
    "correct solution": "BOOLEAN",
    "correct solution strict": "BOOLEAN",
    "first solution cost": "REAL",
    "first solution found": "BOOLEAN",
    "first solution iterations": "INTEGER",
    "first solution length": "REAL",
    "graph motions": "INTEGER",
    "graph states": "INTEGER",
    "iterations": "INTEGER",
    "memory": "REAL",
    "min formation clearance": "REAL",
    "planner reported time to first solution": "REAL",
    "seed": "INTEGER",
    "smoothed correct": "BOOLEAN",
    "smoothed length": "REAL",
    "smoothed min formation clearance": "REAL",
    "solution clearance": "REAL",
    "solution difference": "REAL",
    "solution length": "REAL",
    "solution segments": "INTEGER",
    "solution smoothness": "REAL",
    "solved": "BOOLEAN",
    "status": "ENUM",
    "time": "REAL",
    "time to first solution": "REAL",
}


@dataclass(frozen=True)
class RunRecord:
    """The measurements of one run.

    Attributes
    ----------
    config_index:
        Index of the planner configuration in the request.
    run:
        Run number, ``0 .. runs - 1``.
    seed:
        The run's seed.
    values:
        ``{property: value}`` for the names of :data:`RUN_PROPERTIES` (``None`` = not measured).
    error:
        What went wrong when a solve crashed (one line), else ``None``.
    host:
        Host name of the machine that ran it.
    worker:
        ``host:pid`` of the process that ran it (empty for a run whose process died).
    """

    config_index: int
    run: int
    seed: int
    values: dict[str, Any]
    error: str | None = None
    host: str = ""
    worker: str = ""

    @property
    def status(self) -> str:
        """The status name (``EXACT_SOLUTION``, ``TIMEOUT``, ``CRASH``, ...)."""
        s = self.values.get("status")
        return _STATUS_TYPES[int(s)] if s is not None and 0 <= int(s) < len(_STATUS_TYPES) else "UNKNOWN"


@dataclass(frozen=True)
class PlannerInfo:
    """A configuration as built: its name in the log and its settings (``common properties``)."""

    config: PlannerConfig
    name: str
    settings: dict[str, str]


@dataclass
class BenchmarkResult:
    """All runs of a benchmark, ready to be written as an OMPL log.

    Attributes
    ----------
    request:
        The limits and rules used.
    planners:
        The configurations as built, in request order.
    records:
        One :class:`RunRecord` per (configuration, run), sorted by configuration then run.
    host:
        Host that ran the campaign (workers may differ; see ``RunRecord.host``).
    start_time:
        When the campaign started (UTC).
    total_time:
        Wall time of the whole campaign [s].
    setup_info, cpu_info:
        Text blocks of the log.
    experiment_properties:
        ``{name: (type, value)}`` experiment properties.
    """

    request: BenchmarkRequest
    planners: list[PlannerInfo]
    records: list[RunRecord]
    host: str
    start_time: _dt.datetime
    total_time: float
    setup_info: str = ""
    cpu_info: str = ""
    experiment_properties: dict[str, tuple[str, Any]] = field(default_factory=dict)

    def runs_of(self, index: int) -> list[RunRecord]:
        """Records of configuration ``index``, by run number."""
        return sorted((r for r in self.records if r.config_index == index), key=lambda r: r.run)

    def column(self, index: int, prop: str) -> np.ndarray:
        """``(runs,)`` float values of property ``prop`` for configuration ``index`` (NaN = missing)."""
        return np.array([_as_float(r.values.get(prop)) for r in self.runs_of(index)], dtype=float)

    def write_log(self, path: str | Path) -> Path:
        """Write the OMPL benchmark log to ``path`` (returned)."""
        path = Path(path)
        path.write_text(format_log(self))
        return path

    def to_database(self, db_path: str | Path, log_path: str | Path | None = None) -> Path:
        """Write the log (to ``log_path`` or next to the database) and parse it with OMPL's own
        :func:`ompl.tools.readBenchmarkLog` into the SQLite database ``db_path`` (appended to when
        it exists). Returns the database path."""
        db_path = Path(db_path)
        log = self.write_log(Path(log_path) if log_path is not None else db_path.with_suffix(".log"))
        read_logs_into_database(db_path, [log])
        return db_path


def _as_float(v: Any) -> float:
    if v is None:
        return math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def read_logs_into_database(db_path: str | Path, logs: Sequence[str | Path]) -> Path:
    """Parse OMPL benchmark logs into ``db_path`` with :func:`ompl.tools.readBenchmarkLog` (quietly)
    and compute OMPL's views of the best planner configurations."""
    from ompl.tools import computeViews, readBenchmarkLog

    with contextlib.redirect_stdout(io.StringIO()):  # the reader prints a line per file and planner
        readBenchmarkLog(str(db_path), [str(p) for p in logs], False)
        computeViews(str(db_path), False)
    return Path(db_path)


# ============================================================================ log format
def status_descriptions() -> list[str]:
    """OMPL's text for each ``PlannerStatus`` value, as its own benchmark writes the enum line."""
    T = ob.PlannerStatus.PlannerStatusType
    return [ob.PlannerStatus(getattr(T, n)).asString() for n in _STATUS_TYPES]


def _fmt(value: Any, kind: str) -> str:
    if value is None:
        return ""
    if kind == "BOOLEAN":
        return "1" if bool(value) else "0"
    if kind in ("INTEGER", "ENUM"):
        return str(int(value))
    v = float(value)
    if math.isnan(v):
        return "nan"
    if math.isinf(v):
        return "inf"
    return repr(v)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def format_log(result: BenchmarkResult) -> str:
    """The text of an OMPL benchmark log for ``result`` (grammar of OMPL's ``doc/markdown/benchmark.md``,
    laid out as ``ompl::tools::Benchmark::saveResultsToStream`` writes it)."""
    req = result.request
    out: list[str] = []
    out.append(f"OMPL version {_ompl_version()}")
    out.append(f"Experiment {_one_line(req.experiment)}")
    props = result.experiment_properties
    if props:
        out.append(f"{len(props)} experiment properties")
        for name, (kind, value) in sorted(props.items()):
            out.append(f"{_one_line(name)} {kind} = {_fmt(value, kind)}")
    out.append(f"Running on {result.host or 'UNKNOWN'}")
    out.append(f"Starting at {result.start_time.strftime('%Y-%m-%d %H:%M:%S')}")
    out.append("<<<|")
    out.extend(_block(result.setup_info))
    out.append("|>>>")
    out.append("<<<|")
    out.extend(_block(result.cpu_info))
    out.append("|>>>")
    out.append(f"{req.seed} is the random seed")
    out.append(f"{req.time_limit!r} seconds per run")
    out.append(f"{req.memory_limit!r} MB per run")
    out.append(f"{req.runs} runs per planner")
    out.append(f"{result.total_time!r} seconds spent to collect the data")
    out.append("1 enum type")
    out.append("status|" + "|".join(status_descriptions()))
    out.append(f"{len(result.planners)} planners")
    names = sorted(RUN_PROPERTIES)
    for i, info in enumerate(result.planners):
        out.append(f"geometric_{info.name}")
        out.append(f"{len(info.settings)} common properties")
        for k in sorted(info.settings):
            out.append(f"{k} = {_one_line(info.settings[k])}")
        out.append(f"{len(names)} properties for each run")
        out.extend(f"{n} {RUN_PROPERTIES[n]}" for n in names)
        runs = result.runs_of(i)
        out.append(f"{len(runs)} runs")
        for r in runs:
            out.append("".join(_fmt(r.values.get(n), RUN_PROPERTIES[n]) + "; " for n in names))
        out.append(".")
    return "\n".join(out) + "\n"


def _block(text: str) -> list[str]:
    # a line starting with the block's closing token would end it early
    return [ln if not ln.startswith("|>>>") else " " + ln for ln in str(text).rstrip("\n").splitlines()]


def _ompl_version() -> str:
    try:
        from importlib.metadata import version

        return version("ompl")
    except Exception:  # noqa: BLE001 -- a missing version is no reason to fail a benchmark
        return "0.0.0"


def cpu_info() -> str:
    """A short description of the machine (processor, cores, Python, OS) for the log."""
    model = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return "\n".join([f"Model name: {model}", f"CPU(s): {os.cpu_count()}",
                      f"Python: {platform.python_version()} ({platform.python_implementation()})",
                      f"Platform: {platform.platform()}"])


# ============================================================================ one run
def task_seed(base: int, label: str, run: int) -> int:
    """The seed of run ``run`` of configuration ``label``: stable across processes and machines."""
    ss = np.random.SeedSequence([int(base), zlib.crc32(label.encode()), int(run)])
    return int(ss.generate_state(1, dtype=np.uint32)[0] % (2**31 - 1)) + 1


def _seed_ompl(seed: int) -> None:
    # OMPL logs an error when its generator already started; re-seeding still makes the planners
    # created afterwards draw their seeds from the new sequence, which is what we need per run
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(int(seed))
    finally:
        ou.setLogLevel(level)


def _rss_mb() -> float:
    """Resident set size of this process [MB]."""
    with contextlib.suppress(OSError, ValueError, IndexError):
        pages = int(Path("/proc/self/statm").read_text().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class _MemoryWatch:
    """Stops a solve when the process grows by more than ``limit`` MB (OMPL's memory rule).

    The time limit is OMPL's own C++ ``timedPlannerTerminationCondition``: a Python termination
    function would be called from the helper threads of multi-threaded planners (PRM, PRM*) while
    ``solve`` holds the GIL, and deadlock. The memory rule runs in this watchdog thread instead
    (every 50 ms) and calls ``ptc.terminate()``.
    """

    def __init__(self, ptc: ob.PlannerTerminationCondition, limit: float, period: float = 0.05) -> None:
        import threading

        self.ptc = ptc
        self.limit = _rss_mb() + limit
        self.period = period
        self.exceeded = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="benchmark-memory-watch", daemon=True)

    def _watch(self) -> None:
        while not self._stop.wait(self.period):
            if _rss_mb() > self.limit:
                self.exceeded = True
                self.ptc.terminate()
                return

    def __enter__(self) -> _MemoryWatch:
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        self._thread.join()


class _HangWatch:
    """End this (worker) process when a solve runs past ``limit`` seconds.

    Uses :func:`faulthandler.dump_traceback_later`, whose watchdog is a C thread: it fires even when
    the solve deadlocked holding the GIL (PRM/PRM* with Python checkers and several goal states do,
    see ``docs/benchmarking.md``). The traceback goes to stderr, the process exits, the executor
    records the run as Crash. Does nothing unless ``armed``: never end the caller's own process.
    """

    def __init__(self, limit: float, armed: bool) -> None:
        self.limit = limit
        self.armed = armed

    def __enter__(self) -> _HangWatch:
        if self.armed:
            import faulthandler

            faulthandler.dump_traceback_later(self.limit, exit=True)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.armed:
            import faulthandler

            faulthandler.cancel_dump_traceback_later()


def _snake(name: str) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


def _setters(planner: ob.Planner) -> dict[str, str]:
    return {_snake(a[3:]): a for a in dir(planner) if a.startswith("set") and len(a) > 3 and a[3].isupper()}


def _apply_param(planner: ob.Planner, key: str, value: Any) -> None:
    setters = _setters(planner)
    if key in setters and key not in ("name", "problem_definition"):
        getattr(planner, setters[key])(value)
        return
    attr = getattr(type(planner), key, None)
    if isinstance(attr, property) and attr.fset is not None:
        setattr(planner, key, value)
        return
    known = sorted(set(setters) - {"name", "problem_definition"}
                   | {k for k, v in vars(type(planner)).items() if isinstance(v, property) and v.fset})
    raise BenchmarkError(f"planner {planner.getName()} has no parameter {key!r}; its parameters: {', '.join(known)}")


def build_planner(config: PlannerConfig, problem: BenchmarkProblem, seed: int | None) -> ob.Planner:
    """Build ``config``'s planner on ``problem``: shared options, then the overrides.

    Raises
    ------
    BenchmarkError
        For an unknown planner name (the message lists the valid names) or parameter.
    """
    params = dict(config.params)
    opts = dict(problem.planner_options)
    apf = dict(problem.apf_options)
    apf_goal_bias = apf.pop("goal_bias", None)  # ours only: stock planners keep OMPL's default
    apf.pop("range", None)
    rng_ = params.pop("range", opts.get("range"))
    gb = params.pop("goal_bias", opts.get("goal_bias"))
    try:
        planner = make_planner(config.name, problem.setup.getSpaceInformation(), range=rng_, goal_bias=gb,
                               seed=seed, **apf)
    except ValueError as exc:
        if config.key not in planner_names():
            raise BenchmarkError(f"unknown planner {config.name!r}; valid names: {', '.join(planner_names())}") from None
        raise BenchmarkError(f"planner {config.name!r}: {exc}") from None
    if gb is None and apf_goal_bias is not None and isinstance(planner, APFRRTstar):
        planner.goal_bias = apf_goal_bias
    for key, value in params.items():
        try:
            _apply_param(planner, key, value)
        except BenchmarkError:
            raise
        except (TypeError, ValueError) as exc:
            raise BenchmarkError(f"planner {config.name!r}: {key}={value!r} rejected: {exc}") from None
    return planner


def planner_settings(planner: ob.Planner) -> dict[str, str]:
    """Readable settings of a planner for the log's ``common properties``: for ours their settings
    dataclass, for stock planners every value a ``get``/``set`` pair exposes (read quietly)."""
    settings = getattr(planner, "settings", None)
    if dataclasses.is_dataclass(settings):  # the seed differs per run: the runs table has it
        return {k: str(v) for k, v in dataclasses.asdict(settings).items() if k != "seed"}
    out: dict[str, str] = {}
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)  # some getters warn that their option is obsolete
    try:
        for key, setter in _setters(planner).items():
            getter = getattr(planner, "get" + setter[3:], None)
            if key == "name" or getter is None:
                continue
            try:
                v = getter()
            except Exception:  # noqa: BLE001 -- getters that need arguments are not settings
                continue
            if isinstance(v, (bool, int, float, str)):
                out[key] = str(v)
    finally:
        ou.setLogLevel(level)
    return out


def _status_index(status: Any) -> int:
    t = status.getStatus() if hasattr(status, "getStatus") else status
    name = getattr(t, "name", str(t))
    return _STATUS_TYPES.index(name) if name in _STATUS_TYPES else 0


def _graph_size(planner: ob.Planner, si: ob.SpaceInformation) -> tuple[int | None, int | None]:
    tree = getattr(planner, "tree", None)
    if callable(tree):
        t = tree()
        return int(len(t.states)), int(np.sum(t.parents >= 0))
    try:
        pd = ob.PlannerData(si)
        planner.getPlannerData(pd)
        return int(pd.numVertices()), int(pd.numEdges())
    except Exception:  # noqa: BLE001 -- planners without planner data report no graph
        return None, None


def _iterations(planner: ob.Planner) -> int | None:
    it = getattr(planner, "iterations", None)
    if isinstance(it, (int, np.integer)):
        return int(it)
    fn = getattr(planner, "numIterations", None)
    if callable(fn):
        with contextlib.suppress(Exception):
            return int(fn())
    return None


def _metric_length(metric: SpaceMetric, path: np.ndarray) -> float:
    if len(path) < 2:
        return 0.0
    return float(np.sum(metric.distance(path[:-1], path[1:])))


def _clearances(checker: Any, states: np.ndarray) -> np.ndarray:
    batch = getattr(checker, "clearance_batch", None)
    if batch is not None:
        return np.asarray(batch(states), float)
    return np.array([float(checker.clearance(s)) for s in states])


@dataclass(frozen=True)
class _Solve:
    values: dict[str, Any]
    error: str | None


def solve_once(problem: BenchmarkProblem, config: PlannerConfig, seed: int, request: BenchmarkRequest,
               first_solution: bool, measure_path: bool = True, isolated: bool = False) -> _Solve:
    """One timed solve of ``config`` on a fresh ``problem`` (see the module docstring for the rules).

    Returns the measured properties (names of :data:`RUN_PROPERTIES`) and the crash message, if any.
    """
    ss = problem.setup
    si = ss.getSpaceInformation()
    pdef = ss.getProblemDefinition()
    if first_solution:
        problem.objective.setCostThreshold(ob.Cost(math.inf))
    _seed_ompl(seed)
    planner = build_planner(config, problem, seed)
    ss.setPlanner(planner)
    values: dict[str, Any] = {"seed": seed}
    error = None
    try:
        ss.setup()
    except Exception as exc:  # noqa: BLE001 -- a planner failing its setup is a crashed run
        error = f"setup: {type(exc).__name__}: {_one_line(exc)}"
    status = _STATUS_TYPES.index("CRASH")
    mem0 = _rss_mb()
    ptc = ob.timedPlannerTerminationCondition(float(request.time_limit))
    t0 = time.perf_counter()
    if error is None:
        with _MemoryWatch(ptc, request.memory_limit), _HangWatch(1.25 * request.time_limit + request.hang_grace,
                                                                 isolated):
            try:
                status = _status_index(planner.solve(ptc))
            except Exception as exc:  # noqa: BLE001 -- recorded as status Crash, the campaign goes on
                error = f"{type(exc).__name__}: {_one_line(exc)}"
    values["time"] = time.perf_counter() - t0 if not (error or "").startswith("setup:") else None
    values["memory"] = max(0.0, _rss_mb() - mem0)
    if error is None and getattr(planner, "status", None) == "CRASH" and getattr(planner, "last_error", None):
        error = _one_line(str(planner.last_error).strip().splitlines()[-1])
    values["status"] = status
    values["iterations"] = _iterations(planner)
    values["graph states"], values["graph motions"] = _graph_size(planner, si)
    reported = getattr(planner, "time_to_first_solution", None)
    values["planner reported time to first solution"] = reported if isinstance(reported, float) else None
    solved = bool(pdef.hasSolution())
    values["solved"] = solved
    values["approximate solution"] = bool(pdef.hasApproximateSolution()) if solved else None
    exact = solved and not values["approximate solution"]
    if solved:
        path_obj = ss.getSolutionPath()
        path = path_to_array(path_obj, problem.metric)
        extra = problem.complete(path) if (problem.complete is not None and exact) else ()
        if len(extra):
            state = si.allocState()
            for q in extra:
                path_obj.append(problem.metric.to_state(np.asarray(q, float), state))  # the path copies it
            path = path_to_array(path_obj, problem.metric)
        values["solution difference"] = float(pdef.getSolutionDifference())
        values["solution length"] = float(path_obj.length())
        values["solution smoothness"] = float(path_obj.smoothness())
        values["solution segments"] = int(path_obj.getStateCount()) - 1
        values["correct solution"] = bool(path_obj.check())
        values["best cost"] = float(path_obj.cost(problem.objective).value()) if exact else None
        if measure_path:
            values["solution clearance"] = float(np.min(_clearances(problem.checker, path)))
            if problem.verify is not None:
                ok, clr = problem.verify(path)
                values["correct solution strict"] = bool(ok)
                values["min formation clearance"] = float(clr)
            if problem.smoother is not None and exact:
                try:
                    smooth = np.asarray(problem.smoother(path), float)
                    values["smoothed length"] = _metric_length(problem.metric, smooth)
                    if problem.verify is not None:
                        ok, clr = problem.verify(smooth)
                        values["smoothed correct"] = bool(ok)
                        values["smoothed min formation clearance"] = float(clr)
                except Exception as exc:  # noqa: BLE001 -- a smoother failure is not the planner's crash
                    values["smoothed correct"] = False
                    error = error or f"smoother: {type(exc).__name__}: {_one_line(exc)}"
    return _Solve(values, error)


@dataclass(frozen=True)
class RunTask:
    """Everything one run needs, picklable (for worker processes and Dask).

    Attributes
    ----------
    factory:
        Builds a fresh :class:`BenchmarkProblem` (called for every solve, in the worker).
    config, config_index:
        The planner configuration and its index.
    run, seed:
        Run number and its seed.
    request:
        The limits and rules.
    origin_pid:
        Process id of the campaign's process. A run executing in another process (a worker) has a
        process of its own to lose: a hung solve then ends it (``BenchmarkRequest.hang_grace``).
    """

    factory: ProblemFactory
    config: PlannerConfig
    config_index: int
    run: int
    seed: int
    request: BenchmarkRequest
    origin_pid: int = 0

    @property
    def isolated(self) -> bool:
        """True when running in a process other than the campaign's (never end the campaign itself)."""
        return self.origin_pid != 0 and os.getpid() != self.origin_pid


def run_task(task: RunTask) -> RunRecord:
    """Do one run: the first-solution solve, then the anytime solve, each on a fresh problem.

    Never raises for a planner's failure: a crash becomes ``status`` = Crash with the message in
    :attr:`RunRecord.error`.
    """
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_WARN)  # OMPL's per-solve "Info:" lines would flood the console
    try:
        return _run_task(task)
    finally:
        ou.setLogLevel(level)


def _run_task(task: RunTask) -> RunRecord:
    req = task.request
    values: dict[str, Any] = {k: None for k in RUN_PROPERTIES}
    values["seed"] = task.seed
    errors: list[str] = []
    first_crashed = False
    try:
        if req.first_solution:
            first = solve_once(task.factory(), task.config, task.seed, req, True, measure_path=not req.anytime,
                               isolated=task.isolated)
            v = first.values
            found = bool(v["solved"]) and not v["approximate solution"]
            values["first solution found"] = found
            values["time to first solution"] = v["time"] if found else None
            values["first solution cost"] = v["best cost"] if found else None
            values["first solution length"] = v["solution length"] if found else None
            values["first solution iterations"] = v["iterations"] if found else None
            first_crashed = v["status"] == _STATUS_TYPES.index("CRASH")
            if first.error:
                errors.append(f"first-solution solve: {first.error}")
            if not req.anytime:
                values.update({k: x for k, x in v.items() if k in RUN_PROPERTIES})
        if req.anytime:
            anytime = solve_once(task.factory(), task.config, task.seed, req, False, isolated=task.isolated)
            values.update({k: x for k, x in anytime.values.items() if k in RUN_PROPERTIES})
            if anytime.error:
                errors.append(f"anytime solve: {anytime.error}")
    except BenchmarkError:
        raise
    except Exception as exc:  # noqa: BLE001 -- building the problem or measuring failed: a crashed run
        errors.append(f"{type(exc).__name__}: {_one_line(exc)} ({_one_line(traceback.format_exc().splitlines()[-3])})")
        values["status"] = _STATUS_TYPES.index("CRASH")
        values["solved"] = values.get("solved") or False
    if first_crashed:  # a crash in either solve makes the run a crashed run
        values["status"] = _STATUS_TYPES.index("CRASH")
    host = socket.gethostname()
    return RunRecord(task.config_index, task.run, task.seed, values, "; ".join(errors) or None, host,
                     f"{host}:{os.getpid()}")


def crash_record(task: RunTask, why: str) -> RunRecord:
    """The record of a run whose process died or whose worker was lost for good."""
    values: dict[str, Any] = {k: None for k in RUN_PROPERTIES}
    values.update(seed=task.seed, status=_STATUS_TYPES.index("CRASH"), solved=False)
    if task.request.first_solution:
        values["first solution found"] = False
    return RunRecord(task.config_index, task.run, task.seed, values, why, "")


# ============================================================================ campaigns
def describe_planners(factory: ProblemFactory, configs: Sequence[PlannerConfig]) -> list[PlannerInfo]:
    """Build every configuration once on a problem from ``factory``: checks the names and
    parameters before a campaign starts and reads the settings for the log.

    Raises
    ------
    BenchmarkError
        For an unknown planner name (listing the valid names), parameter, or a duplicate label.
    """
    infos: list[PlannerInfo] = []
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_WARN)
    try:
        infos = [_describe(factory, cfg) for cfg in configs]
    finally:
        ou.setLogLevel(level)
    seen: set[str] = set()
    for info in infos:
        if info.name in seen:
            raise BenchmarkError(f"two planner configurations are both named {info.name!r}; give one a label")
        seen.add(info.name)
    return infos


def _describe(factory: ProblemFactory, cfg: PlannerConfig) -> PlannerInfo:
    problem = factory()
    planner = build_planner(cfg, problem, seed=1)
    problem.setup.setPlanner(planner)
    with contextlib.suppress(Exception):  # a planner failing setup() crashes its runs, not the campaign
        problem.setup.setup()
    name = cfg.label or (planner.getName() if not cfg.params else
                         planner.getName() + "[" + ",".join(f"{k}={v}" for k, v in cfg.params) + "]")
    return PlannerInfo(cfg, name, planner_settings(planner))


def make_tasks(factory: ProblemFactory, infos: Sequence[PlannerInfo], request: BenchmarkRequest) -> list[RunTask]:
    """All runs of a campaign, run-major (run 0 of every planner, then run 1, ...), so that slow
    drifts of the machine spread over all planners alike."""
    return [RunTask(factory, info.config, i, r, task_seed(request.seed, info.name, r), request, os.getpid())
            for r in range(request.runs) for i, info in enumerate(infos)]


def _inline(tasks: Sequence[RunTask]) -> Iterator[RunRecord]:
    for t in tasks:
        yield run_task(t)


def _processes(tasks: Sequence[RunTask], workers: int) -> Iterator[RunRecord]:
    ctx = multiprocessing.get_context("spawn")  # fork would copy OMPL's threads and locks mid-state
    pending = list(tasks)
    suspects: list[RunTask] = []
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = {pool.submit(run_task, t): t for t in pending}
        try:
            for fut in cf.as_completed(futures):
                t = futures[fut]
                try:
                    yield fut.result()
                except cf.process.BrokenProcessPool:
                    suspects.append(t)
                except BenchmarkError:
                    raise
                except Exception as exc:  # noqa: BLE001 -- unpicklable result or similar: the run crashed
                    yield crash_record(t, f"{type(exc).__name__}: {_one_line(exc)}")
        finally:
            for f in futures:
                f.cancel()
    # a dead process breaks the whole pool and fails every unfinished run: rerun them one at a time
    # in one fresh worker; the run during which that worker dies again is the culprit
    solo = None
    try:
        for t in suspects:
            if solo is None:
                solo = cf.ProcessPoolExecutor(max_workers=1, mp_context=ctx)
            try:
                yield solo.submit(run_task, t).result()
            except cf.process.BrokenProcessPool:
                solo.shutdown(wait=False, cancel_futures=True)
                solo = None
                yield crash_record(t, "the worker process died during this run (twice): killed, or a hung solve "
                                      "ended by the watchdog")
    finally:
        if solo is not None:
            solo.shutdown(wait=True)


def _dask(tasks: Sequence[RunTask], client: Any) -> Iterator[RunRecord]:
    from distributed import as_completed

    futures = client.map(run_task, list(tasks), pure=False)
    index = {f.key: t for f, t in zip(futures, tasks)}
    for fut in as_completed(futures):
        t = index[fut.key]
        try:
            yield fut.result()
        except BenchmarkError:
            raise
        except Exception as exc:  # noqa: BLE001 -- KilledWorker after the allowed retries, or a worker-side error
            yield crash_record(t, f"{type(exc).__name__}: {_one_line(exc)}")


def run_benchmark(factory: ProblemFactory, configs: Sequence[PlannerConfig], request: BenchmarkRequest, *,
                  workers: int = 0, client: Any = None,
                  progress: Callable[[RunRecord], None] | None = None) -> BenchmarkResult:
    """Run a benchmark campaign.

    Parameters
    ----------
    factory:
        Picklable callable returning a fresh :class:`BenchmarkProblem` (called in the worker for
        every solve).
    configs:
        The planner configurations.
    request:
        Limits and rules.
    workers:
        0: run in this process; ``K >= 1``: K worker processes (a run that kills its process is
        recorded as Crash). Parallel runs share cores and memory bandwidth: times are then only
        comparable within one campaign.
    client:
        A ``distributed.Client``: run every run as a Dask task instead (``workers`` ignored); lost
        workers' tasks are retried by Dask, a run that keeps killing workers is recorded as Crash.
    progress:
        Called with every finished :class:`RunRecord` (e.g. to advance a progress bar).

    Raises
    ------
    BenchmarkError
        For an unknown planner name or parameter, before any run starts.
    """
    if not configs:
        raise BenchmarkError("configs: at least one planner is needed, got none")
    if not isinstance(workers, int) or workers < 0:
        raise BenchmarkError(f"workers: must be a non-negative integer, got {workers!r}")
    start = _dt.datetime.now(_dt.timezone.utc).replace(tzinfo=None)
    t0 = time.perf_counter()
    infos = describe_planners(factory, configs)
    probe = factory()
    tasks = make_tasks(factory, infos, request)
    if client is not None:
        stream: Iterable[RunRecord] = _dask(tasks, client)
    elif workers == 0:
        stream = _inline(tasks)
    else:
        stream = _processes(tasks, workers)
    records: list[RunRecord] = []
    for rec in stream:
        records.append(rec)
        if progress is not None:
            progress(rec)
    records.sort(key=lambda r: (r.config_index, r.run))
    rules = ("Harness: ompl_planners.benchmark. Each run: a first-solution solve (objective cost threshold "
             "infinite) and an anytime solve, each on a fresh problem with the run's seed; time = wall time "
             "of planner.solve; memory = resident-set growth [MB].")
    return BenchmarkResult(request=request, planners=infos, records=records, host=socket.gethostname(),
                           start_time=start, total_time=time.perf_counter() - t0,
                           setup_info=(probe.setup_info + "\n" + rules).strip(), cpu_info=cpu_info(),
                           experiment_properties=dict(probe.experiment_properties))


# ============================================================================ summaries
@dataclass(frozen=True)
class PlannerSummary:
    """Per-configuration statistics of a campaign (medians and inter-quartile ranges over runs).

    Attributes
    ----------
    name:
        Configuration name.
    runs, exact, crashes:
        Runs, runs with an exact solution in the main solve, crashed runs.
    first_found:
        Runs whose first-solution solve found an exact solution (``None`` without that solve).
    success_rate:
        ``exact / runs``.
    ttfs, cost, clearance, time, smoothed_length, iterations:
        ``(median, q25, q75)`` of time to first solution [s], best cost, min formation clearance [m]
        (of exact solutions), solve time [s], smoothed length and iterations, over the runs that
        have the value (``nan`` when none has).
    """

    name: str
    runs: int
    exact: int
    crashes: int
    first_found: int | None
    success_rate: float
    ttfs: tuple[float, float, float]
    cost: tuple[float, float, float]
    clearance: tuple[float, float, float]
    time: tuple[float, float, float]
    smoothed_length: tuple[float, float, float]
    iterations: tuple[float, float, float]


def _quartiles(x: np.ndarray) -> tuple[float, float, float]:
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return (math.nan, math.nan, math.nan)
    q25, med, q75 = np.percentile(x, [25, 50, 75])
    return (float(med), float(q25), float(q75))


def summarize(result: BenchmarkResult) -> list[PlannerSummary]:
    """Statistics per configuration (see :class:`PlannerSummary`)."""
    out = []
    for i, info in enumerate(result.planners):
        runs = result.runs_of(i)
        exact = sum(1 for r in runs if r.status == "EXACT_SOLUTION" and r.values.get("solved")
                    and not r.values.get("approximate solution"))
        crashes = sum(1 for r in runs if r.status == "CRASH")
        ff = sum(1 for r in runs if r.values.get("first solution found")) if result.request.first_solution else None
        cost = result.column(i, "best cost")
        clearance = np.where(np.isfinite(cost), result.column(i, "min formation clearance"), np.nan)  # exact paths
        out.append(PlannerSummary(
            name=info.name, runs=len(runs), exact=exact, crashes=crashes, first_found=ff,
            success_rate=exact / len(runs) if runs else math.nan,
            ttfs=_quartiles(result.column(i, "time to first solution")), cost=_quartiles(cost),
            clearance=_quartiles(clearance),
            time=_quartiles(result.column(i, "time")),
            smoothed_length=_quartiles(result.column(i, "smoothed length")),
            iterations=_quartiles(result.column(i, "iterations"))))
    return out
