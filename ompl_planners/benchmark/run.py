"""One run: how a configuration's planner is built, and the run's two solves, each on a fresh problem
under the time and memory limits, measured as OMPL's benchmark log records them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import faulthandler
import math
import os
import re
import resource
import signal
import socket
import threading
import time
import traceback
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from ompl_planners.adapters import clearances
from ompl_planners.apfrrtstar.planner import APFRRTstar
from ompl_planners.apfrrtstar.settings import APFRRTstarSettings
from ompl_planners.benchmark.config import (
    BenchmarkError,
    BenchmarkProblem,
    BenchmarkRequest,
    PlannerConfig,
    ProblemFactory,
)
from ompl_planners.benchmark.logformat import RUN_PROPERTIES, STATUS_TYPES, one_line
from ompl_planners.benchmark.result import RunRecord
from ompl_planners.spaces import SpaceMetric, path_to_array
from ompl_planners.stock import make_planner, planner_names, planner_tree, prepare_planner, prime_planner, seed_ompl

#: The parameters a configuration can give our planners: the fields of their settings, but the seed
#: (the harness gives every run its own).
_APF_PARAMETERS = tuple(f.name for f in dataclasses.fields(APFRRTstarSettings) if f.name != "seed")


def _rss_mb() -> float:
    """Resident set size of this process [MB]."""
    with contextlib.suppress(OSError, ValueError, IndexError):
        pages = int(Path("/proc/self/statm").read_text().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class SolveHung(BaseException):  # noqa: N818 -- not an error of the planner's making: the watchdog's verdict
    """Raised in the solving thread by the hang watchdog (a ``BaseException``, so that a planner's own
    ``except Exception`` does not swallow it)."""


class _SolveWatch:
    """Watches one solve from a thread of its own, every ``period`` seconds: stops it when the process
    grows by more than ``limit`` MB (OMPL's memory rule), and samples its progress (OMPL's progress
    properties: time [s], best cost, iterations).

    The time limit is OMPL's own C++ ``timedPlannerTerminationCondition``: a Python termination
    function would be called from the helper threads of multi-threaded planners (PRM, PRM*) while
    ``solve`` holds the GIL, and deadlock. The memory rule runs in this thread instead and calls
    ``ptc.terminate()``. The bindings hold the GIL for the whole of a C++ ``solve``; this thread runs
    whenever the solve calls Python (every validity check of the problems here), so a planner whose
    checker is pure C++ is sampled only when its solve returns.
    """

    def __init__(self, ptc: ob.PlannerTerminationCondition, limit: float, planner: ob.Planner | None = None,
                 period: float = 0.05) -> None:
        self.ptc = ptc
        self.limit = _rss_mb() + limit
        self.period = period
        self.exceeded = False
        self.planner = planner
        self.progress: list[tuple[float, float | None, int | None]] = []
        self._t0 = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="benchmark-solve-watch", daemon=True)

    def _sample(self) -> None:
        t = time.perf_counter() - self._t0
        if self.progress and t <= self.progress[-1][0]:
            return
        self.progress.append((t, _best_cost(self.planner), _iterations(self.planner)))

    def _watch(self) -> None:
        while not self._stop.wait(self.period):
            if self.planner is not None:
                self._sample()
            if _rss_mb() > self.limit:
                self.exceeded = True
                self.ptc.terminate()
                return

    def __enter__(self) -> _SolveWatch:
        self._t0 = time.perf_counter()
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        self._thread.join()
        if self.planner is not None and exc[0] is None:
            self._sample()  # the state the solve ended in


def _best_cost(planner: ob.Planner) -> float | None:
    """The planner's best solution cost so far (ours: ``best_cost``; OMPL's: ``bestCost()``), or ``None``."""
    c = getattr(planner, "best_cost", None)
    if isinstance(c, float):
        return c if math.isfinite(c) else None
    fn = getattr(planner, "bestCost", None)
    if callable(fn):
        with contextlib.suppress(Exception):
            v = float(fn().value())
            return v if math.isfinite(v) else None
    return None


_ACTIVE: list[ob.PlannerTerminationCondition] = []


@contextlib.contextmanager
def _running(ptc: ob.PlannerTerminationCondition) -> Iterator[None]:
    """Make ``ptc`` the one :func:`stop_running_solve` ends while the block runs."""
    _ACTIVE.append(ptc)
    try:
        yield
    finally:
        _ACTIVE.remove(ptc)


def stop_running_solve() -> None:
    """Terminate the termination condition of the solve running in this process, if one runs.

    Safe from a signal handler: ``terminate`` only sets a flag that the planner polls. The
    in-process executor calls it on SIGINT and SIGTERM so that a solve ends promptly even when the
    exception the signal raises is lost inside a planner's or a binding's callback.
    """
    for ptc in list(_ACTIVE):
        ptc.terminate()


class _HangWatch:
    """Ends a solve still running ``limit`` seconds after it started.

    Three stages. At ``limit``, when the solve runs on the main thread, ``SIGALRM`` terminates its
    termination condition (a solve that merely missed it stops). Half a ``grace`` later, when
    ``interrupt`` allows it, the same signal raises :class:`SolveHung` in the solving thread: a solve
    that ignores its termination condition but still runs Python (a Python planner, a Python checker
    called by a C++ planner) unwinds, and the run is recorded as crashed with one line; the process and
    the campaign go on. ``grace`` seconds after ``limit``, when ``end_process`` is set, the process is
    ended from :func:`faulthandler.dump_traceback_later`, whose watchdog is a C thread: it fires even
    when the solve deadlocked holding the GIL (a C++ deadlock no Python code can interrupt); its
    traceback goes to ``dump`` (a file), not to the terminal. Only for a process of its own to lose (a
    worker), or when the caller asks for it.

    ``interrupt`` must be off for PRM and PRM*: an exception leaving their ``solve`` while their solution
    thread runs destroys a joinable ``std::thread``, and the C++ runtime aborts the process.
    """

    def __init__(self, limit: float, grace: float, end_process: bool, dump: str | None = None,
                 ptc: ob.PlannerTerminationCondition | None = None, interrupt: bool = True) -> None:
        self.limit = limit
        self.grace = grace
        self.end_process = end_process
        self.dump = dump
        self.ptc = ptc
        self.interrupt = interrupt
        self._soft = False
        self._stage = 0
        self._old: Any = None
        self._file: Any = None

    def _fire(self, signum: int, frame: Any) -> None:
        self._stage += 1
        if self._stage == 1:
            if self.ptc is not None:
                self.ptc.terminate()
            if self.interrupt:
                signal.setitimer(signal.ITIMER_REAL, 0.5 * self.grace)
            return
        raise SolveHung(f"hung: still running {self.limit + 0.5 * self.grace:.3g} s after it started, ended by "
                        "the watchdog")

    def __enter__(self) -> _HangWatch:
        self._soft = threading.current_thread() is threading.main_thread()
        if self._soft:
            self._old = signal.signal(signal.SIGALRM, self._fire)
            signal.setitimer(signal.ITIMER_REAL, self.limit)
        if self.end_process:
            self._file = open(self.dump or os.devnull, "a")  # noqa: SIM115 -- open while the watchdog is armed
            faulthandler.dump_traceback_later(self.limit + self.grace, exit=True, file=self._file)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.end_process:
            faulthandler.cancel_dump_traceback_later()
            self._file.close()
            if self.dump is not None:
                with contextlib.suppress(OSError):
                    if os.path.getsize(self.dump) == 0:
                        os.remove(self.dump)  # nothing to keep: the solve ended in time
        if self._soft:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            signal.signal(signal.SIGALRM, self._old)


def _snake(name: str) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


def _setters(planner: ob.Planner) -> dict[str, str]:
    return {_snake(a[3:]): a for a in dir(planner) if a.startswith("set") and len(a) > 3 and a[3].isupper()}


def _apply_param(planner: ob.Planner, key: str, value: Any) -> None:
    if isinstance(planner, APFRRTstar):  # ours: a settings field, checked by the settings
        if key in _APF_PARAMETERS:
            planner.configure(**{key: value})
            return
        if key == "seed":
            raise BenchmarkError(f"planner {planner.getName()} has no parameter 'seed': every run gets its own seed "
                                 "from the request's")
        known = sorted(_APF_PARAMETERS)
    else:
        setters = _setters(planner)
        if key in setters and key not in ("name", "problem_definition"):
            getattr(planner, setters[key])(value)
            return
        known = sorted(set(setters) - {"name", "problem_definition"})
    raise BenchmarkError(f"planner {planner.getName()} has no parameter {key!r}; its parameters: {', '.join(known)}")


def build_planner(config: PlannerConfig, problem: BenchmarkProblem, seed: int | None) -> ob.Planner:
    """Build ``config``'s planner on ``problem``: the problem's shared options (``range``,
    ``goal_bias``), for our planners also its ``apf_options``, then the configuration's overrides.

    A stock planner takes the parameters its OMPL setters name (``rewire_factor`` ->
    ``setRewireFactor``); ours take the fields of :class:`~ompl_planners.APFRRTstarSettings` but
    ``seed``, checked by the settings.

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
            raise BenchmarkError(f"unknown planner {config.name!r}; valid names: "
                                 f"{', '.join(planner_names())}") from None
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
    dataclass, for stock planners every value a ``get``/``set`` pair exposes (read quietly).

    Parameters
    ----------
    planner:
        A built planner (ours or a stock one).
    """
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
    return STATUS_TYPES.index(name) if name in STATUS_TYPES else 0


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


@dataclass(frozen=True)
class SolveResult:
    """What one solve measured.

    Attributes
    ----------
    values:
        ``{property: value}`` for names of :data:`RUN_PROPERTIES`.
    error:
        What went wrong (one line), or ``None``.
    progress:
        ``(time [s], best cost or None, iterations or None)`` samples taken during the solve, for the
        log's progress section (empty when not sampled).
    """

    values: dict[str, Any]
    error: str | None
    progress: tuple[tuple[float, float | None, int | None], ...] = ()


def solve_once(problem: BenchmarkProblem, config: PlannerConfig, seed: int, request: BenchmarkRequest,
               first_solution: bool, measure_path: bool = True, end_process: bool = False,
               dump: str | None = None, progress: bool = False) -> SolveResult:
    """One timed solve of ``config`` on a fresh ``problem`` (the rules are :mod:`ompl_planners.benchmark`'s).

    The planner is made fit for the problem (:func:`~ompl_planners.prepare_planner`) and PRM's goals
    primed (:func:`~ompl_planners.prime_planner`) before the clock starts.

    Parameters
    ----------
    problem:
        A fresh problem from the campaign's factory.
    config:
        The planner configuration.
    seed:
        The run's seed: seeds OMPL's global generator and the planner.
    request:
        The limits and rules (time and memory limits, what to record).
    first_solution:
        Set the objective's cost threshold to infinity (the planner returns at its first exact solution).
    measure_path:
        Measure the solution's clearance, strict re-check and smoothing.
    end_process:
        Let the hang watchdog end this process when the solve cannot be interrupted.
    dump:
        Where the watchdog writes the traceback before it ends the process.
    progress:
        Sample the planner's progress (time, best cost, iterations) during the solve.
    """
    ss = problem.setup
    si = ss.getSpaceInformation()
    pdef = ss.getProblemDefinition()
    if first_solution:
        problem.objective.setCostThreshold(ob.Cost(math.inf))
    seed_ompl(seed)
    planner = build_planner(config, problem, seed)
    ss.setPlanner(planner)
    values: dict[str, Any] = {"seed": seed}
    error = None
    try:
        prepare_planner(planner, pdef)
        ss.setup()
        prime_planner(planner)
    except Exception as exc:  # noqa: BLE001 -- a planner failing its setup is a crashed run
        error = f"setup: {type(exc).__name__}: {one_line(exc)}"
    status = STATUS_TYPES.index("CRASH")
    mem0 = _rss_mb()
    ptc = ob.timedPlannerTerminationCondition(float(request.time_limit))
    samples: tuple = ()
    t0 = time.perf_counter()
    if error is None:
        watch = _SolveWatch(ptc, request.memory_limit, planner if progress else None)
        try:
            with _HangWatch(1.25 * request.time_limit, request.hang_grace, end_process, dump, ptc,
                            interrupt=not isinstance(planner, (og.PRM, og.PRMstar))), watch, _running(ptc):
                status = _status_index(planner.solve(ptc))
        except SolveHung as exc:
            error = str(exc)
        except Exception as exc:  # noqa: BLE001 -- recorded as status Crash, the campaign goes on
            error = f"{type(exc).__name__}: {one_line(exc)}"
        samples = tuple(watch.progress)
    values["time"] = time.perf_counter() - t0 if not (error or "").startswith("setup:") else None
    values["memory"] = max(0.0, _rss_mb() - mem0)
    if error is None and getattr(planner, "status", None) == "CRASH" and getattr(planner, "last_error", None):
        error = one_line(str(planner.last_error).strip().splitlines()[-1])
    values["status"] = status
    values["iterations"] = _iterations(planner)
    tree = planner_tree(planner, si, problem.metric)
    values["graph states"], values["graph motions"] = (None, None) if tree is None else (len(tree.states),
                                                                                           tree.num_motions)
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
            values["solution clearance"] = float(np.min(clearances(problem.checker, path)))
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
                    error = error or f"smoother: {type(exc).__name__}: {one_line(exc)}"
    return SolveResult(values, error, samples)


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
        process of its own to lose: a hung solve that no signal can interrupt then ends it
        (``BenchmarkRequest.hang_grace``).
    end_campaign_on_hang:
        Let the watchdog end the campaign's own process too (a command line that keeps every finished
        run on disk may; a library caller's process is never ended unasked).
    dump_dir:
        Directory for the tracebacks of solves the watchdog ended by ending their process (a file per
        run); ``None`` or a directory this machine does not have: they are dropped.
    """

    factory: ProblemFactory
    config: PlannerConfig
    config_index: int
    run: int
    seed: int
    request: BenchmarkRequest
    origin_pid: int = 0
    end_campaign_on_hang: bool = False
    dump_dir: str | None = None

    @property
    def isolated(self) -> bool:
        """True when running in a process other than the campaign's (never end the campaign itself)."""
        return self.origin_pid != 0 and os.getpid() != self.origin_pid

    def _dump(self) -> str | None:
        if self.dump_dir is None or not os.path.isdir(self.dump_dir):
            return None
        return os.path.join(self.dump_dir, f"hang-{self.config_index}-run{self.run}.txt")


def run_task(task: RunTask) -> RunRecord:
    """Do one run: the first-solution solve, then the anytime solve, each on a fresh problem.

    Never raises for a planner's failure: a crash becomes ``status`` = Crash with the message in
    :attr:`RunRecord.error`.

    Parameters
    ----------
    task:
        The run: its problem factory, configuration, seed and the campaign's request.
    """
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_ERROR)  # OMPL's per-solve "Info:" and repeated warnings would flood the console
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
    progress: tuple = ()
    watch = {"end_process": task.isolated or task.end_campaign_on_hang, "dump": task._dump()}
    try:
        if req.first_solution:
            first = solve_once(task.factory(), task.config, task.seed, req, True, measure_path=not req.anytime,
                               progress=not req.anytime, **watch)
            progress = first.progress
            v = first.values
            found = bool(v["solved"]) and not v["approximate solution"]
            values["first solution found"] = found
            values["time to first solution"] = v["time"] if found else None
            values["first solution cost"] = v["best cost"] if found else None
            values["first solution length"] = v["solution length"] if found else None
            values["first solution iterations"] = v["iterations"] if found else None
            first_crashed = v["status"] == STATUS_TYPES.index("CRASH")
            if first.error:
                errors.append(f"first-solution solve: {first.error}")
            if not req.anytime:
                values.update({k: x for k, x in v.items() if k in RUN_PROPERTIES})
        if req.anytime:
            anytime = solve_once(task.factory(), task.config, task.seed, req, False, progress=True, **watch)
            progress = anytime.progress
            values.update({k: x for k, x in anytime.values.items() if k in RUN_PROPERTIES})
            if anytime.error:
                errors.append(f"anytime solve: {anytime.error}")
    except BenchmarkError:
        raise
    except Exception as exc:  # noqa: BLE001 -- building the problem or measuring failed: a crashed run
        errors.append(f"{type(exc).__name__}: {one_line(exc)} ({one_line(traceback.format_exc().splitlines()[-3])})")
        values["status"] = STATUS_TYPES.index("CRASH")
        values["solved"] = values.get("solved") or False
    if first_crashed:  # a crash in either solve makes the run a crashed run
        values["status"] = STATUS_TYPES.index("CRASH")
    host = socket.gethostname()
    return RunRecord(task.config_index, task.run, task.seed, values, "; ".join(errors) or None, host,
                     f"{host}:{os.getpid()}", progress)
