"""No input crashes a command, no interrupt loses work, no path escapes.

One parametrised test per group of hostile input (numbers that would reach FCL, file-system
problems, interrupts and ``--force``, paths chosen by a scenario, what ``check`` must catch, resource
limits, a closed stdout), with the exact cases that once crashed or misbehaved and generated ones.
Each command runs in a forked child (a crash would otherwise take the test run with it), and every
case asserts exit code 2, one line on stderr that names the key or the option, no traceback, and
nothing changed on disk beyond what the command promises.
"""

from __future__ import annotations

import contextlib
import copy
import ctypes
import io
import math
import os
import signal
import stat
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import fcl
import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from formplan.cli import build_parser, main
from formplan.commands._output import OutputError, OutputExistsError, check_output_file, staged_output
from formplan.errors import FormplanError, ScenarioError
from formplan.geometry import world as world_module
from formplan.scenario import scenario_from_dict
from formplan.scenario.spec import MAX_GRID_CELLS, MAX_LENGTH, MAX_OBSTACLES

import formplan.mission  # noqa: F401  (imported once here, so every forked command inherits it)
import formplan.planning  # noqa: F401
import formplan.report  # noqa: F401
import ompl_planners.benchmark  # noqa: F401

DATA = Path(__file__).parent / "data"
MINI = yaml.safe_load((DATA / "mini.yaml").read_text())


# ----------------------------------------------------------------------------- running a command
@dataclass
class Ran:
    code: int
    out: str
    err: str

    @property
    def lines(self) -> list[str]:
        return [ln for ln in self.err.splitlines() if ln.strip()]


def _drop_file_privileges() -> None:
    """As root, drop CAP_DAC_OVERRIDE / CAP_DAC_READ_SEARCH so file permissions apply (Linux capset)."""

    class Header(ctypes.Structure):
        _fields_ = [("version", ctypes.c_uint32), ("pid", ctypes.c_int)]

    class Data(ctypes.Structure):
        _fields_ = [("effective", ctypes.c_uint32), ("permitted", ctypes.c_uint32), ("inheritable", ctypes.c_uint32)]

    libc = ctypes.CDLL(None, use_errno=True)
    header, data = Header(0x20080522, 0), (Data * 2)()
    if libc.capget(ctypes.byref(header), data) != 0:
        raise OSError(ctypes.get_errno(), "capget")
    keep = ~((1 << 1) | (1 << 2)) & 0xFFFFFFFF
    data[0].effective &= keep
    data[0].permitted &= keep
    if libc.capset(ctypes.byref(header), data) != 0:
        raise OSError(ctypes.get_errno(), "capset")


def cli(argv: list[str], cwd: Path, *, unprivileged: bool = False, closed_stdout: bool = False,
        before=None, timeout: float = 60.0) -> Ran:
    """``formplan ARGV`` in a forked child in ``cwd``: its exit code, stdout and stderr.

    ``before()`` runs in the child first (to make a stage fail); ``unprivileged`` makes file
    permissions apply even as root; ``closed_stdout`` gives it a pipe whose reader has gone.
    """
    out, err = cwd / ".stdout", cwd / ".stderr"
    pid = os.fork()
    if pid == 0:  # the child: become the command
        code = 70
        try:
            os.chdir(cwd)
            fo = os.open(out, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
            if closed_stdout:
                r, fo = os.pipe()
                os.close(r)
            os.dup2(fo, 1)
            os.dup2(os.open(err, os.O_WRONLY | os.O_CREAT | os.O_TRUNC), 2)
            sys.stdout = open(1, "w", closefd=False)  # pytest's capture replaced the Python-level streams
            sys.stderr = open(2, "w", closefd=False)
            if unprivileged and os.geteuid() == 0:
                _drop_file_privileges()
            if before is not None:
                before()
            try:
                code = main(argv)
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 1
            except BaseException:
                import traceback

                traceback.print_exc()
                code = 1
            try:
                sys.stdout.flush()
            except BaseException:
                import traceback

                traceback.print_exc()
            sys.stderr.flush()
        finally:
            os._exit(code & 0xFF)
    t0 = time.monotonic()
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() - t0 > timeout:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            pytest.fail(f"formplan {' '.join(argv)} hung for {timeout} s")
        time.sleep(0.005)
    assert not os.WIFSIGNALED(status), f"formplan {' '.join(argv)} died of signal {os.WTERMSIG(status)}"
    ran = Ran(os.WEXITSTATUS(status), out.read_text(errors="replace") if out.exists() else "",
              err.read_text(errors="replace"))
    for p in (out, err):
        p.unlink(missing_ok=True)
    return ran


def snapshot(root: Path) -> dict[str, tuple[int, int, int]]:
    """Every path under ``root`` with its size, mtime and mode."""
    out = {}
    for p in root.rglob("*"):
        st_ = p.lstat()
        out[str(p.relative_to(root))] = (st_.st_size if not stat.S_ISDIR(st_.st_mode) else -1, st_.st_mtime_ns,
                                         st_.st_mode)
    return out


def rejected(argv: list[str], cwd: Path, *words: str, **kw) -> Ran:
    """Run ``argv`` and assert the bad-input contract: exit 2, one line naming ``words``, no traceback,
    nothing on disk changed."""
    before = snapshot(cwd)
    ran = cli(argv, cwd, **kw)
    assert "Traceback" not in ran.err, ran.err
    assert ran.code == 2, (ran.code, ran.err, ran.out[-500:])
    assert len(ran.lines) == 1, ran.err
    command = argv[0] if argv and not argv[0].startswith("-") else ""
    assert ran.lines[0].startswith(f"formplan {command}".rstrip() + ": error: "), ran.lines[0]
    for w in words:
        assert w.lower() in ran.lines[0].lower(), (w, ran.lines[0])
    assert snapshot(cwd) == before, "a rejected command changed the disk"
    return ran


def scenario(tmp: Path, file: str = "s.yaml", **changes) -> Path:
    """``mini.yaml`` with ``changes`` (``"control.dt": 0.5``; ``None`` removes the key) written to ``tmp/file``."""
    doc = copy.deepcopy(MINI)
    for key, value in changes.items():
        node, parts = doc, key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {}) if not p.isdigit() else node[int(p)]
        last = int(parts[-1]) if parts[-1].isdigit() else parts[-1]
        if value is None:
            node.pop(last, None)
        else:
            node[last] = value
    path = tmp / file
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def ros_map(tmp: Path, image: bytes | None = None, **meta) -> Path:
    """A scenario on a ROS map_server map (``m.yaml`` + ``m.pgm``, 34 m x 34 m) with ``meta`` changed."""
    m = {"image": "m.pgm", "resolution": 0.1, "origin": [0.0, 0.0, 0.0], "negate": 0, "occupied_thresh": 0.65}
    m.update(meta)
    (tmp / "m.yaml").write_text(yaml.safe_dump(m))
    if image is None:
        image = b"P5 340 340 255\n" + bytes([255]) * (340 * 340)
    (tmp / "m.pgm").write_bytes(image)
    doc = copy.deepcopy(MINI)
    doc["map"] = {"file": {"path": "m.yaml"}}
    (tmp / "s.yaml").write_text(yaml.safe_dump(doc))
    return tmp / "s.yaml"


# ----------------------------------------------------------------------------- 1. numbers and FCL
class _Guard:
    """Wrap FCL's constructors: every number handed to FCL must be finite and of plausible size."""

    LIMIT = 1e8  # the border slabs are ten map widths thick: 2e7 m at the largest map

    def __init__(self, monkeypatch) -> None:
        self.calls = 0
        for name in ("Box", "Cylinder", "Sphere", "Transform", "Convex"):
            monkeypatch.setattr(fcl, name, self._wrap(getattr(fcl, name)))
        guard = self

        class CheckedObject(fcl.CollisionObject):
            def setTranslation(self, t):  # noqa: N802  (FCL's name)
                guard.check("CollisionObject.setTranslation", t)
                return super().setTranslation(t)

        monkeypatch.setattr(fcl, "CollisionObject", CheckedObject)

    def check(self, what: str, *args) -> None:
        self.calls += 1
        for a in args:
            if isinstance(a, (int, float, np.ndarray, list, tuple)) and not isinstance(a, bool):
                v = np.asarray(a, dtype=float)
                assert np.all(np.isfinite(v)) and np.all(np.abs(v) <= self.LIMIT), f"FCL {what} got {a!r}"

    def _wrap(self, f):
        def checked(*args):
            self.check(f.__name__, *args)
            return f(*args)

        return checked


#: Every numeric key of the test scenario (lists: first and last entry).
def _numeric_keys(doc, path=""):
    if isinstance(doc, dict):
        return [k for key, v in doc.items() for k in _numeric_keys(v, f"{path}.{key}" if path else key)]
    if isinstance(doc, list):
        idx = range(len(doc)) if len(doc) <= 2 else (0, len(doc) - 1)
        return [k for i in idx for k in _numeric_keys(doc[i], f"{path}.{i}")]
    return [path] if isinstance(doc, (int, float)) and not isinstance(doc, bool) else []


_FULL = copy.deepcopy(MINI)
_FULL["map"]["obstacles"].append({"type": "polygon", "points": [[2, 30], [5, 30], [3, 32]]})
_FULL["mission"]["start"]["scale_y"] = 1.0
_FULL["mission"].update(heading_range=[-3.0, 3.0], scale_range=[0.5, 1.2], goal_tolerance=1.0, robot_margin=0.1)
_FULL["control"] = {"dt": 0.05, "control_dt": 0.1, "horizon": 20, "duration_max": 600.0, "v_max": 1.0}
_FULL["faults"] = {"seed": 0, "detection_delay": 0.5, "robot_loss": [{"robot": 6, "time": 1000.0}]}
KEYS = _numeric_keys(_FULL)

EXTREMES = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1e300, 1e154, -1e154, 1.0000001e6, 1e6, -1e6, 1e-300,
            -1e-300, 5e-324, 0.0, -0.0, 2.0**63, -2.0**63]


def _set(doc, key, value):
    node, parts = doc, key.split(".")
    for p in parts[:-1]:
        node = node[int(p)] if p.isdigit() else node[p]
    node[int(parts[-1]) if parts[-1].isdigit() else parts[-1]] = value


@settings(max_examples=80)
@given(st.lists(st.tuples(st.sampled_from(KEYS),
                          st.one_of(st.sampled_from(EXTREMES), st.floats(), st.integers(-2**70, 2**70))),
                min_size=1, max_size=3))
def test_no_input_reaches_fcl_unvalidated(changes):
    """Extreme numbers in every numeric scenario key: loading either refuses them with a
    ScenarioError that names a key, or builds a world and checker whose every FCL input is finite
    and in range; the start and goal checks through FCL then answer without crashing."""
    doc = copy.deepcopy(_FULL)
    for key, value in changes:
        _set(doc, key, value)
    with pytest.MonkeyPatch.context() as mp:
        guard = _Guard(mp)
        try:
            sc = scenario_from_dict(doc, check_poses=False)
        except ScenarioError as exc:
            assert exc.path or ":" in str(exc), str(exc)
            assert "\n" not in str(exc)
            return
        for which in ("start", "goal"):
            sc.checker.is_valid(sc.pose(which))
        assert guard.calls > 0


@pytest.mark.slow
@settings(max_examples=60)
@given(origin=st.lists(st.one_of(st.sampled_from(EXTREMES), st.floats()), min_size=2, max_size=3),
       resolution=st.one_of(st.sampled_from(EXTREMES), st.floats()))
def test_no_map_file_reaches_fcl_unvalidated(tmp_path_factory, origin, resolution):
    """A ROS map with any origin and resolution: refused in one line naming map.file, or loaded with
    every FCL input in range."""
    tmp = tmp_path_factory.mktemp("map")
    path = ros_map(tmp, b"P5 4 4 255\n" + bytes([0, 255, 255, 0]) * 4, origin=origin, resolution=resolution)
    with pytest.MonkeyPatch.context() as mp:
        _Guard(mp)
        try:
            scenario_from_dict(yaml.safe_load(path.read_text()), path=path, check_poses=False)
        except ScenarioError as exc:
            assert exc.path.startswith(("map.file", "mission", "formation", "radiation")), str(exc)
            assert "\n" not in str(exc)


EXACT_NUMBERS = [  # (changes, the key the message names); the first four crashed `check` inside FCL
    ({"formation.robot_radius": 1e308}, "formation.robot_radius"),
    ({"map.bounds": None, "map.size": [1e154, 1e154]}, "map.size"),
    ({"map.bounds": [[0, 1e300], [0, 34]]}, "map.bounds"),
    ({"map.obstacles.0.size": [1e300, 4]}, "map.obstacles[0].size"),
    ({"map.obstacles.1.center": [float("nan"), 0]}, "map.obstacles[1].center"),
    ({"mission.goal.position": [1e7, 3]}, "mission.goal.position"),
    ({"formation.robot_radius": 1e-6}, "formation.robot_radius"),
]


@pytest.mark.parametrize(("changes", "key"), EXACT_NUMBERS)
def test_extreme_numbers_are_one_line(tmp_path, changes, key):
    rejected(["check", str(scenario(tmp_path, **changes))], tmp_path, key)


@pytest.mark.parametrize(("meta", "words"), [
    ({"origin": [float("nan"), 0, 0]}, ["origin", "finite"]),
    ({"resolution": float("inf")}, ["resolution"]),
    ({"resolution": 1e154}, ["resolution"]),
    ({"occupied_thresh": float("nan")}, ["occupied_thresh"]),
    ({"negate": True}, ["negate"]),
])
def test_ros_map_numbers(tmp_path, meta, words):
    rejected(["check", str(ros_map(tmp_path, **meta))], tmp_path, "map.file", *words)


def test_ros_origin_written_as_yaml_nan(tmp_path):
    """``origin: [.nan, 0, 0]`` exactly as the issue wrote it (a YAML NaN, not a Python one)."""
    path = ros_map(tmp_path)
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.1\norigin: [.nan, 0, 0]\n")
    rejected(["check", str(path)], tmp_path, "map.file", "origin")


def test_checker_keeps_non_finite_poses_from_fcl(monkeypatch):
    """A pose of NaN or far off the map is invalid without FCL being asked."""
    sc = scenario_from_dict(copy.deepcopy(MINI), check_poses=False)
    checker = sc.checker
    guard = _Guard(monkeypatch)
    for bad in ([np.nan, 5, 0, 1], [1e300, 5, 0, 1], [5, 5, np.nan, 1], [5, 5, 0, np.inf]):
        assert checker.is_valid(np.array(bad)) is False
    assert guard.calls == 0


@pytest.mark.parametrize("build", [
    lambda: world_module.World(np.array([[0, np.nan], [0, 1]]), []),
    lambda: world_module.World(np.array([[0, 1e300], [0, 1]]), []),
    lambda: world_module.World(np.array([[0, 10.0], [0, 10]]), [world_module.Obstacle.box([5, 5], [np.inf, 1])]),
    lambda: world_module.World(np.array([[0, 10.0], [0, 10]]), [world_module.Obstacle.circle([5, 5], -1.0)]),
    lambda: world_module.Obstacle.polygon(np.array([[0, 0], [1, 0], [0, 1.0]]) * 1e300),
    lambda: world_module.World(np.array([[0, 10.0], [0, 10]]), []).fcl_distance([np.nan, 0], 0.1),
])
def test_world_api_rejects_what_fcl_cannot_take(build):
    with pytest.raises(ScenarioError) as info:
        build()
    assert "\n" not in str(info.value)


# ----------------------------------------------------------------------------- 2. the file system
def _writers(tmp: Path) -> dict[str, list[str]]:
    s = str(scenario(tmp))
    return {"plan": ["plan", s, "--time", "1"], "run": ["run", s, "--no-animation", "--quiet"],
            "table1": ["table1", "--runs", "1"], "bench": ["bench", s, "--runs", "1", "--planners", "rrtconnect"]}


def _replace_planning(monkeypatch, fn) -> None:
    """Put ``fn`` where ``plan`` and ``run`` call the planner."""
    import formplan.commands.plan
    import formplan.mission

    monkeypatch.setattr(formplan.commands.plan, "plan", fn)
    monkeypatch.setattr(formplan.mission, "plan_scenario", fn)


def _never_plan(*args, **kwargs):
    raise AssertionError("the command planned before finding out it cannot write")


@pytest.fixture
def no_planning(monkeypatch):
    """Fail any test that reaches the planner (the checks must come first)."""
    import formplan.mission
    from ompl_planners import benchmark

    _replace_planning(monkeypatch, _never_plan)
    monkeypatch.setattr(formplan.mission, "run_mission", _never_plan)
    monkeypatch.setattr(benchmark, "run_benchmark", _never_plan)


@pytest.mark.parametrize("command", ["plan", "run", "table1", "bench"])
@pytest.mark.parametrize(("out", "words"), [("/proc/x", ["--out /proc/x"]), ("/proc/x/y", ["--out /proc/x/y"]),
                                            ("f", ["--out f", "not a directory"]),
                                            ("f/sub", ["--out f/sub"]),
                                            ("ro/out", ["--out ro/out", "permission denied"])])
def test_unwritable_output_is_found_before_the_work(tmp_path, no_planning, command, out, words):
    (tmp_path / "f").write_text("keep me")
    (tmp_path / "ro").mkdir()
    (tmp_path / "ro").chmod(0o555)
    rejected(_writers(tmp_path)[command] + ["--out", out], tmp_path, *words, unprivileged=(out == "ro/out"))


@pytest.mark.parametrize(("save", "extra", "words"), [
    ("nodir/x.npz", [], ["--save nodir/x.npz", "does not exist"]),
    ("/proc/x.npz", [], ["--save /proc/x.npz"]),
    ("d.npz", [], ["--save d.npz", "directory"]),
    ("x.txt", [], ["--save x.txt", ".npz or .json"]),
    ("old.npz", [], ["--save old.npz", "--force"]),
    ("ro/x.npz", [], ["--save ro/x.npz", "permission denied"]),
])
def test_stress_save_is_checked_before_the_design(tmp_path, save, extra, words):
    (tmp_path / "d.npz").mkdir()
    (tmp_path / "old.npz").write_text("an earlier design")
    (tmp_path / "ro").mkdir()
    (tmp_path / "ro").chmod(0o555)
    rejected(["stress", str(scenario(tmp_path)), "--save", save, *extra], tmp_path, *words,
             unprivileged=save.startswith("ro/"))


def test_stress_save_force_overwrites(tmp_path):
    (tmp_path / "old.npz").write_text("an earlier design")
    ran = cli(["stress", str(scenario(tmp_path)), "--save", "old.npz", "--force"], tmp_path)
    assert ran.code == 0, ran.err
    with np.load(tmp_path / "old.npz") as z:
        assert z["omega"].shape == (7, 7)


def _into_directory(p: Path) -> None:
    p.unlink()
    p.mkdir()


@pytest.mark.parametrize(("make", "words"), [
    (lambda t: _into_directory(t / "m.yaml"), ["map.file", "is a directory"]),
    (lambda t: (t / "m.yaml").write_bytes(b"\xff\xfe bad"), ["map.file", "not utf-8"]),
    (lambda t: (t / "m.yaml").chmod(0), ["map.file", "permission denied"]),
    (lambda t: (t / "m.pgm").chmod(0), ["map.file", "permission denied"]),
    (lambda t: _into_directory(t / "m.pgm"), ["map.file", "is a directory"]),
    (lambda t: (t / "m.pgm").write_bytes(b"not an image"), ["map.file", "not an image"]),
])
def test_map_files_that_cannot_be_read(tmp_path, make, words):
    path = ros_map(tmp_path)
    make(tmp_path)
    rejected(["check", str(path)], tmp_path, *words, unprivileged=True)


@pytest.mark.parametrize(("make", "words"), [
    (_into_directory, ["is a directory"]),
    (lambda p: p.write_bytes(b"name: \xff\xfe"), ["not utf-8"]),
    (lambda p: p.chmod(0), ["permission denied"]),
])
def test_scenario_files_that_cannot_be_read(tmp_path, make, words):
    path = scenario(tmp_path)
    make(path)
    rejected(["check", str(path)], tmp_path, str(path), *words, unprivileged=True)


# ----------------------------------------------------------------------------- 3. interrupts and --force
OLD = {"summary.json": '{"earlier": true}', "path.png": "earlier figure", "notes.txt": "the user's own file"}


def _old(out: Path) -> None:
    out.mkdir(parents=True)
    for name, text in OLD.items():
        (out / name).write_text(text)


def _assert_old_intact(out: Path) -> None:
    assert {p.name: p.read_text() for p in out.iterdir()} == OLD


def _no_staging(root: Path) -> None:
    assert not [p for p in root.rglob("*") if ".staging-" in p.name], "a staging directory was left behind"


def test_staged_output_moves_everything_at_the_end(tmp_path):
    out = tmp_path / "runs" / "r1"
    with staged_output(out, ["a.txt", "b.txt"], force=False) as stage:
        assert stage.parent == out.parent and stage.is_dir() and not out.exists()
        (stage / "a.txt").write_text("new a")
        (stage / "b.txt").write_text("new b")
        assert not out.exists()
    assert {p.name: p.read_text() for p in out.iterdir()} == {"a.txt": "new a", "b.txt": "new b"}
    assert oct(out.stat().st_mode & 0o777) != oct(0o700)  # the usual permissions, not mkdtemp's
    _no_staging(tmp_path)


@pytest.mark.parametrize("failure", [KeyboardInterrupt, SystemExit, RuntimeError])
def test_staged_output_interrupted_leaves_nothing(tmp_path, failure):
    out = tmp_path / "runs" / "r1"
    with pytest.raises(failure), staged_output(out, ["a.txt"], force=False) as stage:
        (stage / "a.txt").write_text("half")
        raise failure()
    assert not out.exists() and not (tmp_path / "runs").exists()  # not even the parent it made
    _no_staging(tmp_path)


def test_staged_output_force_replaces_only_when_complete(tmp_path):
    out = tmp_path / "o"
    _old(out)
    with pytest.raises(KeyboardInterrupt), staged_output(out, ["summary.json", "path.png"], force=True) as stage:
        (stage / "path.png").write_text("new figure")
        raise KeyboardInterrupt
    _assert_old_intact(out)
    with staged_output(out, ["summary.json", "path.png", "dose.png"], force=True) as stage:
        (stage / "summary.json").write_text("new")
    # the new result replaced the old outputs (path.png of the old run is gone); the user's file stays
    assert {p.name: p.read_text() for p in out.iterdir()} == {"summary.json": "new", "notes.txt": OLD["notes.txt"]}
    _no_staging(tmp_path)


def test_staged_output_refuses_before_any_work(tmp_path):
    out = tmp_path / "o"
    _old(out)
    with pytest.raises(OutputExistsError, match="--out .*already holds summary.json"):
        with staged_output(out, ["summary.json"], force=False):
            pytest.fail("the block ran")
    with pytest.raises(OutputError, match="cannot write there"):
        with staged_output(Path("/proc/x/y"), ["a"], force=False):
            pytest.fail("the block ran")
    with pytest.raises(OutputExistsError, match="exists; choose another name or pass --force"):
        check_output_file(out / "summary.json", force=False, option="--save")


def _interrupt(*args, **kwargs):
    raise KeyboardInterrupt


def _terminate(*args, **kwargs):
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(5)


@pytest.mark.parametrize(("signal_name", "code"), [("SIGINT", 130), ("SIGTERM", 143)])
@pytest.mark.parametrize("force", [False, True])
@pytest.mark.parametrize("command", [["plan", "--time", "1"], ["run", "--no-animation", "--quiet"]])
def test_interrupted_command_keeps_earlier_work(tmp_path, monkeypatch, signal_name, code, force, command):
    """Ctrl-C or SIGTERM while planning: exit 130 / 143, ``--out`` as it was, no staging left."""
    _replace_planning(monkeypatch, _interrupt if signal_name == "SIGINT" else _terminate)
    out = tmp_path / "o"
    if force:
        _old(out)
    ran = cli([command[0], str(scenario(tmp_path)), "--out", "o", *command[1:]] + (["--force"] if force else []),
              tmp_path)
    assert ran.code == code, ran.err
    assert "Traceback" not in ran.err and len(ran.lines) == 1
    if force:
        _assert_old_intact(out)
    else:
        assert not out.exists()
    _no_staging(tmp_path)


def _interrupted_runs(tasks):
    raise KeyboardInterrupt
    yield


def _terminated_runs(tasks):
    _terminate()
    yield


@pytest.mark.parametrize(("signal_name", "code"), [("SIGINT", 130), ("SIGTERM", 143)])
@pytest.mark.parametrize("force", [False, True])
def test_interrupted_table1_keeps_earlier_work(tmp_path, monkeypatch, signal_name, code, force):
    """An interrupt during Table 1's runs (the benchmark harness turns it into BenchmarkInterrupted):
    exit 130 / 143 in one line, ``--out`` as it was, no staging left."""
    from ompl_planners.benchmark import executors

    monkeypatch.setattr(executors, "_inline", _interrupted_runs if signal_name == "SIGINT" else _terminated_runs)
    out = tmp_path / "o"
    if force:
        _old(out)
    ran = cli(["table1", "--runs", "1", "--workers", "0", "--out", "o"] + (["--force"] if force else []), tmp_path)
    assert ran.code == code, ran.err
    assert "Traceback" not in ran.err and len(ran.lines) == 1, ran.err
    if force:
        _assert_old_intact(out)
    else:
        assert not out.exists()
    _no_staging(tmp_path)


@pytest.mark.slow
def test_interrupted_report_keeps_earlier_run(tmp_path, monkeypatch):
    """Ctrl-C while ``run`` writes its figures (after planning and simulating): the earlier results stay."""
    summary = sys.modules["formplan.report.summary"]
    real = summary.draw_jobs

    def figures_then_interrupt(jobs, workers=1):
        real(jobs, workers)
        raise KeyboardInterrupt

    monkeypatch.setattr(summary, "draw_jobs", figures_then_interrupt)
    out = tmp_path / "o"
    _old(out)
    path = scenario(tmp_path, **{"control.duration_max": 20.0, "mission.goal.position": [12, 6],
                                 "radiation.sources.0.position": [12, 6], "map.obstacles": []})
    ran = cli(["run", str(path), "--out", "o", "--no-animation", "--quiet", "--force"], tmp_path, timeout=120)
    assert ran.code == 130, ran.err
    _assert_old_intact(out)
    _no_staging(tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_real_signal_during_plan_keeps_earlier_work(tmp_path, sig):
    """A real signal to a real process planning with an anytime planner for 30 s."""
    out = tmp_path / "o"
    _old(out)
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from formplan.cli import main; sys.exit(main())",
                             "plan", str(scenario(tmp_path)), "--out", "o", "--time", "30", "--planner", "rrtstar",
                             "--force"], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    time.sleep(4.0)
    t0 = time.monotonic()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=20)
    assert time.monotonic() - t0 < 5.0
    assert proc.returncode == (130 if sig == signal.SIGINT else 143), err
    assert b"Traceback" not in err
    _assert_old_intact(out)
    _no_staging(tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.3, 1.0, 2.0])
@pytest.mark.parametrize(("sig", "code", "word"), [(signal.SIGINT, 130, "interrupted"),
                                                   (signal.SIGTERM, 143, "terminated")])
def test_signal_while_the_commands_load_is_one_line(tmp_path, delay, sig, code, word):
    """Ctrl-C or SIGTERM while the command's modules are still being imported (OMPL, pydantic, FCL):
    one line and the signal's exit code, not a traceback from inside an import (before the
    interpreter has started, the signal ends it silently)."""
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from formplan.cli import main; sys.exit(main())",
                             "check", str(scenario(tmp_path))], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    time.sleep(delay)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.skip(f"check finished within {delay} s: nothing to interrupt")
    if proc.returncode == -sig:  # the interpreter itself was still starting (its default handlers): silent
        assert err == "", err
        return
    assert proc.returncode == code and "Traceback" not in err, err
    assert [ln for ln in err.splitlines() if ln.strip()] == [f"formplan: {word}"], err


# ----------------------------------------------------------------------------- 4. paths
@pytest.mark.parametrize("name", ["../../escaped", "/ABS/escaped", "a/b", "..", ".", "", "x" * 101, "-rf",
                                  "nul\0byte", "tab\there", "back\\slash"])
@pytest.mark.parametrize("command", [["plan", "--time", "1"], ["run", "--no-animation"]])
def test_scenario_name_cannot_choose_a_path(tmp_path, no_planning, name, command):
    name = name.replace("/ABS", str(tmp_path / "outside"))
    path = scenario(tmp_path, name=name)
    work = tmp_path / "work"
    work.mkdir()
    rejected([command[0], str(path), *command[1:]], tmp_path, "name")


@pytest.mark.parametrize(("stem", "expected"), [("..hidden", "hidden"), ("-rf", "rf"), ("a b", "a b"),
                                                 ("ünïcode", "ünïcode"), ("...", "scenario")])
def test_a_name_from_the_file_stem_is_made_safe(tmp_path, stem, expected):
    doc = copy.deepcopy(MINI)
    doc.pop("name")
    sc = scenario_from_dict(doc, path=tmp_path / f"{stem}.yaml", check_poses=False)
    assert sc.name == expected


def test_default_run_directory_stays_under_runs(tmp_path, monkeypatch):
    """The default ``runs/<name>-<time>/`` of a plain name is a child of ``runs/``."""
    from formplan.commands import run as run_command

    out = run_command._out_dir(type("A", (), {"out": None})(), "two rooms+1")
    assert out.parent == Path("runs") and out.name.startswith("two rooms+1-")


# ----------------------------------------------------------------------------- 5. check catches what run rejects
CHECK_CATCHES = [  # (changes, words of the message); each was accepted by `check` and failed later
    ({"mission.start.heading": 90}, ["mission.start.heading", "heading_range", "radians"]),
    ({"mission.heading_range": [-10, 10]}, ["mission.heading_range", "[-pi, pi]"]),
    ({"formation.edges": [[0, 1], [1, 2], [0, 2], [3, 4], [4, 5], [5, 6], [3, 6]]},
     ["formation.edges", "not connected", "3, 4, 5, 6"]),
    ({"formation.r": [[1, 0], [0, 1], [-1, 0]], "formation.edges": [[0, 1], [1, 2], [0, 2]],
      "formation.initial_positions": None}, ["formation.r", "at least 4 robots"]),
    ({"planner.seed": -1}, ["planner.seed"]),
    ({"planner.seed": 2**32}, ["planner.seed"]),
    ({"faults": {"seed": 2**64}}, ["faults.seed"]),
    ({"control": {"dt": 0}}, ["control.dt"]),
    ({"control": {"dt": 2.0}}, ["control.dt"]),
    ({"control": {"control_dt": 0.07}}, ["control.control_dt", "multiple of dt"]),
    ({"control": {"control_dt": 100.0}}, ["control.control_dt"]),
    ({"control": {"duration_max": 1e5, "dt": 1e-4}}, ["control.duration_max", "steps", "raise dt"]),
    ({"control": {"hold_time": 1e300}}, ["control.hold_time"]),
    ({"control": {"horizon": 10**6}}, ["control.horizon"]),
    ({"control": {"mpc": {"q_track": float("inf")}}}, ["control.mpc.q_track"]),
    ({"faults": {"robot_loss": [{"robot": 1, "time": float("nan")}]}}, ["faults.robot_loss[0].time"]),
    ({"radiation.sources.0.strength": 1e30}, ["radiation.sources[0].strength", "poisson"]),
    ({"radiation.detector_radius": 1e-300}, ["radiation.detector_radius"]),
    ({"planner.time_limit": 1e10}, ["planner.time_limit"]),
    ({"planner.time_limit": float("inf")}, ["planner.time_limit"]),
    ({"planner.range": 1e300}, ["planner.range"]),
    ({"planner.max_iterations": 10**30}, ["planner.max_iterations"]),
    ({"formation.robot_radius": True}, ["formation.robot_radius", "boolean"]),
]


@pytest.mark.parametrize(("changes", "words"), CHECK_CATCHES)
def test_check_catches_what_run_rejects_later(tmp_path, changes, words):
    rejected(["check", str(scenario(tmp_path, **changes))], tmp_path, *words)


# what `python benchmarks/bad_input_campaign.py --group keys` found: values `check` accepted and `run` then
# crashed on (a traceback) or hung with; each is now refused by the scenario's validation, by `check` and
# `run` alike
CAMPAIGN_FOLLOW_UPS = [  # (changes, words of the message)
    ({"control.v_max": 1e-300}, ["control.v_max", "at least 1e-06"]),            # v**2 = 0: ZeroDivisionError
    ({"control.reference_speed": 1e-300}, ["control.reference_speed", "at least 1e-06"]),  # the same
    ({"control.a_max": 1e-300}, ["control.a_max", "at least 1e-06"]),            # the timing stalled
    ({"control.a_lat_max": 1e-300}, ["control.a_lat_max", "at least 1e-06"]),    # reference times not increasing
    ({"control.scale_rate_max": 1e-300}, ["control.scale_rate_max", "at least 1e-06"]),  # the timing stalled
    ({"control.duration_max": 1e-300}, ["control.duration_max", "one step of dt"]),  # no step: IndexError
    ({"control.prediction_horizon": 1e6}, ["control.prediction_horizon", "duration_max"]),  # 2e7 steps: a hang
    ({"control.mpc.r_rate": 0}, ["control.mpc.r_rate", "greater than 0"]),       # the MPC's QP not convex
    ({"radiation.dose_per_count": 1e-300}, ["radiation.dose_per_count", "at least 1e-06"]),  # a 0-to-0 colour scale
    # only `run` built the radiation field that checks the source's depth (every command's loader now does)
    ({"radiation.max_source_depth": 0}, ["radiation.sources[0].position", "inside obstacle 'tank'",
                                         "radiation.max_source_depth"]),
]


@pytest.mark.parametrize("command", [["check"], ["run", "--out", "o", "--no-animation", "--quiet"]])
@pytest.mark.parametrize(("changes", "words"), CAMPAIGN_FOLLOW_UPS)
def test_what_check_accepts_run_does_not_reject(tmp_path, changes, words, command):
    path = scenario(tmp_path, **changes)
    rejected([command[0], str(path), *command[1:]], tmp_path, *words)


def test_moving_mean_of_a_run_shorter_than_its_window():
    """A run of a few steps (``duration_max`` of one ``dt``) plots its dose rate: the mean's window is
    cut to the series (np.convolve's ``same`` mode returns the longer of the two)."""
    from formplan.report.figures import _moving_mean

    x = np.array([[1.0, 2.0], [2.0, np.nan], [4.0, 6.0]])
    m = _moving_mean(x, 20)
    np.testing.assert_allclose(m, [[1.5, 2.0], [7 / 3, 4.0], [3.0, 6.0]])
    np.testing.assert_allclose(_moving_mean(x[:1], 20), x[:1])


def test_no_message_names_an_internal_settings_path():
    """Settings built in code name their scenario key (``control.dt``), never ``simulation.dt``."""
    from formplan.scenario import ControlSpec, FaultsSpec

    for build, key in ((lambda: ControlSpec(dt=float("nan")), "control.dt"),
                       (lambda: ControlSpec(control_dt=0.07), "control.control_dt"),
                       (lambda: ControlSpec(duration_max=1e6, dt=0.01), "control.duration_max"),
                       (lambda: FaultsSpec(seed=-1), "faults.seed")):
        with pytest.raises(FormplanError) as info:
            build()
        assert str(info.value).startswith(f"{key}: ") and "simulation." not in str(info.value)


@pytest.mark.parametrize(("text", "words"), [
    ("name: a\nname: b\n", ["'name'", "twice", "line 2"]),
    ("map:\n  size: [1, 2]\n  size: [3, 4]\n", ["'size'", "twice", "line 3"]),
])
def test_duplicate_yaml_keys_name_the_key(tmp_path, text, words):
    (tmp_path / "s.yaml").write_text(text)
    rejected(["check", "s.yaml"], tmp_path, *words)


@pytest.mark.slow
def test_yaml_aliases_cannot_blow_up(tmp_path):
    """A "billion laughs" document (9^9 values from 9 lines) is refused quickly."""
    lines = ["a0: &a0 [1, 2, 3, 4, 5, 6, 7, 8, 9]"] + [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]"
                                                        for i in range(1, 9)]
    (tmp_path / "s.yaml").write_text("\n".join(lines) + "\nmap: *a8\n")
    t0 = time.monotonic()
    rejected(["check", "s.yaml"], tmp_path, "aliases")
    assert time.monotonic() - t0 < 20


def test_deep_yaml_nesting_is_one_line(tmp_path):
    (tmp_path / "s.yaml").write_text("[" * 50000 + "]" * 50000)
    rejected(["check", "s.yaml"], tmp_path, "not valid YAML", "nesting depth")


@pytest.mark.parametrize(("argv", "words"), [
    (["plan", "S", "--seed", "-1"], ["--seed", "[0, 4294967296)"]),
    (["plan", "S", "--seed", str(2**64)], ["--seed"]),
    (["run", "S", "--seed", "-1"], ["--seed"]),
    (["table1", "--seed", str(2**32)], ["--seed"]),
    (["plan", "S", "--time", "inf"], ["--time"]),
    (["plan", "S", "--time", "nan"], ["--time"]),
    (["plan", "S", "--time", "1e10"], ["--time", "to 1e+06", "no unlimited time"]),
    (["plan", "S", "--time", "1e-300"], ["--time", "from 0.001"]),
    (["bench", "S", "--memory", "0"], ["--memory", "positive"]),
    (["bench", "S", "--range", "1e308"], ["--range"]),
    (["bench", "S", "--goal-bias", "2"], ["--goal-bias", "[0, 1]"]),
    (["bench", "S", "--planner", "rrtstar:range=nan"], ["--planner", "range", "finite"]),
    (["run", "S", "--plan-time", "0"], ["--plan-time"]),
    (["table1", "--time", "-1"], ["--time"]),
    (["table1", "--runs", "0"], ["--runs"]),
    (["table1", "--workers", "100000"], ["--workers"]),
    (["stress", "S", "--min-margin", "nan"], ["--min-margin", "nan"]),
    (["stress", "S", "--min-margin", "inf"], ["--min-margin"]),
    (["check"], ["SCENARIO"]),
    ([], ["give a command"]),
])
def test_command_line_values(tmp_path, no_planning, argv, words):
    s = str(scenario(tmp_path))
    rejected([s if a == "S" else a for a in argv], tmp_path, *words)


@pytest.mark.parametrize(("name", "array", "words"), [
    ("complex.npy", np.eye(7, dtype=complex), ["complex"]),
    ("bool.npy", np.ones((7, 7), bool), ["boolean"]),
    ("object.npy", np.array([None] * 49, dtype=object).reshape(7, 7), ["cannot read"]),
    ("strings.npy", np.full((7, 7), "a"), ["cannot read"]),
])
def test_verify_rejects_matrices_that_are_not_real(tmp_path, name, array, words):
    np.save(tmp_path / name, array, allow_pickle=True)
    rejected(["stress", str(scenario(tmp_path)), "--verify", name], tmp_path, name, *words)


def test_verify_rejects_a_boolean_json_matrix(tmp_path):
    (tmp_path / "w.json").write_text('{"omega": ' + str([[True] * 7] * 7).replace("True", "true") + "}")
    rejected(["stress", str(scenario(tmp_path)), "--verify", "w.json"], tmp_path, "boolean")


# ----------------------------------------------------------------------------- 6. resource limits
@pytest.mark.slow
def test_a_map_of_too_many_boxes_is_refused_with_how_to_coarsen(tmp_path):
    side = int(math.ceil(math.sqrt(2 * MAX_OBSTACLES))) + 2  # a checkerboard: every other cell is a box
    cells = (np.indices((side, side)).sum(axis=0) % 2 == 0)
    image = f"P5 {side} {side} 255\n".encode() + np.where(cells, 0, 255).astype(np.uint8).tobytes()
    path = ros_map(tmp_path, image, resolution=34.0 / side)
    t0 = time.monotonic()
    rejected(["check", str(path)], tmp_path, "map.file", f"more than {MAX_OBSTACLES} boxes", "coarsen")
    assert time.monotonic() - t0 < 30


@pytest.mark.parametrize("header", [b"P5 100000 100000 255\n", b"P5 8000 8000 255\n"])
def test_a_grid_of_too_many_cells_is_refused_before_decoding(tmp_path, header):
    path = ros_map(tmp_path, header + bytes(1000), resolution=1e-3)
    rejected(["check", str(path)], tmp_path, "map.file", "coarsen")


def test_a_movingai_grid_of_too_many_cells_is_refused_from_its_header(tmp_path):
    (tmp_path / "m.map").write_text("type octile\nheight 100000\nwidth 100000\nmap\n....\n")
    doc = copy.deepcopy(MINI)
    doc["map"] = {"file": {"path": "m.map", "cell_size": 0.001}}
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(doc))
    rejected(["check", "s.yaml"], tmp_path, "map.file", f"more than {MAX_GRID_CELLS:.0e}", "coarsen")


# ----------------------------------------------------------------------------- 7. a closed stdout
@pytest.mark.parametrize("argv", [["scenarios"], ["check", "S"], ["stress", "S", "--json"]])
def test_a_closed_stdout_ends_quietly(tmp_path, argv):
    s = str(scenario(tmp_path))
    ran = cli([s if a == "S" else a for a in argv], tmp_path, closed_stdout=True)
    assert ran.code == 141 and ran.err == "", ran.err


# ----------------------------------------------------------------------------- 8. the Python API
_R7 = np.array([[2.0, 0], [1, 1], [1, -1], [0, 1], [0, -1], [-1, 1], [-1, -1]])
_E7 = [(0, 1), (0, 2), (0, 3), (0, 4), (1, 3), (2, 4), (2, 5), (3, 4), (3, 5), (1, 6), (4, 6), (5, 6)]


def _formation(**kw):
    from formplan.formation import Formation

    return Formation(**({"r": _R7, "edges": _E7, "leaders": (0, 1, 2)} | kw))


def _api_cases():
    from formplan.formation.stress import design_stress, from_omega, lateration_edges
    from formplan.geometry import PointChecker

    box = np.array([[0, 10.0], [0, 10]])
    return [
        ("lateration_edges(nan)", lambda: lateration_edges(_R7 * np.nan), "r: robot 0 has a non-finite"),
        ("lateration_edges(inf)", lambda: lateration_edges(np.where(_R7 > 1, np.inf, _R7)), "non-finite"),
        ("Formation(r * 1e300)", lambda: _formation(r=_R7 * 1e300), "r: robot 0 has coordinate 2e+300 m"),
        ("Formation(leaders int64)", lambda: _formation(leaders=(np.int64(0), np.int64(0), np.int64(1))),
         "leaders"),
        ("Formation(edges int64 out of range)", lambda: _formation(edges=np.array([[0, 70]], dtype=np.int64)),
         "70"),
        ("design_stress(tol=nan)", lambda: design_stress(_formation(), tol=np.nan), "tol: "),
        ("from_omega(complex)", lambda: from_omega(_formation(), np.eye(7) * 1j), "complex"),
        ("from_omega(bool)", lambda: from_omega(_formation(), np.ones((7, 7), bool)), "boolean"),
        ("World(bounds 1e300)", lambda: world_module.World(box * 1e300, []), "bounds"),
        ("Obstacle.box(size=nan)", lambda: world_module.Obstacle.box([5, 5], [np.nan, 1]), "size"),
        ("PointChecker(radius=inf)", lambda: PointChecker(world_module.World(box, []), np.inf), "radius"),
    ]


@pytest.mark.parametrize("label", [c[0] for c in _api_cases()])
def test_python_api_bad_input_is_a_value_error_naming_the_argument(label):
    """A ValueError-family error of one line that names the argument, with plain numbers
    (``0``, never ``np.int64(0)``)."""
    _, build, words = {c[0]: c for c in _api_cases()}[label]
    with pytest.raises(ValueError) as info:
        build()
    msg = str(info.value)
    assert "\n" not in msg and "np." not in msg and "int64" not in msg, msg
    assert words in msg, msg


def test_formation_copies_the_callers_array():
    a = _R7.copy()
    f = _formation(r=a)
    a[0, 0] = 5.0
    assert a.flags.writeable and f.r[0, 0] == 2.0 and not f.r.flags.writeable


def test_a_tiny_shape_is_judged_by_relative_tolerances():
    from formplan.formation.stress import design_stress

    tiny, unit = design_stress(_formation(r=_R7 * 1e-300)), design_stress(_formation())
    np.testing.assert_allclose(tiny.margin, unit.margin, rtol=1e-7)  # the margin is scale-free


# ----------------------------------------------------------------------------- generated inputs
@pytest.mark.slow
@settings(max_examples=150)
@given(option=st.sampled_from([("plan", "--seed"), ("plan", "--time"), ("run", "--seed"), ("run", "--plan-time"),
                               ("table1", "--seed"), ("table1", "--time"), ("table1", "--runs"),
                               ("table1", "--workers"), ("stress", "--min-margin")]),
       value=st.one_of(st.integers(-2**70, 2**70).map(str), st.floats().map(repr),
                       st.sampled_from(["", "x", "1e3", "0x10", " 1", "1_000", "nan", "-inf", "١"]),
                       st.text(max_size=8)))
def test_generated_option_values_parse_or_fail_in_one_line(option, value):
    """Any value of a numeric option is either in the documented range after parsing, or ends the
    command with exit 2 and one line naming the option."""
    command, flag = option
    argv = [command] + ([] if command == "table1" else ["S"]) + [f"{flag}={value}"]
    buf = io.StringIO()
    try:
        with contextlib.redirect_stderr(buf):
            args = build_parser().parse_args(argv)
    except SystemExit as exc:
        err = buf.getvalue()
        assert exc.code == 2 and err.count("\n") == 1 and flag in err and "Traceback" not in err, err
        return
    v = getattr(args, flag.lstrip("-").replace("-", "_"))
    if flag == "--seed":
        assert 0 <= v < 2**32
    elif flag in ("--time", "--plan-time"):
        assert 0 < v <= 1e6
    elif flag == "--runs":
        assert v >= 1
    elif flag == "--workers":
        assert 0 <= v <= 256
    else:
        assert math.isfinite(v)


_SCALARS = st.one_of(st.sampled_from(EXTREMES), st.floats(), st.integers(-2**70, 2**70), st.booleans(),
                     st.none(), st.text(max_size=5), st.lists(st.floats(), max_size=3))


@pytest.mark.slow
@settings(max_examples=40)
@given(st.lists(st.tuples(st.sampled_from(KEYS), _SCALARS), min_size=1, max_size=3))
def test_generated_scenarios_check_in_one_line(tmp_path_factory, changes):
    """``formplan check`` on scenarios with generated values in any numeric key: exit 0, or exit 2
    with one line that names a key; never a traceback."""
    doc = copy.deepcopy(_FULL)
    for key, value in changes:
        _set(doc, key, value)
    tmp = tmp_path_factory.mktemp("gen")
    (tmp / "s.yaml").write_text(yaml.safe_dump(doc))
    ran = cli(["check", "s.yaml"], tmp)
    assert "Traceback" not in ran.err, ran.err
    assert ran.code in (0, 2), ran.err
    if ran.code == 2:
        assert len(ran.lines) == 1 and ran.lines[0].startswith("formplan check: error: "), ran.err


def test_documented_limits_agree():
    """The scenario's length limit is the world's (what FCL is given)."""
    assert MAX_LENGTH == world_module.MAX_COORDINATE
