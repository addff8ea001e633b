"""The scenario file's schema: one pydantic model per section, unknown keys forbidden.

Every setting a scenario can hold is declared here, with its unit, default and valid range; the
planner's APF-RRT* options take their defaults and checks from the planner's own declaration
(:class:`ompl_planners.APFRRTstarSettings`).

Every number is finite, and within a documented range, before anything reaches FCL, OMPL or numpy's
generators: coordinates and lengths at most :data:`MAX_LENGTH` in magnitude, durations at most
:data:`MAX_DURATION`, positive rates, gains and weights in ``[MIN_GAIN, MAX_GAIN]``, seeds in
``[0, SEED_LIMIT)``. The limits are far beyond any plant, and far enough from the floating-point range
that no product FCL or the planner forms of them overflows. A boolean is never taken for a number.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import (AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, ValidationInfo,
                      field_validator, model_validator)

from formplan.errors import FaultError, SearchError, SimulationError
from formplan.geometry.world import MAX_COORDINATE
from formplan.sensing.radiation import MAX_STRENGTH
from ompl_planners.apfrrtstar.settings import APFRRTstarSettings

#: Largest magnitude of a coordinate, a length [m] or an angle [rad] in a scenario (1000 km): the
#: world's own limit (:data:`formplan.geometry.world.MAX_COORDINATE`, what FCL is given).
MAX_LENGTH = MAX_COORDINATE


#: Longest duration or time limit [s] (about 11.6 days).
MAX_DURATION = 1.0e6


#: Shortest planner time limit [s]: below a millisecond a planner ends before its first sample.
MIN_TIME_LIMIT = 1.0e-3


#: Largest rate, gain, weight, scale or speed, in its own unit.
MAX_GAIN = 1.0e6


#: Smallest positive rate, gain, weight, scale or speed, in its own unit (``1 / MAX_GAIN``): the
#: products and squares the timing, the smoother and the MPC form of a few of them stay normal
#: floating-point numbers (``1e-300 ** 2`` is 0, and a speed limit of 0 stalls the timing).
MIN_GAIN = 1.0 / MAX_GAIN


#: Seeds are unsigned 32-bit integers: ``[0, SEED_LIMIT)`` (what numpy's and OMPL's generators take).
SEED_LIMIT = 2**32


#: Most robots in a formation.
MAX_ROBOTS = 1000


#: Most obstacles in a map, those of a map file's merged cells included.
MAX_OBSTACLES = 200_000


#: Most cells of an occupancy grid (a map image or a MovingAI grid).
MAX_GRID_CELLS = 50_000_000


#: Most vertices of one polygon obstacle.
MAX_POLYGON_POINTS = 1000


#: Most simulation steps of one run (``control.duration_max / control.dt``).
MAX_STEPS = 1_000_000


#: The map's larger side may be at most this many robot radii: the checker moves no robot more than
#: half a radius between two checked states, so a tiny robot on a huge map would need millions of
#: states per motion.
MAX_MAP_RADII = 1.0e4


def _number(v: Any) -> Any:
    """A boolean is not a number here (pydantic would read ``true`` as 1)."""
    if isinstance(v, bool):
        raise ValueError("expected a number, got a boolean")
    return v


_NoBool = BeforeValidator(_number)


def _not_tiny(v: float) -> float:
    """A positive rate, gain, weight, scale or speed is at least :data:`MIN_GAIN`."""
    if v < MIN_GAIN:
        raise ValueError(f"must be at least {MIN_GAIN:g}")
    return v


Positive = Annotated[float, Field(gt=0, le=MAX_GAIN, allow_inf_nan=False), _NoBool, AfterValidator(_not_tiny)]


NonNegative = Annotated[float, Field(ge=0, le=MAX_GAIN, allow_inf_nan=False), _NoBool]


Coordinate = Annotated[float, Field(ge=-MAX_LENGTH, le=MAX_LENGTH, allow_inf_nan=False), _NoBool]


Angle = Coordinate


#: Smallest length [m] (a size, a radius, a tolerance, a map cell): a micrometre.
MIN_LENGTH = 1.0e-6


Length = Annotated[float, Field(ge=MIN_LENGTH, le=MAX_LENGTH, allow_inf_nan=False), _NoBool]


NonNegativeLength = Annotated[float, Field(ge=0, le=MAX_LENGTH, allow_inf_nan=False), _NoBool]


Duration = Annotated[float, Field(gt=0, le=MAX_DURATION, allow_inf_nan=False), _NoBool]


NonNegativeDuration = Annotated[float, Field(ge=0, le=MAX_DURATION, allow_inf_nan=False), _NoBool]


Fraction = Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False), _NoBool]


Seed = Annotated[int, Field(ge=0, lt=SEED_LIMIT), _NoBool]


Index = Annotated[int, Field(ge=0, lt=2**31), _NoBool]


def Count(low: int, high: int) -> Any:  # noqa: N802  (a type, spelt like one)
    """An integer in ``[low, high]`` (booleans refused)."""
    return Annotated[int, Field(ge=low, le=high), _NoBool]


Point = tuple[Coordinate, Coordinate]


#: A finite number of any size: where the object built from the scenario checks the range itself and
#: names it better (the nominal shape ``formation.r``: :class:`formplan.formation.Formation`).
Finite = Annotated[float, Field(allow_inf_nan=False), _NoBool]


#: APF-RRT*'s defaults, which the planner section takes as its own.
_APF_DEFAULTS = APFRRTstarSettings()


class _KeyError(ValueError):
    """A check of a whole section that names the key at fault: ``key`` (relative to the section)
    joins the section's path in :func:`describe_validation_error`."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(message)
        self.key = key


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


def describe_validation_error(exc: ValidationError, prefix: str = "") -> tuple[str, str]:
    """The first error of a pydantic validation as ``(key path, message)`` in the scenario's words.

    ``prefix`` is the key path of the model that was validated (``"control"``); the path continues
    with the error's location (``control.mpc.q_track``, ``faults.robot_loss[1].time``).
    """
    err = exc.errors()[0]
    path = prefix
    cause = (err.get("ctx") or {}).get("error")
    loc = list(err["loc"]) + (cause.key.split(".") if isinstance(cause, _KeyError) else [])
    for part in loc:
        if isinstance(part, int):
            path += f"[{part}]"
        elif part in ("box", "circle", "polygon") and path.endswith("]"):
            continue  # the discriminated union's tag adds nothing for the user
        else:
            path += f".{part}" if path else str(part)
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    if isinstance(cause, _KeyError):
        return path, str(cause)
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
    return path, msg


class _NamedErrors(type(BaseModel)):
    """Constructing a settings section in code raises its stage's error, naming the scenario key.

    Only a direct call (``ControlSpec(dt=0)``) goes through here: a section validated as part of a
    scenario file raises pydantic's error, which the loader reports with its key path.
    """

    def __call__(cls, *args: Any, **kwargs: Any):
        try:
            return super().__call__(*args, **kwargs)
        except ValidationError as exc:
            path, msg = describe_validation_error(exc, cls._key)
            raise cls._error(f"{path}: {msg}") from None


class _Settings(_Section, metaclass=_NamedErrors):
    """A section that is also the runtime settings of the stage that reads it.

    Read from a scenario file, a bad value is reported by the loader with its key path. Built in
    code (``ControlSpec(dt=0)``), it raises the stage's error (:attr:`_error`) with the same
    ``section.key: problem`` message. Each field's docstring documents the scenario key.
    """

    model_config = ConfigDict(use_attribute_docstrings=True)
    _key: ClassVar[str] = ""
    _error: ClassVar[type[Exception]] = ValueError

    def replace(self, **changes: Any):
        """A copy with ``changes`` applied, validated like a new section (nested sections as dicts)."""
        return type(self)(**{**self.model_dump(), **changes})


class BoxSpec(_Section):
    """A rectangle: ``center`` [m], ``size`` = [width, height] [m], ``angle`` [rad] (0 = axis-aligned)."""

    type: Literal["box"]
    center: Point
    size: tuple[Length, Length]
    angle: Angle = 0.0
    name: str | None = None


class CircleSpec(_Section):
    """A disc (a tank, a pillar): ``center`` [m], ``radius`` [m]."""

    type: Literal["circle"]
    center: Point
    radius: Length
    name: str | None = None


class PolygonSpec(_Section):
    """A convex polygon through ``points`` [[x, y], ...] [m] (either orientation)."""

    type: Literal["polygon"]
    points: list[Point] = Field(min_length=3, max_length=MAX_POLYGON_POINTS)
    name: str | None = None


ObstacleSpec = Annotated[BoxSpec | CircleSpec | PolygonSpec, Field(discriminator="type")]


class MapFileSpec(_Section):
    """An occupancy-grid map file: a ROS ``map_server`` YAML or a MovingAI ``.map``.

    ``path`` is relative to the scenario file; ``format`` is inferred from the extension when omitted
    (``.yaml``/``.yml`` -> ros, ``.map`` -> movingai); ``cell_size`` [m] applies to MovingAI grids.
    """

    path: str = Field(min_length=1)
    format: Literal["ros", "movingai"] | None = None
    cell_size: Length = 1.0


class MapSpec(_Section):
    """The map: ``bounds`` [[xmin, xmax], [ymin, ymax]] or ``size`` [w, h] (origin at 0, 0) or a
    ``file``; plus any number of ``obstacles`` (added to those of the file)."""

    bounds: tuple[tuple[Coordinate, Coordinate], tuple[Coordinate, Coordinate]] | None = None
    size: tuple[Length, Length] | None = None
    file: MapFileSpec | None = None
    obstacles: list[ObstacleSpec] = Field(default_factory=list, max_length=MAX_OBSTACLES)

    @model_validator(mode="after")
    def _one_extent(self) -> MapSpec:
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


class FormationSpec(_Section):
    """The formation: nominal shape ``r`` [[x, y], ...] [m] of 4 to :data:`MAX_ROBOTS` robots (3
    leaders span the plane, and a formation has at least one follower), undirected ``edges``
    [[i, j], ...] (0-based) joining every robot, ``leaders`` (indices, at least 3), ``robot_radius``
    [m] and optional ``initial_positions`` [[x, y], ...] [m] where the robots start (not necessarily in
    formation)."""

    r: list[tuple[Finite, Finite]]
    edges: list[tuple[Index, Index]] = Field(min_length=1)
    leaders: list[Index]
    robot_radius: Length = 0.3
    initial_positions: list[Point] | None = None

    @field_validator("r")
    @classmethod
    def _robots(cls, v: list[tuple[float, float]]) -> list[tuple[float, float]]:
        if len(v) < 4:
            raise ValueError(f"a formation needs at least 4 robots (3 leaders that span the plane and a "
                             f"follower), got {len(v)}")
        if len(v) > MAX_ROBOTS:
            raise ValueError(f"at most {MAX_ROBOTS} robots, got {len(v)}")
        return v


class PoseSpec(_Section):
    """A formation pose: centre ``position`` [m], ``heading`` [rad], ``scale`` (and ``scale_y``)."""

    position: Point
    heading: Angle = 0.0
    scale: Positive = 1.0
    scale_y: Positive | None = None


class MissionSpec(_Section):
    """Start and goal poses and what the planner may change on the way.

    Parameters
    ----------
    start, goal:
        The formation's start and goal poses (a search has no goal: leave it out).
    mode:
        ``formation`` plans the formation's pose (x, y, heading, scale[, scale_y]); ``point`` plans one
        disc robot of ``formation.robot_radius`` on R² (the paper's Table 1); ``search`` looks for a
        source nobody has located, from ``start``, with the settings of the scenario's ``search``
        section (:class:`SearchSpec`), and has no ``goal``.
    goal_tolerance:
        Distance to the goal counted as reached [m] (the planner measures it in the pose space's
        metric, the simulation from the formation's centroid).
    heading_range:
        ``[low, high]`` headings the planner may use [rad].
    scale_range:
        ``[low, high]`` scales the planner may use [-]; the start and goal scales must lie inside.
    anisotropic_scale:
        Also plan ``scale_y`` (the paper's "affine compression").
    robot_margin:
        Distance kept between two robots beyond touching [m] (scaling down can make robots collide).
    clearance:
        Distance every robot keeps from obstacles where the map allows it [m] (the corridor planner's
        margin); where a door is narrower, the formation centres in it and the plan names the place
        and the clearance possible there.
    """

    start: PoseSpec
    goal: PoseSpec | None = None
    mode: Literal["formation", "point", "search"] = "formation"
    goal_tolerance: Length = 1.0
    heading_range: tuple[Angle, Angle] = (-math.pi, math.pi)
    scale_range: tuple[Positive, Positive] = (0.4, 1.2)
    anisotropic_scale: bool = False
    robot_margin: NonNegativeLength = 0.1
    clearance: NonNegativeLength = 0.3

    @field_validator("heading_range", "scale_range")
    @classmethod
    def _ordered(cls, v: tuple[float, float], info: ValidationInfo) -> tuple[float, float]:
        if not v[0] < v[1]:
            raise ValueError(f"range must be [low, high] with low < high, got {list(v)}")
        if info.field_name == "heading_range" and not (-math.pi - 1e-9 <= v[0] and v[1] <= math.pi + 1e-9):
            raise ValueError(f"must lie within [-pi, pi] = [-3.14159, 3.14159] rad, got {list(v)} "
                             "(headings are in radians)")
        return v

    @model_validator(mode="after")
    def _headings_in_range(self) -> MissionSpec:
        if self.mode == "search" and self.goal is not None:
            raise _KeyError("goal", "a search mission has no goal (where the source is, is what it finds): "
                            "remove the key, or use mode: formation")
        if self.mode != "search" and self.goal is None:
            raise _KeyError("goal", "required key is missing")
        lo, hi = self.heading_range
        for which in self.poses:
            h = getattr(self, which).heading
            if not lo <= h <= hi:
                raise _KeyError(f"{which}.heading", f"{h:g} is outside heading_range [{lo:g}, {hi:g}] "
                                "(headings are in radians)")
        return self


    @property
    def poses(self) -> tuple[str, ...]:
        """The poses the mission names: ``("start", "goal")``, or ``("start",)`` for a search."""
        return ("start",) if self.goal is None else ("start", "goal")


class PlannerSpec(_Section):
    """Planner settings: ``name`` of the planner (``corridor``: the formation's centre first, then its
    shape in convex regions, APF-RRT* for a point robot; or APF-RRT* / a stock planner on the pose
    space), ``time_limit`` [s] (at most :data:`MAX_DURATION`; there is no unlimited time), ``seed``
    (``[0, 2**32)``), ``smooth`` (smooth the path), and the options of APF-RRT* a scenario can set
    (:attr:`APF_OPTIONS`), whose defaults and
    valid values are :class:`ompl_planners.APFRRTstarSettings`'s: step ``range`` [m], ``goal_bias``
    (probability of sampling the goal), gains ``k_att``, ``k_rep`` and ``influence_range`` [m],
    ``max_repulsion`` (the field's saturation in steps; null here = eq. 8 as printed for a point robot,
    1 for a formation), ``max_iterations`` (null = until the time limit)."""

    #: The fields of :class:`ompl_planners.APFRRTstarSettings` that a scenario sets.
    APF_OPTIONS: ClassVar[tuple[str, ...]] = ("range", "goal_bias", "k_att", "k_rep", "influence_range",
                                              "max_repulsion", "max_iterations")

    name: str = "corridor"
    time_limit: Annotated[float, Field(ge=MIN_TIME_LIMIT, le=MAX_DURATION, allow_inf_nan=False), _NoBool] = 5.0
    range: Annotated[float, _NoBool] | None = _APF_DEFAULTS.range
    goal_bias: Annotated[float, _NoBool] = _APF_DEFAULTS.goal_bias
    k_att: Annotated[float, _NoBool] = _APF_DEFAULTS.k_att
    k_rep: Annotated[float, _NoBool] | None = _APF_DEFAULTS.k_rep
    influence_range: Annotated[float, _NoBool] | None = _APF_DEFAULTS.influence_range
    max_repulsion: Annotated[float, _NoBool] | None = _APF_DEFAULTS.max_repulsion
    max_iterations: Annotated[int, _NoBool] | None = _APF_DEFAULTS.max_iterations
    seed: Seed = 1
    smooth: bool = True

    @field_validator(*APF_OPTIONS)
    @classmethod
    def _apf_option(cls, v: Any, info: ValidationInfo) -> Any:
        why = APFRRTstarSettings.problem(info.field_name, v)
        if why is not None:
            raise ValueError(why)
        limit = 10**9 if info.field_name == "max_iterations" else MAX_LENGTH  # the scenario's magnitude rule
        if v is not None and abs(v) > limit:
            raise ValueError(f"must be at most {limit:g}")
        return v

    def apf_options(self) -> dict[str, Any]:
        """``{name: value}`` of the section's :attr:`APF_OPTIONS`."""
        return {k: getattr(self, k) for k in self.APF_OPTIONS}


class MPCSpec(_Settings):
    """The leaders' MPC weights (scenario key ``control.mpc``).

    The engine's :class:`mpc.MPCSettings` is built from these and from ``control``'s horizon, step
    and limits where the leaders' MPC is made (:class:`formplan.control.MPCLeaders`).
    """

    _key: ClassVar[str] = "control.mpc"
    _error: ClassVar[type[Exception]] = SimulationError

    q_track: Positive = 10.0
    """Weight of the squared position error [1/m²]."""
    r_rate: Positive = 1e-3
    """Weight of the squared input change ``|u_k - u_(k-1)|²`` [s²/m²]; positive (it alone makes the
    MPC's QP strictly convex in the inputs)."""
    terminal_weight: Positive = 1.0
    """Multiplier of ``q_track`` at the horizon's last step [-]."""
    accel_factor: Positive = 2.0
    """The MPC's acceleration bound as a multiple of ``a_max`` [-]. The reference is timed at
    ``reference_speed * a_max``; the rest lets the leaders correct."""


class ControlSpec(_Settings):
    """Control, timing and the closed loop (scenario key ``control``); also the loop's runtime settings.

    :class:`formplan.sim.SimulationSettings` is this class.
    """

    _key: ClassVar[str] = "control"
    _error: ClassVar[type[Exception]] = SimulationError

    dt: Annotated[float, Field(gt=0, le=1.0, allow_inf_nan=False), _NoBool] = 0.05
    """Simulation step [s], in ``(0, 1]``."""
    control_dt: Annotated[float, Field(gt=0, le=10.0, allow_inf_nan=False), _NoBool] = 0.1
    """Leader controller (MPC) step [s]; a multiple of ``dt``, at most 10 s."""
    horizon: Count(1, 1000) = 20
    """MPC horizon [steps of ``control_dt``], 1 to 1000."""
    v_max: Positive = 1.0
    """Every robot's top speed [m/s]."""
    a_max: Positive = 0.5
    """Tangential acceleration limit [m/s²] (timing and the MPC)."""
    a_lat_max: Positive = 0.3
    """Lateral acceleration limit of every robot in turns [m/s²] (timing)."""
    scale_rate_max: Positive = 0.05
    """Largest scaling rate [1/s] (timing)."""
    gain: Positive = 1.0
    """Follower gain ``k`` of eq. (5) [1/s] (the paper's law has 1)."""
    motor_rate_max: Positive = 10.0
    """Largest motor rate ``|beta_dot|``, ``|phi_dot|`` [rad/s]."""
    speed_limits: bool = True
    """True: the reference is timed under every robot's speed, turn and scaling limits and the leaders
    run the MPC; False: the paper's baseline, the formation's centre timed at ``v_max`` and a plain
    proportional leader tracker with the global speed cap."""
    duration_max: Duration = 600.0
    """Hard stop of the simulation [s]; at least one and at most :data:`MAX_STEPS` steps of ``dt``."""
    hold_time: NonNegativeDuration = 10.0
    """The reference holds the start pose this long while the scattered robots assemble [s]."""
    reference_speed: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False), _NoBool, AfterValidator(_not_tiny)] = 0.8
    """The reference is timed at this fraction of ``v_max`` [-], in ``[MIN_GAIN, 1]``; the rest is
    headroom to correct."""
    tail_time: NonNegativeDuration = 5.0
    """Simulated time after the reference ends, while the formation settles at the goal [s]."""
    tracker_gain: Positive = 1.0
    """``k_p`` of the baseline's proportional leader tracker ``u = pdot* + k_p (p* - p)`` [1/s]."""
    estimate_interval: Duration = 2.0
    """The live source estimate is refined every this many seconds of data [s]."""
    converge_threshold: Length = 0.5
    """Convergence: the tracking error stays below this [m] ..."""
    converge_window: Duration = 5.0
    """... for at least this long [s]."""
    message_rounds: Count(1, 100) = 4
    """Neighbour message exchanges per simulation step (1 to 100); eq. (5) is evaluated once per
    exchange, each a Jacobi sweep of the followers' velocity system, so more rounds track the
    centralised velocities more closely."""
    follower_mode: Literal["distributed", "centralised"] = "distributed"
    """``distributed``: eq. (5) from neighbour messages only; ``centralised``: the reference solve."""
    message_prediction: Literal["reference", "own-motion", "none"] = "reference"
    """How a follower brings a neighbour's stale (delayed, or lost since) message up to its own clock
    before eq. (5) uses it. ``reference``: every robot carries the timed reference; a follower adds the
    change of the neighbour's reference position and velocity since the stamp, and starts each step's
    sweeps from its last command plus its own reference velocity change (this part acts without faults
    too). ``own-motion``: shift the neighbour's position by the follower's own displacement since the
    stamp. ``none``: eq. (5) exactly as the paper writes it."""
    prediction_horizon: NonNegativeDuration = 1.0
    """How far back a follower keeps its own positions (``own-motion``: older stamps are clipped to it)
    or the reference evaluated ahead of time (``reference``: older stamps are evaluated directly) [s];
    at most ``duration_max`` (the buffer holds that many steps of every robot)."""
    mpc: MPCSpec = Field(default_factory=MPCSpec)
    """The leaders' MPC weights."""

    @field_validator("control_dt")
    @classmethod
    def _multiple_of_dt(cls, v: float, info: ValidationInfo) -> float:
        dt = info.data.get("dt")
        if dt is not None:
            ratio = v / dt
            if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
                raise ValueError(f"must be a multiple of dt = {dt:g} s")
        return v

    @field_validator("duration_max")
    @classmethod
    def _steps(cls, v: float, info: ValidationInfo) -> float:
        dt = info.data.get("dt")
        if dt is not None and v / dt > MAX_STEPS:
            raise ValueError(f"{v:g} s is {v / dt:.3g} steps of dt = {dt:g} s, more than {MAX_STEPS:.0e}; "
                             "raise dt or lower duration_max")
        if dt is not None and v < dt:
            raise ValueError(f"must be at least one step of dt = {dt:g} s")
        return v

    @field_validator("prediction_horizon")
    @classmethod
    def _within_the_run(cls, v: float, info: ValidationInfo) -> float:
        longest = info.data.get("duration_max")
        if longest is not None and v > longest:
            raise ValueError(f"must be at most duration_max = {longest:g} s (a follower would keep more "
                             "steps than the run has)")
        return v

    @property
    def control_every(self) -> int:
        """Simulation steps per control step."""
        return int(round(self.control_dt / self.dt))


class SourceSpec(_Section):
    """A point radiation source at ``position`` [m] of ``strength`` S [Bq] (photons per second)."""

    position: Point
    strength: Annotated[float, Field(gt=0, le=MAX_STRENGTH, allow_inf_nan=False), _NoBool]


#: A linear attenuation coefficient [1/m] at 662 keV, or a material whose documented value
#: (:data:`formplan.sensing.MATERIALS`) it stands for.
Attenuation = Literal["concrete", "steel", "air", "none"] | Annotated[float, Field(ge=0, le=MAX_GAIN,
                                                                                   allow_inf_nan=False), _NoBool]


class ShieldingSpec(_Section):
    """Obstacles' attenuation of the source's photons (scenario key ``radiation.shielding``): ``default`` the
    coefficient μ [1/m] or material (``concrete`` 17.7 /m, ``steel`` 57.5 /m, ``air``/``none`` 0) of every
    obstacle not named in ``obstacles`` (map-file obstacles among them); ``obstacles`` a mapping from an
    obstacle's name to its own coefficient or material."""

    default: Attenuation = "concrete"
    obstacles: dict[str, Attenuation] = Field(default_factory=dict, max_length=MAX_OBSTACLES)


class RadiationSpec(_Section):
    """Radiation field and detectors: ``sources``; detector ``efficiency`` η [m²] (effective area times
    intrinsic efficiency); air ``attenuation`` μ [1/m] (0.0100 for 662 keV); ``background`` B [counts/s];
    ``detector_radius`` [m] (closest distance used in the count model); ``dose_per_count`` [µSv/h per cps];
    ``max_dose_rate`` [µSv/h] the detector's range (readings above are flagged saturated);
    ``max_source_depth`` [m] how deep inside an obstacle a source may sit (a leaking tank);
    ``shielding`` the obstacles' attenuation (:class:`ShieldingSpec`; absent: obstacles do not shield)."""

    sources: list[SourceSpec] = Field(default_factory=list, max_length=1000)
    efficiency: Positive = 1.0e-4
    attenuation: NonNegative = 0.0100
    background: NonNegative = 0.5
    detector_radius: Annotated[float, Field(ge=1e-3, le=MAX_LENGTH, allow_inf_nan=False), _NoBool] = 0.1
    dose_per_count: Positive = 0.01
    max_dose_rate: Annotated[float, Field(gt=0, le=1e30, allow_inf_nan=False), _NoBool] = 1.0e5
    max_source_depth: NonNegativeLength = 1.5
    shielding: ShieldingSpec | None = None


class RobotLossSpec(_Settings):
    """A loss event (scenario key ``faults.robot_loss[i]``): the robot stops dead and becomes an
    obstacle for the others. :class:`formplan.sim.RobotLoss` is this class."""

    _key: ClassVar[str] = "faults.robot_loss"
    _error: ClassVar[type[Exception]] = FaultError

    robot: Index
    """Index of the robot in the scenario's formation."""
    time: NonNegativeDuration
    """When it stops [s]."""


class FaultsSpec(_Settings):
    """What goes wrong (scenario key ``faults``); also the runtime fault settings.

    :class:`formplan.sim.FaultSettings` is this class. ``seed`` seeds the fault generators apart from
    the detectors' Poisson counts, so a fault-free run is unchanged by adding this section.
    """

    _key: ClassVar[str] = "faults"
    _error: ClassVar[type[Exception]] = FaultError

    message_loss: Fraction = 0.0
    """Probability that a directed neighbour link is down for a step [-]; the follower keeps the last
    message the link delivered."""
    message_delay: Count(0, MAX_STEPS) = 0
    """Delay of every neighbour message [steps of ``dt``]."""
    detector_noise: NonNegative = 0.0
    """Relative standard deviation of each count's Gaussian gain error [-] (0: none)."""
    detector_dropout: Fraction = 0.0
    """Probability that a robot's reading of a step is missing [-]."""
    robot_loss: tuple[RobotLossSpec, ...] = ()
    """The loss events ``[{robot: i, time: t}]``, any order, one per robot (:attr:`losses` is in time order)."""
    seed: Seed = 0
    """Seed of the fault generators (links and detectors), in ``[0, 2**32)``."""
    detection_delay: NonNegativeDuration = 0.5
    """Time from a robot's loss to its neighbours noticing it (a heartbeat timeout) [s]; until then
    they use its last messages and the structure is unchanged."""
    avoid_gain: Positive = 1.0
    """Gain of the barrier filter round lost robots [1/s]."""
    avoid_margin: NonNegativeLength = 0.1
    """Clearance kept from a lost robot's sphere beyond contact [m]."""
    keep_apart_margin: NonNegativeLength = 0.05
    """Gap kept between two running robots' spheres after a loss [m]: the last line of defence when a
    fault pushes robots out of shape."""
    keep_apart_gain: Positive = 10.0
    """Gain of the mutual and the obstacle barriers [1/s]: two robots may close in at most this times
    their gap beyond the margin, so a high gain acts only just before contact (``gain * dt < 1``)."""
    obstacle_margin: NonNegativeLength = 0.01
    """Clearance from the map's obstacles held by the obstacle barrier after a loss [m]; below the
    planner's inflation, so a robot on its planned path is not held."""
    recovery_margin: NonNegative = 0.3
    """Normalised stress margin the re-designed structure must reach after a loss [-]; edges are added
    until it does."""

    @field_validator("robot_loss")
    @classmethod
    def _one_loss_per_robot(cls, v: tuple[RobotLossSpec, ...]) -> tuple[RobotLossSpec, ...]:
        robots = [x.robot for x in v]
        if len(set(robots)) != len(robots):
            raise ValueError(f"robot {max(set(robots), key=robots.count)} is lost twice")
        return v

    @property
    def losses(self) -> tuple[RobotLossSpec, ...]:
        """The loss events in time order (ties by robot)."""
        return tuple(sorted(self.robot_loss, key=lambda x: (x.time, x.robot)))

    @property
    def messages(self) -> bool:
        """True when neighbour messages go through a faulty channel (loss, delay or a dead robot)."""
        return self.message_loss > 0 or self.message_delay > 0 or bool(self.robot_loss)

    @property
    def detectors(self) -> bool:
        """True when detector readings are corrupted or can be missing."""
        return self.detector_noise > 0 or self.detector_dropout > 0 or bool(self.robot_loss)

    @property
    def any(self) -> bool:
        """True when any fault is configured (False: the simulation is the fault-free loop, bit for bit)."""
        return self.messages or self.detectors

    def generators(self) -> tuple[np.random.Generator, np.random.Generator]:
        """Independent generators ``(links, detectors)`` spawned from ``seed``."""
        a, b = np.random.SeedSequence(self.seed).spawn(2)
        return np.random.default_rng(a), np.random.default_rng(b)

    def as_dict(self) -> dict[str, Any]:
        """Plain-JSON view (the ``faults.settings`` block of ``summary.json``)."""
        return {"message_loss": self.message_loss, "message_delay_steps": self.message_delay,
                "detector_noise": self.detector_noise, "detector_dropout": self.detector_dropout,
                "robot_loss": [{"robot": x.robot, "time_s": x.time} for x in self.losses],
                "seed": self.seed, "detection_delay_s": self.detection_delay,
                "avoid_gain_per_s": self.avoid_gain, "avoid_margin_m": self.avoid_margin,
                "keep_apart_margin_m": self.keep_apart_margin, "keep_apart_gain_per_s": self.keep_apart_gain,
                "obstacle_margin_m": self.obstacle_margin,
                "recovery_margin": self.recovery_margin}


#: Longest scenario name: it becomes part of a directory name (``runs/<name>-<UTC time>/``).
MAX_NAME_LENGTH = 100


def _name_problem(name: str) -> str | None:
    """What makes ``name`` unfit to name an output directory, or None."""
    if not 1 <= len(name) <= MAX_NAME_LENGTH:
        return f"must be 1 to {MAX_NAME_LENGTH} characters long, got {len(name)}"
    bad = sorted({c for c in name if not (c.isalnum() or c in " ._-+")})
    if bad:
        return (f"may hold letters, digits, spaces and . _ - + only, not {''.join(bad)!r} "
                "(it names the output directory)")
    if name[0] in ".- " or name[-1] == " ":
        return "must not start with '.', '-' or a space, nor end with a space (it names the output directory)"
    return None


def safe_name(text: str) -> str:
    """``text`` made fit to name an output directory: characters :func:`_name_problem` refuses become
    ``-``, leading dots, dashes and spaces go; ``"scenario"`` if nothing is left."""
    name = "".join(c if (c.isalnum() or c in " ._-+") else "-" for c in text)[:MAX_NAME_LENGTH]
    name = name.lstrip(".- ").rstrip(" ")
    return name or "scenario"


#: A source strength [Bq].
Strength = Annotated[float, Field(gt=0, le=MAX_STRENGTH, allow_inf_nan=False), _NoBool]


class SearchSpec(_Settings):
    """How a search mission looks for a source (scenario key ``search``; used when ``mission.mode`` is
    ``search``). :class:`formplan.search.SearchSettings` is this class."""

    _key: ClassVar[str] = "search"
    _error: ClassVar[type[Exception]] = SearchError

    strategy: Literal["information", "lawnmower"] = "information"
    """``information``: each leg goes to the reachable formation pose of most expected information per
    second of driving; ``lawnmower``: a boustrophedon sweep of the region (the baseline)."""
    region: list[Point] | None = Field(default=None, min_length=3, max_length=MAX_POLYGON_POINTS)
    """The search region, a polygon ``[[x, y], ...]`` [m] (either orientation; default: the whole map).
    The source is looked for inside it, and the search's targets lie in it."""
    level: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False), _NoBool] = 0.95
    """Probability of the credible region the stopping rule and the report use [-]."""
    stop_radius: Length = 1.0
    """Stopping rule: the source counts as located when the credible disc's radius is at most this [m]."""
    time_budget: Duration = 1800.0
    """Longest search [s] (driving time, the final approach included)."""
    dose_budget: Positive = 100.0
    """Largest cumulative dose of any robot [µSv]; the search stops before a robot would exceed it."""
    sensing_interval: Duration = 1.0
    """Counting time of one reading of every robot, and the estimator's update period [s]."""
    replan_interval: Duration = 30.0
    """Longest drive [s] on a leg before the next target is chosen (``information`` only)."""
    candidates: Count(1, 10_000) = 48
    """Formation poses scored for each leg (``information``)."""
    lane_spacing: Length | None = None
    """Distance between two lawnmower lanes [m] (default: the formation's width at ``scale`` plus
    twice ``mission.clearance``, at least 10 m)."""
    scale: Positive = 1.0
    """Scale of the formation while it searches [-], clipped to ``mission.scale_range``; a pose where the
    formation does not fit at this scale uses the largest scale that fits."""
    standoff: NonNegativeLength = 2.0
    """Closest distance [m] of any robot to the estimated source when the formation surrounds it at the end."""
    particles: Count(10, 1_000_000) = 2000
    """Particles of the source posterior (:class:`~formplan.sensing.SourcePosterior`)."""
    strength_bounds: tuple[Strength, Strength] = (1.0e8, 1.0e11)
    """The prior's strength range ``[low, high]`` [Bq] (log-uniform). Its low end is the weakest source
    the search must find, and it sets how close the formation must pass a place to rule it out: readings
    of background only rule out a 1e8 Bq source within about 10 m, a 1e6 Bq one only within 1 m."""
    background_bounds: tuple[NonNegative, Positive] = (0.0, 5.0)
    """The prior's background range ``[low, high]`` [counts/s] (uniform)."""
    seed: Seed = 0
    """Seed of the posterior's particles and of the candidate poses."""

    @model_validator(mode="after")
    def _ordered(self) -> SearchSpec:
        for key in ("strength_bounds", "background_bounds"):
            lo, hi = getattr(self, key)
            if not hi > lo:
                raise _KeyError(key, f"expected [low, high] with low < high, got {[lo, hi]}")
        if self.region is not None:
            pts = np.asarray(self.region, float)
            x, y = pts[:, 0], pts[:, 1]
            area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
            if not area > 0:
                raise _KeyError("region", "the polygon has no area (its points are collinear or repeated)")
        return self


class ScenarioSpec(_Section):
    """A whole scenario file.

    Parameters
    ----------
    name:
        The scenario's name (default: the file's stem). It names the output directories of
        ``formplan run`` and ``formplan plan``, so it is a plain name: 1 to :data:`MAX_NAME_LENGTH`
        letters, digits, spaces and ``. _ - +``, not starting with ``.``, ``-`` or a space.
    description:
        One line of text.
    map, formation, mission:
        The required sections (:class:`MapSpec`, :class:`FormationSpec`, :class:`MissionSpec`).
    planner, control, radiation, faults, search:
        The optional sections (:class:`PlannerSpec`, :class:`ControlSpec`, :class:`RadiationSpec`,
        :class:`FaultsSpec`, :class:`SearchSpec`), each with its defaults when left out.
    """

    name: str | None = None
    description: str = ""
    map: MapSpec
    formation: FormationSpec
    mission: MissionSpec
    planner: PlannerSpec = Field(default_factory=PlannerSpec)
    control: ControlSpec = Field(default_factory=ControlSpec)
    radiation: RadiationSpec = Field(default_factory=RadiationSpec)
    faults: FaultsSpec = Field(default_factory=FaultsSpec)
    search: SearchSpec = Field(default_factory=SearchSpec)

    @field_validator("name")
    @classmethod
    def _plain_name(cls, v: str | None) -> str | None:
        why = None if v is None else _name_problem(v)
        if why:
            raise ValueError(why)
        return v
