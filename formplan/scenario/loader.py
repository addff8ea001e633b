"""Scenario files: one YAML document describes a whole mission, validated once.

The format is documented in ``docs/scenarios.md``. Loading happens in two passes:

1. pydantic checks every key's type and range (unknown keys are an error);
2. the mission is checked as a whole: edges and leaders against the robots, the map file, and the
   start and goal poses against the map (which robot hits which obstacle).

Either pass raises :class:`~formplan.errors.ScenarioError` with one line that names the key path,
e.g. ``formation.edges[3]: index 9 out of range for 7 robots``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import ValidationError
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from formplan.errors import FormationError, MapError, ScenarioError
from formplan.formation.formation import Formation
from formplan.geometry import FootprintChecker, Obstacle, PointChecker, World, pose_matrix
from formplan.scenario._yaml import YAMLDocumentError, load_yaml
from formplan.scenario.maps import load_movingai_map, load_ros_map
from formplan.scenario.spec import (MAX_MAP_RADII, MAX_OBSTACLES, BoxSpec, CircleSpec, ControlSpec, FaultsSpec,
                                    FormationSpec, MapSpec, MissionSpec, PlannerSpec, PoseSpec, RadiationSpec,
                                    ScenarioSpec, SearchSpec, describe_validation_error, safe_name)
from formplan.sensing.radiation import field_from_spec


@dataclass
class Scenario:
    """A validated scenario with its formation and world built.

    Attributes
    ----------
    name:
        The scenario's name (file stem when the file gives none).
    spec:
        The validated document.
    path:
        Where it was read from (``None`` for one built from a dict).
    formation:
        The formation (validated).
    world:
        The map's obstacles as FCL objects and exact geometry.
    obstacle_names:
        One name per obstacle of ``world``, in its order, for messages: the obstacle's ``name`` or its
        key path (``map.obstacles[3]``, ``map.file block 7``).
    """

    name: str
    spec: ScenarioSpec
    path: Path | None
    formation: Formation
    world: World
    obstacle_names: list[str] = field(default_factory=list)

    @property
    def mission(self) -> MissionSpec:
        return self.spec.mission

    @property
    def planner(self) -> PlannerSpec:
        return self.spec.planner

    @property
    def control(self) -> ControlSpec:
        return self.spec.control

    @property
    def radiation(self) -> RadiationSpec:
        return self.spec.radiation

    @property
    def faults(self) -> FaultsSpec:
        return self.spec.faults

    @property
    def search(self) -> SearchSpec:
        return self.spec.search

    @property
    def map(self) -> MapSpec:
        return self.spec.map

    @property
    def bounds(self) -> np.ndarray:
        """``(2, 2)`` map bounds [m]."""
        return self.world.bounds

    @property
    def pose_dim(self) -> int:
        """Dimension of a planning state: 2 (point), 4 (x, y, heading, scale) or 5 (with scale_y)."""
        if self.mission.mode == "point":
            return 2
        return 5 if self.mission.anisotropic_scale else 4

    def pose(self, which: Literal["start", "goal"]) -> np.ndarray:
        """The start or goal as a planning state ``(pose_dim,)``."""
        p: PoseSpec = getattr(self.mission, which)
        if p is None:
            raise ScenarioError("a search mission has no goal pose (`formplan run` searches for the source; "
                                "planning and benchmarking need a goal: use mode: formation)", f"mission.{which}")
        if self.pose_dim == 2:
            return np.array(p.position, float)
        v = [*p.position, p.heading, p.scale]
        if self.pose_dim == 5:
            v.append(p.scale_y if p.scale_y is not None else p.scale)
        return np.array(v, float)

    @property
    def initial_positions(self) -> np.ndarray:
        """``(n, 2)`` where the robots start [m]; the formation at the start pose when not given."""
        if self.spec.formation.initial_positions is not None:
            return np.array(self.spec.formation.initial_positions, float)
        a, b = pose_matrix(self._formation_pose("start"))
        return self.formation.r_centered @ a.T + b

    def _formation_pose(self, which: str) -> np.ndarray:
        p: PoseSpec = getattr(self.mission, which)
        return np.array([*p.position, p.heading, p.scale, p.scale_y or p.scale], float)

    @cached_property
    def checker(self):
        """The checker the planner, smoother and simulation share (built once).

        A :class:`~formplan.geometry.FootprintChecker` in formation mode, a
        :class:`~formplan.geometry.PointChecker` in point mode.
        """
        if self.mission.mode == "point":
            return PointChecker(self.world, self.formation.robot_radius)
        return FootprintChecker(self.world, self.formation, margin=self.mission.robot_margin)

    def describe_pose(self, which: Literal["start", "goal"]) -> str | None:
        """None when the start/goal pose is valid; else what is wrong, naming robot and obstacle."""
        checker = self.checker
        pose = self.pose(which)
        pts = checker.positions(pose)
        r = checker.radius
        inside = self.world.inside_bounds(pts, r)
        if not np.all(inside):
            i = int(np.flatnonzero(~inside)[0])
            who = "the robot" if len(pts) == 1 else f"robot {i}"
            return f"{who} at ({pts[i, 0]:.2f}, {pts[i, 1]:.2f}) leaves the map {self.bounds.tolist()}"
        if self.world.obstacles:
            near = self.world.nearest(pts)
            hit = near.distance <= r
            if np.any(hit):
                i = int(np.flatnonzero(hit)[0])
                who = "the robot" if len(pts) == 1 else f"robot {i}"
                return (f"{who} at ({pts[i, 0]:.2f}, {pts[i, 1]:.2f}) hits obstacle "
                        f"'{self.obstacle_names[int(near.obstacle[i])]}'")
        d = checker.min_robot_distance(pose[None])[0]
        if d < 2 * r + self.mission.robot_margin:
            return (f"two robots are {d:.2f} m apart, closer than 2 x robot_radius + robot_margin = "
                    f"{2 * r + self.mission.robot_margin:.2f} m (increase the scale)")
        return None


def builtin_names() -> list[str]:
    """Names of the scenarios shipped inside the package."""
    root = resources.files("formplan.scenario") / "builtin"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


def builtin_path(name: str) -> Path:
    """Path of a built-in scenario file.

    Parameters
    ----------
    name:
        One of :func:`builtin_names` (not checked here: see :func:`resolve`).
    """
    return Path(str(resources.files("formplan.scenario") / "builtin" / f"{name}.yaml"))


def resolve(name_or_path: str | Path) -> Path:
    """A scenario argument as given on the command line: an existing path, or a built-in name.

    Parameters
    ----------
    name_or_path:
        A YAML path (tried first) or a name from :func:`builtin_names`.

    Raises
    ------
    ScenarioError
        When it is neither.
    """
    p = Path(name_or_path)
    if p.is_file():
        return p
    if p.exists():
        raise ScenarioError(f"scenario file {name_or_path} is {'a directory' if p.is_dir() else 'not a regular file'}")
    if str(name_or_path) in builtin_names():
        return builtin_path(str(name_or_path))
    if p.suffix in (".yaml", ".yml") or "/" in str(name_or_path):
        raise ScenarioError(f"scenario file {name_or_path} does not exist")
    raise ScenarioError(f"no scenario named '{name_or_path}'; built-ins are {', '.join(builtin_names())} "
                        "(or give the path of a YAML file)")


def load_scenario(name_or_path: str | Path, check_poses: bool = True) -> Scenario:
    """Load and validate a scenario by built-in name or file path.

    Parameters
    ----------
    name_or_path:
        A built-in name (``paper-plant``, ``table1``, see :func:`builtin_names`) or a YAML path.
    check_poses:
        Also check that the start and goal poses are free (on by default).

    Raises
    ------
    ScenarioError
        With the key path and the problem, for any malformed or impossible scenario.
    """
    path = resolve(name_or_path)
    return scenario_from_dict(read_yaml(path), path=path, check_poses=check_poses)


def read_yaml(path: Path) -> Any:
    """Parse a YAML file (see :func:`formplan.scenario._yaml.load_yaml`: a key given twice is an error).

    Parameters
    ----------
    path:
        The file to read.

    Raises
    ------
    ScenarioError
        One line: the file cannot be read (missing, a directory, permission denied, not UTF-8 text),
        or it is not valid YAML.
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ScenarioError(f"cannot read {path}: not UTF-8 text") from None
    except OSError as exc:
        raise ScenarioError(f"cannot read {path}: {(exc.strerror or str(exc)).lower()}") from None
    try:
        return load_yaml(text, str(path))
    except YAMLDocumentError as exc:
        raise ScenarioError(str(exc)) from None


def scenario_from_dict(doc: Any, path: Path | None = None, check_poses: bool = True) -> Scenario:
    """Validate a parsed scenario document and build its formation and world (see :func:`load_scenario`).

    Parameters
    ----------
    doc:
        The parsed document (a mapping with the sections of :class:`ScenarioSpec`).
    path:
        The file it came from: names the scenario when it has no ``name`` and is the base of relative
        map-file paths (default: none, map files relative to the working directory).
    check_poses:
        Also check that the start and goal poses are free.
    """
    if not isinstance(doc, dict):
        raise ScenarioError(f"a scenario must be a mapping with map, formation and mission sections, "
                            f"got {type(doc).__name__}")
    try:
        spec = ScenarioSpec.model_validate(doc)
    except ValidationError as exc:
        raise _first_error(exc) from None
    formation = formation_from_spec(spec.formation, "formation")
    world, names = _build_world(spec.map, path)
    name = spec.name or safe_name(path.stem if path else "scenario")
    sc = Scenario(name, spec, path, formation, world, names)
    _check_mission(sc, check_poses)
    return sc


#: A scenario's formation needs this many robots: 3 leaders and at least one follower for a stress design.
MIN_ROBOTS = 4


def formation_from_spec(fs: FormationSpec, where: str) -> Formation:
    """Build a :class:`Formation` from its section; errors carry the key path (``{where}.r`` ...).

    At least :data:`MIN_ROBOTS` robots: the mission designs a stress, which needs a follower beside
    three leaders.
    """
    if len(fs.r) < MIN_ROBOTS:
        raise ScenarioError(f"a formation needs at least {MIN_ROBOTS} robots (3 leaders and a follower for the "
                            f"stress design), got {len(fs.r)}", f"{where}.r" if where else "r")
    try:
        f = Formation(r=np.array(fs.r, float), edges=np.array(fs.edges, dtype=np.int64).reshape(-1, 2),
                      leaders=tuple(fs.leaders), robot_radius=fs.robot_radius)
    except FormationError as exc:
        key, sep, problem = str(exc).partition(": ")
        if sep and " " not in key:  # Formation names its field: join it to the section's path
            raise ScenarioError(problem, f"{where}.{key}" if where else key) from None
        raise ScenarioError(str(exc), where) from None
    if fs.initial_positions is not None and len(fs.initial_positions) != f.n:
        raise ScenarioError(f"{len(fs.initial_positions)} positions given for {f.n} robots",
                            f"{where}.initial_positions")
    e = f.edges
    parts, label = connected_components(coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(f.n, f.n)),
                                         directed=False)
    if parts > 1:
        cut = np.flatnonzero(label != label[f.leaders[0]]).tolist()
        shown = ", ".join(map(str, cut[:8])) + (", ..." if len(cut) > 8 else "")
        raise ScenarioError(f"the graph is not connected: robots {shown} have no chain of edges to leader "
                            f"{f.leaders[0]} (a follower hears only its neighbours)", f"{where}.edges" if where
                            else "edges")
    return f


def load_formation(name_or_path: str | Path) -> Formation:
    """Load a formation from a scenario (its ``formation`` section) or a formation-only YAML file
    with the keys of that section (``r``, ``edges``, ``leaders``, ``robot_radius``).

    Errors name the key as in a scenario (``formation.r``) in both cases.

    Parameters
    ----------
    name_or_path:
        A built-in scenario name or a YAML path (see :func:`resolve`).
    """
    path = resolve(name_or_path)
    doc = read_yaml(path)
    if isinstance(doc, dict) and "formation" in doc:
        return load_scenario(path, check_poses=False).formation
    if not isinstance(doc, dict):
        raise ScenarioError(f"{path}: expected a scenario or a formation mapping (r, edges, leaders)")
    try:
        fs = FormationSpec.model_validate(doc)
    except ValidationError as exc:
        raise ScenarioError(*reversed(describe_validation_error(exc, "formation"))) from None
    return formation_from_spec(fs, "formation")


def _build_world(ms: MapSpec, path: Path | None) -> tuple[World, list[str]]:
    obstacles: list[Obstacle] = []
    names: list[str] = []
    bounds = None
    if ms.file is not None:
        base = path.parent if path else Path.cwd()
        fpath = (base / ms.file.path)
        fmt = ms.file.format or {".yaml": "ros", ".yml": "ros", ".map": "movingai"}.get(fpath.suffix.lower())
        if fmt is None:
            raise ScenarioError(f"cannot tell the format of {ms.file.path}; set format: ros or movingai", "map.file")
        try:
            grid = load_ros_map(fpath) if fmt == "ros" else load_movingai_map(fpath, ms.file.cell_size)
            boxes = grid.rectangles(max_boxes=MAX_OBSTACLES - len(ms.obstacles))
        except MapError as exc:
            raise ScenarioError(exc.problem, "map.file") from None
        bounds = grid.bounds
        for k, (x0, y0, x1, y1) in enumerate(boxes):
            obstacles.append(Obstacle.box([(x0 + x1) / 2, (y0 + y1) / 2], [x1 - x0, y1 - y0], 0.0,
                                          f"map cell block {k}"))
            names.append(f"map.file block {k}")
    if ms.bounds is not None:
        bounds = np.array(ms.bounds, float)
    elif ms.size is not None:
        bounds = np.array([[0.0, ms.size[0]], [0.0, ms.size[1]]])
    for k, o in enumerate(ms.obstacles):
        where = f"map.obstacles[{k}]"
        label = o.name or where
        if isinstance(o, BoxSpec):
            obstacles.append(Obstacle.box(o.center, o.size, o.angle, label))
        elif isinstance(o, CircleSpec):
            obstacles.append(Obstacle.circle(o.center, o.radius, label))
        else:
            try:
                obstacles.append(Obstacle.polygon(o.points, label))
            except ScenarioError as exc:
                raise ScenarioError(exc.problem, where) from None
        names.append(label)
    return World(bounds, obstacles), names


#: Largest Poisson mean numpy's generator draws from (its own limit is about 9.2e18).
POISSON_MAX = 1.0e18


def _check_mission(sc: Scenario, check_poses: bool) -> None:
    m = sc.mission
    lo, hi = m.scale_range
    extent = float(np.max(sc.world.size))
    r = sc.formation.robot_radius
    if extent > MAX_MAP_RADII * r:
        raise ScenarioError(f"{r:g} m is too small for a map {extent:g} m across: the map may span at most "
                            f"{MAX_MAP_RADII:.0e} robot radii (motions are checked every half radius); use a "
                            f"radius of at least {extent / MAX_MAP_RADII:.3g} m or a smaller map",
                            "formation.robot_radius")
    _check_counts(sc)
    for which in m.poses:
        p: PoseSpec = getattr(m, which)
        if not sc.world.inside_bounds(np.array(p.position))[0]:
            raise ScenarioError(f"position {list(p.position)} is outside the map {sc.bounds.tolist()}",
                                f"mission.{which}.position")
        for key in ("scale", "scale_y"):
            v = getattr(p, key)
            if m.mode == "formation" and v is not None and not lo <= v <= hi:
                raise ScenarioError(f"{v} is outside scale_range {list(m.scale_range)}", f"mission.{which}.{key}")
        if check_poses:
            problem = sc.describe_pose(which)
            if problem:
                raise ScenarioError(f"pose in collision: {problem}", f"mission.{which}")
    if sc.spec.formation.initial_positions is not None:
        pts = np.array(sc.spec.formation.initial_positions, float)
        r = sc.formation.robot_radius
        inside = sc.world.inside_bounds(pts, r)
        if not np.all(inside):
            i = int(np.flatnonzero(~inside)[0])
            raise ScenarioError(f"robot {i} at {pts[i].tolist()} is outside the map",
                                f"formation.initial_positions[{i}]")
        if sc.world.obstacles:
            near = sc.world.nearest(pts)
            hit = near.distance <= r
            if np.any(hit):
                i = int(np.flatnonzero(hit)[0])
                raise ScenarioError(f"robot {i} starts inside obstacle '{sc.obstacle_names[int(near.obstacle[i])]}'",
                                    f"formation.initial_positions[{i}]")
    n = sc.formation.n
    if m.mode == "search":
        _check_search(sc)
    for k, loss in enumerate(sc.spec.faults.robot_loss):
        if loss.robot >= n:
            raise ScenarioError(f"robot {loss.robot} out of range for {n} robots", f"faults.robot_loss[{k}].robot")
    for k, s in enumerate(sc.radiation.sources):
        if not sc.world.inside_bounds(np.array(s.position))[0]:
            raise ScenarioError(f"source at {list(s.position)} is outside the map", f"radiation.sources[{k}].position")
    field_from_spec(sc.radiation, sc.world, sc.obstacle_names)  # what the run builds: no source buried deep


def _check_search(sc: Scenario) -> None:
    """A search's region lies on the map, and its start leaves the faults it cannot model out."""
    s = sc.search
    if s.region is not None:
        pts = np.asarray(s.region, float)
        inside = sc.world.inside_bounds(pts)
        if not np.all(inside):
            i = int(np.flatnonzero(~inside)[0])
            raise ScenarioError(f"point {pts[i].tolist()} is outside the map {sc.bounds.tolist()}",
                                f"search.region[{i}]")
    if sc.spec.faults.robot_loss:
        raise ScenarioError("a search mission does not model robot losses (the search drives the formation on its "
                            "planned reference); remove faults.robot_loss or use mode: formation", "faults.robot_loss")


def _check_counts(sc: Scenario) -> None:
    """Every detector's Poisson mean per step must stay within what the generator can draw: the
    largest count rate is at the detector radius from a source (the model of
    :meth:`formplan.sensing.RadiationField.rate`)."""
    rad = sc.radiation
    if not rad.sources:
        return
    near = rad.efficiency / (4.0 * np.pi * rad.detector_radius**2)
    mean = (sum(s.strength for s in rad.sources) * near + rad.background) * sc.control.dt
    if mean > POISSON_MAX:
        k = int(np.argmax([s.strength for s in rad.sources]))
        raise ScenarioError(f"{rad.sources[k].strength:g} Bq gives a detector next to it {mean:.3g} counts per step "
                            f"of control.dt, more than a Poisson draw takes ({POISSON_MAX:.0e}); lower the "
                            "strength (or radiation.efficiency)", f"radiation.sources[{k}].strength")


def _first_error(exc: ValidationError) -> ScenarioError:
    path, msg = describe_validation_error(exc)
    return ScenarioError(msg, path)
