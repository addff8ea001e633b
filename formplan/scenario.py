"""Scenario files: one YAML document describes a whole mission, validated once.

The format is documented in ``docs/scenarios.md``. Loading happens in two passes:

1. pydantic checks every key's type and range (unknown keys are an error);
2. the mission is checked as a whole: edges and leaders against the robots, the map file, and the
   start and goal poses against the map (which robot hits which obstacle).

Either pass raises :class:`~formplan.errors.ScenarioError` with one line that names the key path,
e.g. ``formation.edges[3]: index 9 out of range for 7 robots``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from formplan.errors import FormationError, MapError, ScenarioError
from formplan.formation import Formation
from formplan.world import Obstacle, World

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Point = tuple[Finite, Finite]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


# ------------------------------------------------------------------------------------- map
class BoxSpec(_Section):
    """A rectangle: ``center`` [m], ``size`` = [width, height] [m], ``angle`` [rad] (0 = axis-aligned)."""

    type: Literal["box"]
    center: Point
    size: tuple[Positive, Positive]
    angle: Finite = 0.0
    name: str | None = None


class CircleSpec(_Section):
    """A disc (a tank, a pillar): ``center`` [m], ``radius`` [m]."""

    type: Literal["circle"]
    center: Point
    radius: Positive
    name: str | None = None


class PolygonSpec(_Section):
    """A convex polygon through ``points`` [[x, y], ...] [m] (either orientation)."""

    type: Literal["polygon"]
    points: list[Point] = Field(min_length=3)
    name: str | None = None


ObstacleSpec = Annotated[Union[BoxSpec, CircleSpec, PolygonSpec], Field(discriminator="type")]


class MapFileSpec(_Section):
    """An occupancy-grid map file: a ROS ``map_server`` YAML or a MovingAI ``.map``.

    ``path`` is relative to the scenario file; ``format`` is inferred from the extension when omitted
    (``.yaml``/``.yml`` -> ros, ``.map`` -> movingai); ``cell_size`` [m] applies to MovingAI grids.
    """

    path: str
    format: Literal["ros", "movingai"] | None = None
    cell_size: Positive = 1.0


class MapSpec(_Section):
    """The map: ``bounds`` [[xmin, xmax], [ymin, ymax]] or ``size`` [w, h] (origin at 0, 0) or a
    ``file``; plus any number of ``obstacles`` (added to those of the file)."""

    bounds: tuple[tuple[Finite, Finite], tuple[Finite, Finite]] | None = None
    size: tuple[Positive, Positive] | None = None
    file: MapFileSpec | None = None
    obstacles: list[ObstacleSpec] = Field(default_factory=list)

    @model_validator(mode="after")
    def _one_extent(self) -> "MapSpec":
        given = [k for k in ("bounds", "size") if getattr(self, k) is not None]
        if len(given) > 1:
            raise ValueError("give either bounds or size, not both")
        if not given and self.file is None:
            raise ValueError("give bounds, size or a map file")
        if self.bounds is not None:
            (x0, x1), (y0, y1) = self.bounds
            if not (x1 > x0 and y1 > y0):
                raise ValueError("bounds must be [[xmin, xmax], [ymin, ymax]] with min < max")
        return self


# ------------------------------------------------------------------------------------- formation
class FormationSpec(_Section):
    """The formation: nominal shape ``r`` [[x, y], ...] [m], undirected ``edges`` [[i, j], ...]
    (0-based), ``leaders`` (indices, at least 3), ``robot_radius`` [m] and optional
    ``initial_positions`` [[x, y], ...] [m] where the robots start (not necessarily in formation)."""

    r: list[Point] = Field(min_length=3)
    edges: list[tuple[int, int]] = Field(min_length=1)
    leaders: list[int]
    robot_radius: Positive = 0.3
    initial_positions: list[Point] | None = None


# ------------------------------------------------------------------------------------- mission
class PoseSpec(_Section):
    """A formation pose: centre ``position`` [m], ``heading`` [rad], ``scale`` (and ``scale_y``)."""

    position: Point
    heading: Finite = 0.0
    scale: Positive = 1.0
    scale_y: Positive | None = None


class MissionSpec(_Section):
    """Start and goal poses and what the planner may change on the way.

    ``mode: formation`` plans the formation's pose (x, y, heading, scale[, scale_y]);
    ``mode: point`` plans one disc robot of ``formation.robot_radius`` on R² (the paper's Table 1).
    """

    start: PoseSpec
    goal: PoseSpec
    mode: Literal["formation", "point"] = "formation"
    goal_tolerance: Positive = 1.0
    heading_range: tuple[Finite, Finite] = (-math.pi, math.pi)
    scale_range: tuple[Positive, Positive] = (0.4, 1.2)
    anisotropic_scale: bool = False
    robot_margin: NonNegative = 0.1

    @field_validator("heading_range", "scale_range")
    @classmethod
    def _ordered(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not v[0] < v[1]:
            raise ValueError(f"range must be [low, high] with low < high, got {list(v)}")
        return v


# ------------------------------------------------------------------------------------- later stages
class PlannerSpec(_Section):
    """Planner settings (see ``ompl_planners.APFRRTstar``): ``name`` of the planner, ``time_limit`` [s],
    step ``range`` [m], ``goal_bias`` (probability of sampling the goal), APF gains ``k_att``,
    ``k_rep`` and ``influence_range`` [m], ``max_repulsion`` (the field's saturation in steps; null =
    eq. 8 as printed for a point robot, 1 for a formation), ``max_iterations`` (null = until the time
    limit), ``seed``."""

    name: str = "apfrrtstar"
    time_limit: Positive = 5.0
    range: Positive = 3.0
    goal_bias: Annotated[float, Field(ge=0, le=1)] = 0.3
    k_att: Positive = 1.0
    k_rep: NonNegative = 1.0
    influence_range: Positive = 5.0
    max_repulsion: Positive | None = None
    max_iterations: Annotated[int, Field(gt=0)] | None = None
    seed: int = 1
    smooth: bool = True


class ControlSpec(_Section):
    """Control and timing limits: simulation step ``dt`` [s], MPC step ``control_dt`` [s] and
    ``horizon`` (steps), every robot's speed ``v_max`` [m/s], acceleration ``a_max`` [m/s²], lateral
    acceleration ``a_lat_max`` [m/s²], ``scale_rate_max`` [1/s], follower ``gain`` k (eq. 5 has 1),
    motor-rate limit ``motor_rate_max`` [rad/s], ``speed_limits`` (False = the paper's plain
    tracker with a global speed cap), ``hold_time`` [s] the reference holds the start pose while the
    scattered robots assemble, ``reference_speed`` (fraction of ``v_max`` the reference is timed at; the
    rest is headroom to correct), ``message_rounds`` (neighbour exchanges per step), ``follower_mode``
    (``distributed``: eq. 5 from neighbour messages; ``centralised``: the reference solve) and
    ``message_prediction`` (``reference``: followers use the mission reference to warm-start their
    sweeps and to bring stale messages up to date; ``own-motion``; ``none``: eq. 5 as written)."""

    dt: Positive = 0.05
    control_dt: Positive = 0.1
    horizon: Annotated[int, Field(ge=1)] = 20
    v_max: Positive = 1.0
    a_max: Positive = 0.5
    a_lat_max: Positive = 0.3
    scale_rate_max: Positive = 0.05
    gain: Positive = 1.0
    motor_rate_max: Positive = 10.0
    speed_limits: bool = True
    duration_max: Positive = 600.0
    hold_time: NonNegative = 10.0
    reference_speed: Annotated[float, Field(gt=0, le=1)] = 0.8
    message_rounds: Annotated[int, Field(ge=1)] = 4
    follower_mode: Literal["distributed", "centralised"] = "distributed"
    message_prediction: Literal["reference", "own-motion", "none"] = "reference"


class SourceSpec(_Section):
    """A point radiation source at ``position`` [m] of ``strength`` S [Bq] (photons per second)."""

    position: Point
    strength: Positive


class RadiationSpec(_Section):
    """Radiation field and detectors: ``sources``; detector ``efficiency`` η [m²] (effective area times
    intrinsic efficiency); air ``attenuation`` μ [1/m] (0.0100 for 662 keV); ``background`` B [counts/s];
    ``detector_radius`` [m] (closest distance used in the count model); ``dose_per_count`` [µSv/h per cps];
    ``max_dose_rate`` [µSv/h] the detector's range (readings above are flagged saturated);
    ``max_source_depth`` [m] how deep inside an obstacle a source may sit (a leaking tank; the count model
    has no shielding)."""

    sources: list[SourceSpec] = Field(default_factory=list)
    efficiency: Positive = 1.0e-4
    attenuation: NonNegative = 0.0100
    background: NonNegative = 0.5
    detector_radius: Positive = 0.1
    dose_per_count: Positive = 0.01
    max_dose_rate: Positive = 1.0e5
    max_source_depth: NonNegative = 1.5


class RobotLossSpec(_Section):
    """Robot ``robot`` stops at ``time`` [s] and becomes an obstacle for the others."""

    robot: Annotated[int, Field(ge=0)]
    time: NonNegative


class FaultsSpec(_Section):
    """Fault injection: neighbour ``message_loss`` probability per message and step (followers keep
    the last value received), ``message_delay`` [steps] on every neighbour message, detector
    ``detector_noise`` (relative standard deviation added to each count) and ``detector_dropout``
    (probability a reading is missing), and ``robot_loss`` events. ``seed`` seeds the fault generator
    apart from the radiation counts, so a fault-free run is unchanged by adding this section.
    ``detection_delay`` [s] is how long the neighbours of a lost robot take to notice (a heartbeat
    timeout); ``recovery_margin`` is the normalised stress margin the re-designed structure must reach
    (edges are added until it does)."""

    message_loss: Annotated[float, Field(ge=0, lt=1)] = 0.0
    message_delay: Annotated[int, Field(ge=0)] = 0
    detector_noise: NonNegative = 0.0
    detector_dropout: Annotated[float, Field(ge=0, lt=1)] = 0.0
    robot_loss: list[RobotLossSpec] = Field(default_factory=list)
    seed: int = 0
    detection_delay: NonNegative = 0.5
    recovery_margin: NonNegative = 0.3


class ScenarioSpec(_Section):
    """A whole scenario file."""

    name: str | None = None
    description: str = ""
    map: MapSpec
    formation: FormationSpec
    mission: MissionSpec
    planner: PlannerSpec = Field(default_factory=PlannerSpec)
    control: ControlSpec = Field(default_factory=ControlSpec)
    radiation: RadiationSpec = Field(default_factory=RadiationSpec)
    faults: FaultsSpec = Field(default_factory=FaultsSpec)


# ------------------------------------------------------------------------------------- loaded scenario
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
        from formplan.footprint import pose_matrix

        a, b = pose_matrix(self._formation_pose("start"))
        return self.formation.r_centered @ a.T + b

    def _formation_pose(self, which: str) -> np.ndarray:
        p: PoseSpec = getattr(self.mission, which)
        return np.array([*p.position, p.heading, p.scale, p.scale_y or p.scale], float)

    @cached_property
    def checker(self):
        """The checker the planner, smoother and simulation share (built once).

        A :class:`~formplan.footprint.FootprintChecker` in formation mode, a
        :class:`~formplan.footprint.PointChecker` in point mode.
        """
        from formplan.footprint import FootprintChecker, PointChecker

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


# ------------------------------------------------------------------------------------- loading
def builtin_names() -> list[str]:
    """Names of the scenarios shipped inside the package."""
    root = resources.files("formplan") / "scenarios"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


def builtin_path(name: str) -> Path:
    """Path of a built-in scenario file."""
    return Path(str(resources.files("formplan") / "scenarios" / f"{name}.yaml"))


def resolve(name_or_path: str | Path) -> Path:
    """A scenario argument as given on the command line: an existing path, or a built-in name."""
    p = Path(name_or_path)
    if p.is_file():
        return p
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
    """Parse a YAML file; a syntax error becomes a one-line :class:`ScenarioError`."""
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"cannot read {path}: {exc.strerror if isinstance(exc, OSError) else 'not text'}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "malformed YAML"
        raise ScenarioError(f"{path} is not valid YAML: {problem}{where}") from None


def scenario_from_dict(doc: Any, path: Path | None = None, check_poses: bool = True) -> Scenario:
    """Validate a parsed scenario document and build its formation and world (see :func:`load_scenario`)."""
    if not isinstance(doc, dict):
        raise ScenarioError(f"a scenario must be a mapping with map, formation and mission sections, "
                            f"got {type(doc).__name__}")
    try:
        spec = ScenarioSpec.model_validate(doc)
    except ValidationError as exc:
        raise _first_error(exc) from None
    formation = formation_from_spec(spec.formation, "formation")
    world, names = _build_world(spec.map, path)
    name = spec.name or (path.stem if path else "scenario")
    sc = Scenario(name, spec, path, formation, world, names)
    _check_mission(sc, check_poses)
    return sc


def formation_from_spec(fs: FormationSpec, where: str) -> Formation:
    """Build a :class:`Formation` from its section; errors carry the key path."""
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
    return f


def load_formation(name_or_path: str | Path) -> Formation:
    """Load a formation from a scenario (its ``formation`` section) or a formation-only YAML file
    with the keys of that section (``r``, ``edges``, ``leaders``, ``robot_radius``)."""
    path = resolve(name_or_path)
    doc = read_yaml(path)
    if isinstance(doc, dict) and "formation" in doc:
        return load_scenario(path, check_poses=False).formation
    if not isinstance(doc, dict):
        raise ScenarioError(f"{path}: expected a scenario or a formation mapping (r, edges, leaders)")
    try:
        fs = FormationSpec.model_validate(doc)
    except ValidationError as exc:
        raise _first_error(exc) from None
    return formation_from_spec(fs, "")


def _build_world(ms: MapSpec, path: Path | None) -> tuple[World, list[str]]:
    from formplan.maps import load_movingai_map, load_ros_map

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
        except MapError as exc:
            raise ScenarioError(exc.problem, "map.file") from None
        bounds = grid.bounds
        for k, (x0, y0, x1, y1) in enumerate(grid.rectangles()):
            obstacles.append(Obstacle.box([(x0 + x1) / 2, (y0 + y1) / 2], [x1 - x0, y1 - y0], 0.0, f"map cell block {k}"))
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


def _check_mission(sc: Scenario, check_poses: bool) -> None:
    m = sc.mission
    lo, hi = m.scale_range
    for which in ("start", "goal"):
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
            raise ScenarioError(f"robot {i} at {pts[i].tolist()} is outside the map", f"formation.initial_positions[{i}]")
        if sc.world.obstacles:
            near = sc.world.nearest(pts)
            hit = near.distance <= r
            if np.any(hit):
                i = int(np.flatnonzero(hit)[0])
                raise ScenarioError(f"robot {i} starts inside obstacle '{sc.obstacle_names[int(near.obstacle[i])]}'",
                                    f"formation.initial_positions[{i}]")
    n = sc.formation.n
    for k, loss in enumerate(sc.spec.faults.robot_loss):
        if loss.robot >= n:
            raise ScenarioError(f"robot {loss.robot} out of range for {n} robots", f"faults.robot_loss[{k}].robot")
    for k, s in enumerate(sc.radiation.sources):
        if not sc.world.inside_bounds(np.array(s.position))[0]:
            raise ScenarioError(f"source at {list(s.position)} is outside the map", f"radiation.sources[{k}].position")


def _first_error(exc: ValidationError) -> ScenarioError:
    err = exc.errors()[0]
    path = ""
    for part in err["loc"]:
        if isinstance(part, int):
            path += f"[{part}]"
        elif part in ("box", "circle", "polygon") and path.endswith("]"):
            continue  # the discriminated union's tag adds nothing for the user
        else:
            path += f".{part}" if path else str(part)
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    if err["type"] == "extra_forbidden":
        msg = "unknown key (check its spelling; unknown keys are not ignored)"
    elif err["type"] == "missing":
        msg = "required key is missing"
    elif err["type"] == "union_tag_invalid":
        msg = f"unknown obstacle type {err.get('input', {}).get('type')!r}; expected box, circle or polygon"
    elif err["type"] == "union_tag_not_found":
        msg = "obstacle needs a 'type' (box, circle or polygon)"
    inp = err.get("input")
    if err["type"] not in ("missing", "extra_forbidden", "union_tag_invalid", "union_tag_not_found") \
            and isinstance(inp, (int, float, str, bool)) and len(str(inp)) < 40:
        msg += f" (got {inp!r})"
    return ScenarioError(msg, path)
