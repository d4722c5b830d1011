"""The mission: one grasping task as frozen dataclasses, each checked when it is built.

One dataclass per table of the mission file (``groundstation/config/mission_file.py`` reads and
writes the file). Field names are the file's keys, with the unit in the name (``speed_m_s``,
``window_s``, ``yaw_rad``), so an error path such as ``grasp.window_s`` names both the key in
the file and the attribute in the code. Every check runs in ``__post_init__``: a mission
built in Python is held to the same rules as one read from a file. A refusal is a
:class:`~groundstation.config.mission_checks.MissionError` (a
:class:`~groundstation.errors.ConfigError`) listing every fault of the table, one per line,
each starting with the dotted field path and saying what kind of fault it is ("wrong type",
"out of range", ...); the value checks are in :mod:`groundstation.config.mission_checks`.

Frames: positions are in the inertial (motion-capture) frame, z up, in metres; yaw is about
+z in radians. Defaults are the paper's (Sec. VI) unless a field says otherwise. Equation
numbers follow the project's convention (DESIGN.md): grasp condition eq. 9, costs eq. 10,
bounds eq. 11, relaxed complementarity eq. 14.
"""

import enum
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import ClassVar

from groundstation.config.mission_checks import (
    CM,
    GRAMS,
    KMH,
    MS,
    Checks,
    Fault,
    MissionError,
    choice,
    describe,
    fault,
    integer,
    real,
    speed_schedule,
    string,
    vector,
    weights,
    yaw,
)

# ---------------------------------------------------------------------------------------
# The tables of a mission.
# ---------------------------------------------------------------------------------------


class PathKind(enum.Enum):
    """Where the UGV's reference path comes from."""

    PAPERCLIP = "paperclip"
    """The lab's paperclip: straights x = ±0.8 m for |y| ≤ 0.7 m joined by semicircles of
    radius 0.8 m about (0, ±0.7) m, perimeter ≈ 7.83 m (lab §6; the paper's paperclip figure)."""
    POINTS = "points"
    """A closed path through ``UgvSpec.path_points_m``."""


class TerrainKind(enum.Enum):
    """The ground under the UGV."""

    FLAT = "flat"
    ROUGH = "rough"
    """Revealed part by part while the UGV drives (paper Sec. VI-B)."""


def _path_points(path: str, value: object) -> tuple[tuple[float, float], ...]:
    """A closed path: ≥ 4 finite (x, y) points and no zero-length segment; () for none."""
    if isinstance(value, str | bytes) or not isinstance(value, Sequence):
        raise fault(path, f"wrong type: expected an array of [x, y] points, got {describe(value)}")
    points = tuple(vector(f"{path}[{i}]", point, 2) for i, point in enumerate(value))
    if points and len(points) < 4:
        raise fault(path, f"wrong length: a closed path needs at least 4 points, got {len(points)}")
    for i, point in enumerate(points):
        if point == points[(i + 1) % len(points)]:
            what = f"points {i} and {i + 1} coincide"
            if i == len(points) - 1:
                what = "the path closes by itself; do not repeat the first point at the end"
            raise fault(path, f"zero-length segment: {what}")
    return points


def _height_range(path: str, value: object) -> tuple[float, ...]:
    """Terrain heights [lo, hi] [m], each within [0, 0.5]."""
    heights = vector(path, value, 2)
    for i, height in enumerate(heights):
        real(f"{path}[{i}]", height, 0.0, 0.5, "m", hint=CM)
    return heights


VALIDATED_UGV_SPEED_M_S = 1.0
"""Fastest UGV speed the twin is validated for [m/s]: its UGV is tested on the paperclip at
0.5, 0.8 and 1.0 m/s (tests/test_twin_ugv.py), the mission class campaign spans 0.3–1.0 m/s
(scenarios/campaigns/mission_class.toml), and the paper drives 0.5–1.0 m/s."""


@dataclass(frozen=True)
class UgvSpec:
    """How the ground vehicle carrying the payload drives: table ``[ugv]``."""

    SECTION: ClassVar[str] = "ugv"

    speed_m_s: float
    """Reference speed along the path [m/s], in (0, 3]; the paper drives 0.5–1.0 m/s."""
    path: PathKind = PathKind.PAPERCLIP
    """Reference path; a file that gives only ``path_points_m`` means ``POINTS``."""
    path_points_m: tuple[tuple[float, float], ...] = ()
    """Closed path as (x, y) points [m; inertial frame], at least 4, the last joined to the
    first (do not repeat the first point); inside the arena. Empty for the paperclip."""
    start_arc_length_m: float = 0.0
    """Arc length along the path where the UGV starts [m], ≥ 0."""
    payload_yaw_on_trailer_rad: float = 0.0
    """Initial yaw of the payload relative to the trailer [rad], in [−2π, 2π]."""

    def __post_init__(self) -> None:
        with Checks(self) as check:
            check("speed_m_s", real, 0.0, 3.0, "m/s", lo_open=True, hint=KMH)
            check("path", choice, PathKind)
            check("path_points_m", _path_points)
            check("start_arc_length_m", real, 0.0, 1e4, "m")
            check("payload_yaw_on_trailer_rad", yaw)
        with Checks(self) as check:
            if self.path is PathKind.PAPERCLIP and self.path_points_m:
                check.fault("ugv.path_points_m", 'conflicts with path = "paperclip"; give one')
            if self.path is PathKind.POINTS and not self.path_points_m:
                check.fault("ugv.path_points_m", 'missing required field (path = "points")')


@dataclass(frozen=True)
class TerrainSpec:
    """The ground the UGV drives on: table ``[terrain]`` (rough terrain: paper Sec. VI-B)."""

    SECTION: ClassVar[str] = "terrain"
    ROUGH_KEYS: ClassVar[tuple[str, ...]] = (
        "parts",
        "height_range_m",
        "grid_spacing_m",
        "min_reveal_interval_s",
        "seed",
    )
    """Keys a mission file may give only with ``kind = "rough"``."""

    kind: TerrainKind = TerrainKind.FLAT
    """Flat ground, or rough terrain revealed part by part."""
    parts: int = 6
    """Number of terrain parts revealed one after another (paper: 6)."""
    height_range_m: tuple[float, float] = (0.0, 0.12)
    """Range [lo, hi] of the random node heights [m], within [0, 0.5] (paper: [0, 0.12])."""
    grid_spacing_m: float = 0.25
    """Spacing of the uniform grid of height nodes, joined by flat facets [m] (paper: 0.25)."""
    min_reveal_interval_s: float = 1.4
    """Least time between two revealed parts [s]; the paper's worst-case replanning time."""
    seed: int = 0
    """Seed of the random heights, so that a rough mission is reproducible."""

    def __post_init__(self) -> None:
        with Checks(self) as check:
            check("kind", choice, TerrainKind)
            check("parts", integer, 1, 100)
            check("height_range_m", _height_range)
            check("grid_spacing_m", real, 0.0, 5.0, "m", lo_open=True, hint=CM)
            check("min_reveal_interval_s", real, 0.0, 60.0, "s")
            check("seed", integer, 0, 2**63 - 1)
        with Checks(self) as check:
            lo, hi = self.height_range_m
            if lo > hi:
                check.fault("terrain.height_range_m", f"reversed: lo {lo:g} m > hi {hi:g} m")
            if self.kind is TerrainKind.FLAT:
                for name in self.ROUGH_KEYS:
                    if getattr(self, name) != getattr(TerrainSpec, name):
                        message = 'only used with kind = "rough", but kind is "flat"'
                        check.fault(f"terrain.{name}", message)


MAX_DURATION_S = 120.0
"""Longest accepted mission [s]: far beyond the paper's 17 s, well inside one battery."""

MAX_LIFT_M_S = 0.5
"""Fastest accepted upward hook speed at the grasp [m/s]: the cup rises past the loop's top
bar (2.2 cm above its centre) in 0.04 s at this speed, before the stem has reached it."""


class GraspApproach(enum.Enum):
    """How the hook comes in when the payload's body x axis points away from its velocity
    (|ψ̄_p| > π/2, the second branch of eq. 9)."""

    LOOP_AXIS = "loop_axis"
    """ϑ = sgn(ψ̄_p)·π: along the payload's body x axis from its front, hook yaw ψ_p − ϑ and
    the relative velocity along the payload's −x axis. The payload's loop can only be threaded
    along its body x axis, so this is what the world's payload needs (the authors' lab code
    flips the yaw by π too)."""
    PAPER = "paper"
    """ϑ = sgn(ψ̄_p)·π/2 as printed in eq. (9): from the side, along the payload's y axis."""


@dataclass(frozen=True)
class GraspSpec:
    """When the grasp happens and how hard: table ``[grasp]`` (paper Sec. III-B)."""

    SECTION: ClassVar[str] = "grasp"

    window_s: tuple[float, float]
    """Grasp time window [T̲_g, T̄_g] [s], measured from the start of the trajectory."""
    duration_s: float
    """Duration T_f of the whole trajectory [s]; 0 < T̲_g ≤ T̄_g < T_f (Sec. III-B)."""
    zeta: float | tuple[tuple[float, float], ...]
    """Relative-velocity factor ζ > 0 of the grasp condition, eq. (9) [-]: the hook meets
    the payload at its velocity plus ζ times it turned onto the payload's x axis. Either one
    number or rows ``[speed_m_s, ζ]`` read piecewise linearly in the payload's horizontal
    speed (constant beyond the first and last row), see
    :func:`~groundstation.plan.forecast.approach_factor`."""
    lift_m_s: float = 0.15
    """Upward speed of the hook at the grasp, added to eq. (9)'s v_r [m/s] (ours; the paper's
    v_r is level). The cup then meets the loop's top bar from below and takes it up as the
    stem reaches it, instead of the stem striking the bar level, which at 0.7–0.9 m/s tips a
    light payload forward out of the hook (see :func:`~groundstation.plan.forecast.grasp_targets`).
    0 is the paper's condition."""
    approach: GraspApproach = GraspApproach.LOOP_AXIS
    """Eq. (9)'s second branch (|ψ̄_p| > π/2): ``"loop_axis"`` (default, ϑ = sgn(ψ̄_p)·π, along
    the payload's x axis, which its loop needs) or ``"paper"`` (ϑ = sgn(ψ̄_p)·π/2, from the
    side). See :class:`GraspApproach`."""

    def __post_init__(self) -> None:
        with Checks(self) as check:
            check("duration_s", real, 0.0, MAX_DURATION_S, "s", lo_open=True, hint=MS)
            check("window_s", vector, 2)
            check("zeta", speed_schedule)
            check("lift_m_s", real, 0.0, MAX_LIFT_M_S, "m/s")
            check("approach", choice, GraspApproach)
            if check.valid("window_s", "duration_s"):
                (lo, hi), duration = self.window_s, self.duration_s
                if lo > hi:
                    check.fault(
                        "grasp.window_s",
                        f"reversed: start {lo:g} s is after end {hi:g} s; write [T_g_lo, T_g_hi]",
                    )
                elif lo <= 0 or hi >= duration:
                    check.fault(
                        "grasp.window_s",
                        f"window [{lo:g}, {hi:g}] s is not inside (0, duration_s) = "
                        f"(0, {duration:g}) s; need 0 < T_g_lo <= T_g_hi < T_f",
                    )


@dataclass(frozen=True)
class TargetSpec:
    """Where the payload is taken: table ``[target]`` (r_L,f and ψ_f of Phase 3)."""

    SECTION: ClassVar[str] = "target"

    position_m: tuple[float, float, float]
    """Target r_L,f of the hook and payload [m; inertial frame]; inside the arena."""
    yaw_rad: float
    """Target yaw ψ_f of the drone [rad], in [−2π, 2π]."""

    def __post_init__(self) -> None:
        with Checks(self) as check:
            check("position_m", vector, 3)
            check("yaw_rad", yaw)


PLAUSIBLE_PAYLOAD_MASS_KG = (0.05, 0.2)
"""Payload masses [kg] the mission class campaign is flown with
(scenarios/campaigns/mission_class.toml); the paper's is 0.1."""


@dataclass(frozen=True)
class PayloadSpec:
    """The payload riding on the trailer: table ``[payload]``."""

    SECTION: ClassVar[str] = "payload"

    mass_kg: float
    """Payload mass m_load [kg], in (0, 0.5]; the paper's is 0.1 (lab §3.1 lists 0.01–0.1)."""

    def __post_init__(self) -> None:
        with Checks(self) as check:
            check("mass_kg", real, 0.0, 0.5, "kg", lo_open=True, hint=GRAMS)


@dataclass(frozen=True)
class DroneStartSpec:
    """Where the drone hovers when the mission begins: table ``[drone_start]``."""

    SECTION: ClassVar[str] = "drone_start"

    position_m: tuple[float, float, float]
    """Drone CoM [m; inertial frame] (the hook hangs a rod length below); inside the arena."""
    yaw_rad: float = 0.0
    """Drone yaw [rad], in [−2π, 2π]."""

    def __post_init__(self) -> None:
        with Checks(self) as check:
            check("position_m", vector, 3)
            check("yaw_rad", yaw)


_FAR_M = 20.0
"""A coordinate beyond this [m] is no lab's: the arena check then suggests mm or cm."""


@dataclass(frozen=True)
class ArenaSpec:
    """The box the planner may fly in (position part of ξ̃_d,min/max, eq. 11): ``[arena]``."""

    SECTION: ClassVar[str] = "arena"

    min_m: tuple[float, float, float] = (-2.5, -2.5, 0.05)
    """Lower corner [m; inertial frame]."""
    max_m: tuple[float, float, float] = (2.5, 2.5, 2.2)
    """Upper corner [m; inertial frame]; above ``min_m`` on every axis."""

    def __post_init__(self) -> None:
        with Checks(self) as check:
            check("min_m", vector, 3)
            check("max_m", vector, 3)
        with Checks(self) as check:
            for axis, lo, hi in zip("xyz", self.min_m, self.max_m, strict=True):
                if not lo < hi:
                    check.fault(
                        "arena.max_m",
                        f"out of range: on axis {axis} max {hi:g} m is not above min {lo:g} m",
                    )

    def contains(self, point: Sequence[float]) -> bool:
        """Whether ``point`` (x, y[, z]) [m] lies in the box, bounds included."""
        return all(lo <= p <= hi for p, lo, hi in zip(point, self.min_m, self.max_m, strict=False))

    def check_inside(self, path: str, point: Sequence[float]) -> None:
        """Raise a :class:`~groundstation.config.mission_checks.MissionError` naming ``path``
        unless ``point`` is in the box."""
        if self.contains(point):
            return
        axis = next(i for i, p in enumerate(point) if not self.min_m[i] <= p <= self.max_m[i])
        scaled = [("millimetres", 1e3), ("centimetres", 1e2)]
        guess = [unit for unit, k in scaled if self.contains([p / k for p in point])]
        if max(abs(p) for p in point) < _FAR_M:
            guess = []
        raise fault(
            path,
            f"out of range: ({', '.join(f'{p:g}' for p in point)}) m lies outside the arena: "
            f"{'xyz'[axis]} = {point[axis]:g} m is not in "
            f"[{self.min_m[axis]:g}, {self.max_m[axis]:g}] m" + (f"; {guess[0]}?" if guess else ""),
        )


PAPER_PLANNER_STATE_WEIGHTS = (1, 1, 1, 0.1, 0.1, 0.1, 0, 0, 3, 0.5, 0.5, 0.5, 0, 0, 1, 1)
"""diag W_Q = diag(I3, 0.1 I3, 0_2, 3, 0.5 I3, 0_2, I2) over ξ̃ (eq. 8) (paper Sec. VI-A)."""
PAPER_CONTROLLER_STATE_WEIGHTS = (10, 10, 10, 1, 1, 10, 0.1, 0.1, 0.1, 1, 1, 1, 0.1, 0.1, 0.1, 0.1)
"""diag 𝒲_Q = 𝒲_F = diag(10 I3, I2, 10, 0.1 I3, I3, 0.1 I4) over ξ (eq. 6) (Sec. VI-A)."""


@dataclass(frozen=True)
class PlannerSpec:
    """Trajectory-optimisation settings: table ``[planner]`` (defaults: paper Sec. VI-A)."""

    SECTION: ClassVar[str] = "planner"

    step_s: float = 0.05
    """Sampling time h of the RK4 multiple-shooting grid [s]."""
    delay_steps: int = 10
    """Delay T_d [steps of h] with which Phase 1 follows the payload."""
    state_weights: tuple[float, ...] = PAPER_PLANNER_STATE_WEIGHTS
    """16 diagonal entries of W_Q over ξ̃ = [r_L, ṙ_L, λ, ω, α, β, α̇, β̇] (eq. 10), ≥ 0."""
    input_weights: tuple[float, ...] = (20, 20, 20, 20)
    """4 diagonal entries of W_R over u = [F, τ_x, τ_y, τ_z] (eq. 10), ≥ 0."""
    slack_max: float = 1e-3
    """Bound ν_max of the complementarity slack, eq. (14), in [0, 0.01] [units of f_gr]."""

    def __post_init__(self) -> None:
        with Checks(self) as check:
            check("step_s", real, 0.0, 1.0, "s", lo_open=True, hint=MS)
            check("delay_steps", integer, 0, 10_000)
            check("state_weights", weights, 16)
            check("input_weights", weights, 4)
            check("slack_max", real, 0.0, 0.01, "")


@dataclass(frozen=True)
class ControllerSpec:
    """LTV-LQR tracking-controller settings: table ``[controller]`` (paper Sec. VI-A)."""

    SECTION: ClassVar[str] = "controller"

    state_weights: tuple[float, ...] = PAPER_CONTROLLER_STATE_WEIGHTS
    """16 diagonal entries of 𝒲_Q over ξ = [r, ṙ, λ, ω, α, β, α̇, β̇] (eq. 6), ≥ 0."""
    terminal_weights: tuple[float, ...] = PAPER_CONTROLLER_STATE_WEIGHTS
    """16 diagonal entries of the terminal weight 𝒲_F of the Riccati recursion, ≥ 0."""
    input_weights: tuple[float, ...] = (5, 40, 40, 40)
    """4 diagonal entries of 𝒲_R over u = [F, τ]; positive, since Riccati needs 𝒲_R ≻ 0."""
    rate_hz: float = 500.0
    """Rate at which the onboard controller applies the gains [Hz] (lab §10.1)."""

    def __post_init__(self) -> None:
        with Checks(self) as check:
            check("state_weights", weights, 16)
            check("terminal_weights", weights, 16)
            check("input_weights", weights, 4, positive=True)
            check("rate_hz", real, 0.0, 1000.0, "Hz", lo_open=True)


@dataclass(frozen=True)
class Mission:
    """One grasping task: what the UGV does, when to grasp, where to take the payload.

    Built by :func:`groundstation.config.mission_file.load_mission` from a file, or directly in
    Python; either way every table is checked, and so is how they fit together
    (:func:`fit_faults`).
    """

    name: str
    """Short name of the mission."""
    ugv: UgvSpec
    grasp: GraspSpec
    target: TargetSpec
    payload: PayloadSpec
    drone_start: DroneStartSpec
    description: str = ""
    """Free text: what the mission is and where its numbers come from."""
    terrain: TerrainSpec = field(default_factory=TerrainSpec)
    arena: ArenaSpec = field(default_factory=ArenaSpec)
    planner: PlannerSpec = field(default_factory=PlannerSpec)
    controller: ControllerSpec = field(default_factory=ControllerSpec)

    def __post_init__(self) -> None:
        with Checks(self) as check:
            check("name", string)
            check("description", string, allow_empty=True)
            check.faults += fit_faults(vars(self))

    def summary(self) -> str:
        """A few aligned lines describing the mission for a person, units included."""
        ugv, grasp, terrain, start = self.ugv, self.grasp, self.terrain, self.drone_start
        path = f"{len(ugv.path_points_m)}-point path" if ugv.path_points_m else "paperclip"
        ground = "flat"
        if terrain.kind is TerrainKind.ROUGH:
            lo, hi = terrain.height_range_m
            ground = (
                f"rough, {terrain.parts} parts, heights {lo:g}–{hi:g} m on a "
                f"{terrain.grid_spacing_m:g} m grid, ≥ {terrain.min_reveal_interval_s:g} s "
                f"apart, seed {terrain.seed}"
            )
        arena = zip(self.arena.min_m, self.arena.max_m, strict=True)
        rows = {
            "mission": self.name,
            "ugv": f"{path} at {ugv.speed_m_s:g} m/s from s = {ugv.start_arc_length_m:g} m, "
            f"payload yaw on trailer {_angle(ugv.payload_yaw_on_trailer_rad)}",
            "terrain": ground,
            "payload": f"{self.payload.mass_kg:g} kg",
            "grasp": f"window {grasp.window_s[0]:g}–{grasp.window_s[1]:g} s of "
            f"T_f = {grasp.duration_s:g} s, ζ = {_schedule(grasp.zeta)}",
            "drone start": f"{_point(start.position_m)}, yaw {_angle(start.yaw_rad)}",
            "target": f"{_point(self.target.position_m)}, yaw {_angle(self.target.yaw_rad)}",
            "arena": " × ".join(f"[{lo:g}, {hi:g}]" for lo, hi in arena) + " m",
            "planner": f"h = {self.planner.step_s:g} s, T_d = {self.planner.delay_steps} "
            f"steps, ν_max = {self.planner.slack_max:g}",
            "controller": f"LTV-LQR at {self.controller.rate_hz:g} Hz",
        }
        width = max(len(label) for label in rows)
        return "\n".join(f"{label:<{width}}  {text}" for label, text in rows.items())


def fit_faults(tables: Mapping[str, object]) -> list[Fault]:
    """The faults of how the checked tables of a mission fit together: the drone start, the
    target and a path given as points lie in the arena, and the planner step fits before the
    grasp window opens and between its end and ``duration_s``. ``tables`` maps a table's name
    (a field of :class:`Mission`) to its dataclass; a relation of a table left out (a faulty
    one) is not looked at, so that a file's other faults come with these."""
    faults: list[Fault] = []
    arena, ugv = tables.get("arena"), tables.get("ugv")
    if isinstance(arena, ArenaSpec):
        points = [
            (f"{name}.position_m", spec.position_m)
            for name in ("drone_start", "target")
            if isinstance(spec := tables.get(name), DroneStartSpec | TargetSpec)
        ]
        if isinstance(ugv, UgvSpec):
            points += [(f"ugv.path_points_m[{i}]", p) for i, p in enumerate(ugv.path_points_m)]
        for path, point in points:
            try:
                arena.check_inside(path, point)
            except MissionError as error:
                faults += error.faults
    planner, grasp = tables.get("planner"), tables.get("grasp")
    if isinstance(planner, PlannerSpec) and isinstance(grasp, GraspSpec):
        step, (lo, hi) = planner.step_s, grasp.window_s
        if step > lo or step > grasp.duration_s - hi:
            message = (
                f"out of range: the step {step:g} s must fit before the window opens "
                f"({lo:g} s) and between its end and duration_s ({grasp.duration_s - hi:g} s)"
            )
            faults.append(Fault(None, "planner.step_s", message))
    return faults


def _angle(rad: float) -> str:
    return f"{rad:.4g} rad ({math.degrees(rad):.4g}°)"


def _point(values: Sequence[float]) -> str:
    return "(" + ", ".join(f"{v:g}" for v in values) + ") m"


def _schedule(value: float | tuple[tuple[float, float], ...]) -> str:
    if isinstance(value, float | int):
        return f"{value:g}"
    return " → ".join(f"{factor:g} at {speed:g} m/s" for speed, factor in value)
