"""Where the runs of a campaign execute, and the campaign that collects them.

Runs execute in this process, in worker processes (a run whose process dies is retried alone, then
recorded as Crash), or on Dask workers. :func:`run_benchmark` checks the configurations
(:func:`check_planners`), lays out the runs (:func:`make_tasks`), streams them through one of those
executors and gathers the records into a :class:`~ompl_planners.benchmark.result.BenchmarkResult`.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import datetime as _dt
import multiprocessing
import os
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from ompl import util as ou

from ompl_planners.benchmark.config import BenchmarkError, BenchmarkRequest, PlannerConfig, ProblemFactory, task_seed
from ompl_planners.benchmark.logformat import RUN_PROPERTIES, STATUS_TYPES, cpu_info, one_line
from ompl_planners.benchmark.result import BenchmarkResult, PlannerInfo, RunRecord
from ompl_planners.benchmark.run import RunTask, build_planner, planner_settings, run_task, stop_running_solve
from ompl_planners.stock import prepare_planner


def crash_record(task: RunTask, why: str) -> RunRecord:
    """The record of a run whose process died or whose worker was lost for good.

    Parameters
    ----------
    task:
        The run that was lost.
    why:
        One line saying what happened (the record's ``error``).
    """
    values: dict[str, Any] = {k: None for k in RUN_PROPERTIES}
    values.update(seed=task.seed, status=STATUS_TYPES.index("CRASH"), solved=False)
    if task.request.first_solution:
        values["first solution found"] = False
    return RunRecord(task.config_index, task.run, task.seed, values, why, "")


def check_planners(factory: ProblemFactory, configs: Sequence[PlannerConfig]) -> list[PlannerInfo]:
    """Build every configuration once on a problem from ``factory``, before a campaign starts: checks
    the names and parameters, and reads each one's name and settings for the log.

    Parameters
    ----------
    factory:
        Builds a fresh problem (called once per configuration).
    configs:
        The planner configurations of the campaign.

    Returns
    -------
    list of PlannerInfo
        One per configuration, in order.

    Raises
    ------
    BenchmarkError
        For an unknown planner name (listing the valid names), parameter, or a duplicate label.
    """
    infos: list[PlannerInfo] = []
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_WARN)
    try:
        infos = [_build_info(factory, cfg) for cfg in configs]
    finally:
        ou.setLogLevel(level)
    seen: set[str] = set()
    for info in infos:
        if info.name in seen:
            raise BenchmarkError(f"two planner configurations are both named {info.name!r}; give one a label")
        seen.add(info.name)
    return infos


def _build_info(factory: ProblemFactory, cfg: PlannerConfig) -> PlannerInfo:
    problem = factory()
    planner = build_planner(cfg, problem, seed=1)
    problem.setup.setPlanner(planner)
    ran_with = ""
    with contextlib.suppress(Exception):  # a planner failing setup() crashes its runs, not the campaign
        ran_with = prepare_planner(planner, problem.setup.getProblemDefinition())
        problem.setup.setup()
    name = cfg.label or (planner.getName() if not cfg.params else
                         planner.getName() + "[" + ",".join(f"{k}={v}" for k, v in cfg.params) + "]")
    settings = planner_settings(planner)
    if ran_with:
        settings["ran_with"] = ran_with  # what prepare_planner changed for this problem (the log says it)
    return PlannerInfo(cfg, name, settings)


def make_tasks(factory: ProblemFactory, infos: Sequence[PlannerInfo], request: BenchmarkRequest, *,
               end_campaign_on_hang: bool = False, dump_dir: str | None = None) -> list[RunTask]:
    """All runs of a campaign, run-major (run 0 of every planner, then run 1, ...), so that slow
    drifts of the machine spread over all planners alike.

    Parameters
    ----------
    factory:
        Builds a fresh problem for every solve (in the worker that runs it).
    infos:
        The configurations as :func:`check_planners` built them (their log names seed the runs).
    request:
        The campaign: number of runs, base seed, limits and rules.
    end_campaign_on_hang, dump_dir:
        As :class:`RunTask`'s fields: let the hang watchdog end the worker, and where it writes the traceback.
    """
    return [RunTask(factory, info.config, i, r, task_seed(request.seed, info.name, r), request, os.getpid(),
                    end_campaign_on_hang, dump_dir)
            for r in range(request.runs) for i, info in enumerate(infos)]


class _Signals:
    """SIGINT and SIGTERM while runs execute in this process: the running solve is terminated first
    (:func:`~ompl_planners.benchmark.run.stop_running_solve`), then the handler that was in place runs
    (Python's raises ``KeyboardInterrupt``; a caller's may raise its own).

    The exception a handler raises surfaces wherever the main thread is, possibly inside a callback
    whose caller loses it. :meth:`check` after every run raises it again, so a signal always ends the
    campaign within one (terminated) solve, and the run it cut short is not recorded.
    """

    NAMES = ("SIGINT", "SIGTERM")

    def __init__(self) -> None:
        self.caught: int | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            for name in self.NAMES:
                num = int(getattr(signal, name))
                self._previous[num] = signal.signal(num, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        for num, old in self._previous.items():
            signal.signal(num, old)
        self._previous.clear()

    def _handle(self, signum: int, frame: Any) -> None:
        self.caught = signum
        stop_running_solve()
        self._forward(signum, frame)

    def _forward(self, signum: int, frame: Any) -> None:
        old = self._previous.get(signum)
        if callable(old):
            old(signum, frame)
        elif old == signal.SIG_DFL:  # the default action (SIGTERM: end the process)
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)

    def check(self) -> None:
        """Raise the caught signal's exception again (when the first one was lost)."""
        if self.caught is not None:
            self._forward(self.caught, None)


def _inline(tasks: Sequence[RunTask]) -> Iterator[RunRecord]:
    with _Signals() as signals:
        for t in tasks:
            rec = run_task(t)
            signals.check()
            yield rec


def _worker_init() -> None:
    # Ctrl-C reaches every process of the terminal's group: the campaign's process ends the workers
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _pool(workers: int) -> cf.ProcessPoolExecutor:
    ctx = multiprocessing.get_context("spawn")  # fork would copy OMPL's threads and locks mid-state
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init)


def _end_pool(pool: cf.ProcessPoolExecutor, kill: bool) -> None:
    """Shut ``pool`` down; with ``kill`` its workers are killed first (runs still going are lost)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())  # no public way before Python 3.14
    if kill:
        for proc in procs:
            with contextlib.suppress(Exception):
                proc.kill()
    pool.shutdown(wait=True, cancel_futures=True)
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.join(1.0)  # reaped: no zombie left behind


def _processes(tasks: Sequence[RunTask], workers: int) -> Iterator[RunRecord]:
    suspects: list[RunTask] = []
    pool = _pool(workers)
    finished = False
    try:
        futures = {pool.submit(run_task, t): t for t in tasks}
        for fut in cf.as_completed(futures):
            t = futures[fut]
            try:
                rec = fut.result()
            except cf.process.BrokenProcessPool:
                suspects.append(t)
                continue
            except BenchmarkError:
                raise
            except Exception as exc:  # noqa: BLE001 -- unpicklable result or similar: the run crashed
                rec = crash_record(t, f"{type(exc).__name__}: {one_line(exc)}")
            yield rec
        finished = True
    finally:
        _end_pool(pool, kill=not finished)
    # a dead process breaks the whole pool and fails every unfinished run: rerun them one at a time
    # in one fresh worker; the run during which that worker dies again is the culprit
    solo = None
    finished = False
    try:
        for t in suspects:
            if solo is None:
                solo = _pool(1)
            try:
                rec = solo.submit(run_task, t).result()
            except cf.process.BrokenProcessPool:
                _end_pool(solo, kill=True)
                solo = None
                rec = crash_record(t, "the worker process died during this run, and again when it ran alone: "
                                      "killed, or a hung solve that no signal could interrupt, ended by the watchdog")
            yield rec
        finished = True
    finally:
        if solo is not None:
            _end_pool(solo, kill=not finished)


def _dask(tasks: Sequence[RunTask], client: Any) -> Iterator[RunRecord]:
    from distributed import as_completed  # here: Dask is an optional dependency (the 'cluster' extra)

    futures = client.map(run_task, list(tasks), pure=False)
    index = {f.key: t for f, t in zip(futures, tasks)}
    try:
        for fut in as_completed(futures):
            t = index[fut.key]
            try:
                rec = fut.result()
            except BenchmarkError:
                raise
            except Exception as exc:  # noqa: BLE001 -- KilledWorker after the allowed retries, or a worker-side error
                rec = crash_record(t, f"{type(exc).__name__}: {one_line(exc)}")
            yield rec
    finally:
        with contextlib.suppress(Exception):
            client.cancel(futures)


class BenchmarkInterrupted(Exception):  # noqa: N818 -- it is not an error: the user stopped the campaign
    """A campaign stopped before its end (``KeyboardInterrupt``, or a signal the caller turned into one).

    Attributes
    ----------
    result:
        The :class:`~ompl_planners.benchmark.result.BenchmarkResult` of the runs that finished.
    """

    def __init__(self, result: BenchmarkResult) -> None:
        super().__init__(f"interrupted after {len(result.records)} of "
                         f"{len(result.planners) * result.request.runs} runs")
        self.result = result


def run_benchmark(factory: ProblemFactory, configs: Sequence[PlannerConfig], request: BenchmarkRequest, *,
                  workers: int = 0, client: Any = None,
                  progress: Callable[[RunRecord], None] | None = None,
                  end_campaign_on_hang: bool = False, dump_dir: str | None = None) -> BenchmarkResult:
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
        Called with every finished :class:`RunRecord` as it finishes (a progress bar, a journal on disk).
    end_campaign_on_hang:
        With ``workers=0``: a hung solve that no signal can interrupt (a deadlock holding the GIL) ends
        this process (see :class:`~ompl_planners.benchmark.run.RunTask`). Off by default: a hung solve
        that still runs Python is interrupted either way.
    dump_dir:
        Where the watchdog writes the traceback of a solve it ended by ending its process.

    Raises
    ------
    BenchmarkError
        For an unknown planner name or parameter, before any run starts.
    BenchmarkInterrupted
        On ``KeyboardInterrupt``: the workers are ended, and the exception carries the finished runs.
    """
    if not configs:
        raise BenchmarkError("configs: at least one planner is needed, got none")
    if not isinstance(workers, int) or workers < 0:
        raise BenchmarkError(f"workers: must be a non-negative integer, got {workers!r}")
    start = _dt.datetime.now(_dt.timezone.utc).replace(tzinfo=None)
    t0 = time.perf_counter()
    infos = check_planners(factory, configs)
    probe = factory()
    tasks = make_tasks(factory, infos, request, end_campaign_on_hang=end_campaign_on_hang, dump_dir=dump_dir)
    if client is not None:
        stream: Iterator[RunRecord] = _dask(tasks, client)
    elif workers == 0:
        stream = _inline(tasks)
    else:
        stream = _processes(tasks, workers)
    records: list[RunRecord] = []
    setup_info = (probe.setup_info + "\n" + _RULES).strip()
    properties = dict(probe.experiment_properties)
    del probe

    def result() -> BenchmarkResult:
        return BenchmarkResult(request=request, planners=infos,
                               records=sorted(records, key=lambda r: (r.config_index, r.run)),
                               host=socket.gethostname(), start_time=start, total_time=time.perf_counter() - t0,
                               setup_info=setup_info, cpu_info=cpu_info(), experiment_properties=properties)

    try:
        for rec in stream:
            records.append(rec)
            if progress is not None:
                progress(rec)
    except KeyboardInterrupt:
        stream.close()  # ends the workers before the interrupt goes on
        raise BenchmarkInterrupted(result()) from None
    finally:
        stream.close()
    return result()


_RULES = ("Harness: ompl_planners.benchmark. Each run: a first-solution solve (objective cost threshold infinite) and "
          "an anytime solve, each on a fresh problem with the run's seed; time = wall time of planner.solve; memory = "
          "resident-set growth [MB]; progress (time, best cost, iterations) sampled every 0.05 s during the anytime "
          "solve. Stock planners run with the settings prepare_planner gives them on this problem (common "
          "property ran_with), PRM/PRM* with their goal milestones primed before the clock starts.")
