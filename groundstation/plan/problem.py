"""The grasping problem of paper Sec. III-B/C, on the planner's grid, apart from any solver.

A :class:`GraspTask` says what is wanted (window, duration, target, weights, bounds); with a
:class:`PayloadForecast` and the drone's current state it becomes a :class:`GraspProblem`:
per-node references, weights and bounds of the OCP (15), ready to be transcribed.
"""

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from groundstation.checks import as_array
from groundstation.config.mission_file import Mission
from groundstation.errors import ConfigError
from groundstation.model.dynamics import rod_direction
from groundstation.model.params import AerialManipulator, HookHead
from groundstation.plan.forecast import (
    APPROACHES,
    ApproachFactor,
    PayloadForecast,
    approach_turn,
    grasp_targets,
)


@dataclass(frozen=True)
class GraspTolerance:
    """Scales of the grasp errors in the complementarity rows (see ``transcription``).

    ν_max is a fraction of these: at the grasp node every position component is within
    ν_max·position_m of the payload, and so on.
    """

    position_m: float = 0.01
    yaw_rad: float = float(np.deg2rad(2.0))
    velocity_m_s: float = 0.05


CALM_BEFORE_S = 0.6
"""How long before a grasp node the loop's roughness is taken [s]: the last 0.6 s, where
neither a replan nor a shift can follow the payload any more."""
CALM_AFTER_S = 0.1
"""... and after it [s]: the J's bar settling into the cup."""


@dataclass(frozen=True)
class GraspTask:
    """What the plan must do (paper Sec. III-B), in physical units.

    Attributes
    ----------
    window_s, duration_s
        Grasp window [T_g_lo, T_g_hi] and duration T_f [s], 0 < T_g_lo ≤ T_g_hi < T_f.
    target_position_m, target_yaw_rad
        Where the hook carries the payload, r_L,f [m] and ψ_f [rad].
    zeta
        Relative approach velocity factor ζ of eq. (9), one number or rows (speed, ζ)
        (:data:`~groundstation.plan.forecast.ApproachFactor`).
    lift_m_s
        Upward speed added to v_r at the grasp [m/s]
        (:attr:`groundstation.config.mission_schema.GraspSpec.lift_m_s`).
    approach
        Eq. (9)'s second branch: ``"loop_axis"`` (ϑ = sgn(ψ̄_p)·π) or ``"paper"``
        (ϑ = sgn(ψ̄_p)·π/2); see :func:`~groundstation.plan.forecast.grasp_targets`.
    payload_mass_kg
        m_load [kg].
    step_s, delay_steps
        Grid step h [s] and Phase 1 delay T_d [steps].
    state_weights, input_weights
        Diagonals of W_Q (16) and W_R (4) of eq. (10), the same in every phase.
    slack_max
        ν_max of eq. (14), as a fraction of the :class:`GraspTolerance` of each error.
    arena_min_m, arena_max_m
        Flying space for the hook position [m].
    max_tilt_rad, max_rod_angle_rad
        Bounds on roll and pitch, and on α and β [rad].
    hook_cup_m
        The hook's cup relative to the rod end (see the field).
    phase2_standoff_m
        How far behind the payload, along the approach heading ψ_r, Phase 2 references the
        cup (see the field); 0 is the paper's reference, the cup on the payload.
    max_speed_m_s, max_body_rate_rad_s, max_rod_rate_rad_s, max_yaw_rad
        Bounds on |ṙ_L|, |ω|, |α̇|, |β̇| and |ψ|. Every variable is bounded: besides being
        safe, finite bounds keep HPIPM's interior point well conditioned (with infinite
        ones its multipliers did not satisfy the QP's optimality conditions).
    """

    window_s: tuple[float, float]
    duration_s: float
    target_position_m: tuple[float, float, float]
    target_yaw_rad: float
    zeta: ApproachFactor
    payload_mass_kg: float
    lift_m_s: float = 0.0
    approach: str = "loop_axis"
    step_s: float = 0.05
    delay_steps: int = 10
    state_weights: tuple[float, ...] = (1, 1, 1, 0.1, 0.1, 0.1, 0, 0, 3, 0.5, 0.5, 0.5, 0, 0, 1, 1)
    input_weights: tuple[float, ...] = (20, 20, 20, 20)
    slack_max: float = 1e-3
    arena_min_m: tuple[float, float, float] = (-2.5, -2.5, 0.05)
    arena_max_m: tuple[float, float, float] = (2.5, 2.5, 2.2)
    max_tilt_rad: float = float(np.deg2rad(45.0))
    max_rod_angle_rad: float = float(np.deg2rad(60.0))
    max_speed_m_s: float = 5.0
    max_body_rate_rad_s: float = 10.0
    max_rod_rate_rad_s: float = 15.0
    max_yaw_rad: float = float(4 * np.pi)
    hook_cup_m: tuple[float, float, float] = HookHead().cup
    """Where the hook's cup sits relative to the rod end [m, hook frame: x forward with the
    drone, z up along the rod]. The grasp conditions bring the cup, not the rod end, to the
    payload's loop: the rod end is the model's point mass, the cup is what enters the loop."""
    phase2_standoff_m: float = 0.06
    """Until the grasp, Phase 2's reference puts the cup this far behind the payload's loop
    along the approach heading ψ_r (eq. 9: the hook's relative velocity points along ψ_r)
    [m]; after the grasp it is the paper's again. 0 gives the paper's ξ̃_r^2 throughout, the
    cup on the payload for the whole window.

    Why not the paper's: its reference is on the payload from T_g_lo on, while the grasp
    node the planner chooses may lie late in the window (the grasp velocity v_r is faster
    than the payload, so the hook comes from behind). The cost then pulls the hook through
    the payload before the grasp: on flight 2 the planned cup crossed the payload 48 mm
    below the loop's centre at 5.3 s, where the loop's post is, and flew a 20 cm loop around
    it to come back for the grasp at 7.35 s; in MuJoCo the hook's bar caught the post there
    and was dragged along, 30 mm off its plan at the grasp. Behind the loop by more than the
    J's reach ahead of its cup (23 mm to the tip's front, plus the tip's and the ring tube's
    radii: 30 mm) the hook waits clear of the payload, and the complementarity constraint
    alone brings it on at the grasp node, from behind, along ψ_r; 60 mm leaves 30 mm for
    tracking errors. The grasp conditions (12)–(14) are unchanged; only the cost's
    attraction point moves, and only while κ = 1 (before the grasp: see
    :attr:`GraspProblem.approach_offset`), so that after it, with the loop in the cup, the
    cost does not pull the hook back out of the loop: after the grasp Phase 2 follows the
    loop's path, which lifts the bar into the cup.

    Measured in MuJoCo (``tests/test_sim_closed_loop.py``) on grasps planned late in the
    window: flight 2's hook met the loop first at 7.364 s for a grasp planned at 7.35 s,
    0.3 mm off its plan (30 mm with the paper's reference); rough terrain's first contact
    moved from 8.13 s (2.4 s early) to 10.55 s for a grasp at 10.50 s."""
    phase1_behind: str = "approach_axis"
    """Where Phase 1's reference waits before the window: ``"path"`` is the paper's,
    the payload's own position T_d steps earlier (behind it along its path);
    ``"approach_axis"`` the same distance, |v_p|·T_d, behind the loop along the approach
    heading ψ_r. The two agree when the approach is along the payload's velocity; with the
    payload yawed on the trailer the approach axis turns from the path by up to 90°, and a
    hook waiting behind on the path then has to cross the payload's box to get onto the
    axis before the grasp (the class campaign's strikes: the planned cup swept 2–10 cm
    below the loop's centre across the box 1–2.5 s before the grasp)."""
    calm_weight: float = 0.5
    """Weight [s⁴/m²] of the loop's roughness at a grasp node (:attr:`GraspProblem.roughness`)
    in the planner's choice of the node: the node minimizes J + calm_weight·roughness, so
    the plan grasps where the forecast has the loop moving smoothly. 0 leaves the paper's
    choice, J alone.

    Why: a grasp is won or lost by about a centimetre, and where the trailer rocks the
    payload leaves its forecast fastest, too late for a replan or a shift to follow (the
    shift's authority ends about 0.5 s before the grasp). On a class campaign of 100 runs
    the runs whose loop the forecast had accelerating least around the planned
    grasp succeeded far more often at the same speed (UGV 0.3–0.6 m/s: 20 of 23 in the
    calmer half against 14 of 24; 0.6–0.8 m/s: 11 of 12 against 7 of 12), while over the
    window the loop's roughness varied by a factor of 2–8 and J by 10–40. With 0.5 the
    roughness of a rough stretch (30–50 m²/s⁴) costs 15–25, a smooth one 1–3."""
    tolerance: GraspTolerance = field(default_factory=GraspTolerance)

    def __post_init__(self) -> None:
        lo, hi = self.window_s
        if not 0 < lo <= hi < self.duration_s:
            raise ConfigError(
                f"grasp window {self.window_s} s must satisfy 0 < T_g_lo <= T_g_hi < T_f = "
                f"{self.duration_s} s"
            )
        if len(self.state_weights) != 16 or len(self.input_weights) != 4:
            raise ConfigError("weights: need 16 state and 4 input weights")
        if self.approach not in APPROACHES:
            raise ConfigError(f"approach must be one of {APPROACHES}, got {self.approach!r}")
        factors = [self.zeta] if isinstance(self.zeta, float | int) else [f for _, f in self.zeta]
        if not all(factor > 0 for factor in factors):
            raise ConfigError(f"zeta must be positive, got {self.zeta!r}")
        for name in ("step_s", "slack_max", "payload_mass_kg"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be positive, got {getattr(self, name)!r}")
        if self.phase1_behind not in ("path", "approach_axis"):
            raise ConfigError(
                f"phase1_behind must be 'path' or 'approach_axis', got {self.phase1_behind!r}"
            )
        for name in ("phase2_standoff_m", "calm_weight", "lift_m_s"):
            if not 0 <= getattr(self, name) < np.inf:
                raise ConfigError(f"{name} must be finite and ≥ 0, got {getattr(self, name)!r}")

    @classmethod
    def from_mission(cls, mission: Mission) -> "GraspTask":
        return cls(
            window_s=mission.grasp.window_s,
            duration_s=mission.grasp.duration_s,
            target_position_m=mission.target.position_m,
            target_yaw_rad=mission.target.yaw_rad,
            zeta=mission.grasp.zeta,
            lift_m_s=mission.grasp.lift_m_s,
            approach=mission.grasp.approach.value,
            payload_mass_kg=mission.payload.mass_kg,
            step_s=mission.planner.step_s,
            delay_steps=mission.planner.delay_steps,
            state_weights=mission.planner.state_weights,
            input_weights=mission.planner.input_weights,
            slack_max=mission.planner.slack_max,
            arena_min_m=mission.arena.min_m,
            arena_max_m=mission.arena.max_m,
        )

    def grid(self) -> tuple[int, int, int]:
        """(N_g_lo, N_g_hi, N_f): window and duration rounded to the grid (Sec. III-C)."""
        lo, hi = (round(t / self.step_s) for t in self.window_s)
        return lo, hi, round(self.duration_s / self.step_s)


@dataclass(frozen=True)
class GraspProblem:
    """The OCP (15) on the grid k = 0 … N, with everything indexed by node.

    A replan after N_rp steps (paper Sec. III-C, end) is the same problem on the shrunk
    horizon N_f − N_rp with the window moved N_rp nodes earlier; it keeps the structural
    horizon N of the first plan and holds the nodes past its own end at the terminal hover
    (an exact equilibrium, so those stages cost nothing and change nothing). One
    transcription, and one compiled solver, then serves every replan.

    Attributes
    ----------
    task
        The task it came from.
    window
        (N_g_lo, N_g_hi): nodes where ε may be non-zero.
    horizon
        N, the number of steps of the structure.
    active_horizon
        The node where the terminal condition applies (N_f − N_rp); nodes after it hover.
    elapsed_steps
        N_rp, the steps flown since the first plan's start.
    initial_state, initial_kappa
        ξ̃(0) (16) [hook form] and κ(0).
    state_reference
        (N, 16) ξ̃_r^i(k) of the phase node k belongs to, as in the paper.
    approach_offset
        (N, 3) added to the position reference while κ = 1, i.e. up to the grasp node:
        −``phase2_standoff_m`` along ψ_r on Phase 2 nodes, zero elsewhere. The stage cost's
        position reference is state_reference[k, 0:3] + κ_k·approach_offset[k]; κ is the
        paper's own grasp indicator (eq. 13), which already switches the load mass (15f),
        so the problem needs no knowledge of the grasp node and stays smooth once ε is
        pinned.
    input_reference
        (N, 4) [(m + m_hook) g, 0, 0, 0]: u_r without the payload. The stage cost adds the
        payload's weight to the thrust reference through κ (u_r = (m + m_L) g with m_L of
        eq. 15f), so that u_r is the hover thrust of what is carried at that node.

        Why not per phase (the unloaded hover in phases 1-2, the loaded one in Phase 3): the
        grasp node is the plan's own choice, and every Phase 2 node after it then cost
        W_R·(m_load g)² ≈ 19 for nothing but carrying, so the plan grasped as late as the
        window allowed (flight 1 at 8.15 s of [5.5, 8.5] s) and turned to the target at
        once, before the loop's bar was in the cup: the J slid out of the ring sideways
        and the payload stayed on the trailer (flight 1 at nominal and 0.8 × inertia, in
        MuJoCo). With u_r following the mass, carrying costs what it should, the plan
        grasps where tracking the payload is cheapest (flight 1 at 6.10 s) and follows the
        loop's path until the window's end, which lifts it.
    grasp_position, grasp_velocity, grasp_yaw
        (N + 1, …) r_p(k), v_r(k), ψ_r(k) from the forecast and eq. (9).
    roughness
        (N + 1,) the loop's roughness at each node as a grasp node: the mean squared
        acceleration of the forecast loop [m²/s⁴] over the :data:`CALM_BEFORE_S` before the
        node and :data:`CALM_AFTER_S` after it (central differences on the grid), what
        :attr:`GraspTask.calm_weight` weighs.
    approach_turn
        ϑ of eq. (9) [rad], one for the plan (:func:`~groundstation.plan.forecast.approach_turn`);
        a replan keeps its previous plan's.
    terminal_state
        ξ̃_d,f (16): hook at rest at the target, level, rod hanging.
    """

    task: GraspTask
    params: AerialManipulator
    window: tuple[int, int]
    horizon: int
    active_horizon: int
    elapsed_steps: int
    initial_state: np.ndarray
    initial_kappa: float
    state_reference: np.ndarray
    approach_offset: np.ndarray
    input_reference: np.ndarray
    grasp_position: np.ndarray
    grasp_velocity: np.ndarray
    grasp_yaw: np.ndarray
    roughness: np.ndarray
    approach_turn: float
    terminal_state: np.ndarray

    @property
    def step(self) -> float:
        return self.task.step_s

    def node_penalty(self, node: int) -> float:
        """What choosing ``node`` as the grasp node adds to J in the planner's choice."""
        return self.task.calm_weight * float(self.roughness[node])

    @property
    def hover_input(self) -> np.ndarray:
        """u that holds the loaded hook still at the target: the tail's input."""
        loaded = self.params.hook.hook_mass + self.task.payload_mass_kg
        return np.array([self.params.hover_thrust(loaded), 0.0, 0.0, 0.0])


def build_problem(
    task: GraspTask,
    forecast: PayloadForecast,
    initial_state,
    params: AerialManipulator | None = None,
    elapsed_steps: int = 0,
    turn: float | None = None,
) -> GraspProblem:
    """Assemble the per-node data of the OCP (15); raise :class:`ConfigError` if malformed.

    Parameters
    ----------
    initial_state
        ξ̃ at the plan's start (eq. 7), in the hook form.
    forecast
        The payload's motion from the plan's start on, on the task's grid, covering the
        remaining duration.
    elapsed_steps
        N_rp for a replan (Sec. III-C): the window and duration shrink by that many steps.
    turn
        ϑ of eq. (9) [rad]; None chooses it from the forecast over the grasp window.
    """
    params = params or AerialManipulator()
    grid = _shrunk_grid(task, forecast, elapsed_steps)
    lo, hi, horizon, active = grid
    x0 = as_array("initial_state", initial_state, (16,))
    if turn is None:
        turn = approach_turn(forecast, slice(lo, hi + 1), task.approach)
    grasp_yaw, grasp_velocity = grasp_targets(forecast, task.zeta, turn, task.lift_m_s)
    position = _hold_last(forecast.position[: active + 1], horizon + 1)
    grasp_velocity = _hold_last(grasp_velocity[: active + 1], horizon + 1)
    grasp_yaw = _hold_last(_unwrap_near(grasp_yaw[: active + 1], x0[8]), horizon + 1)
    target_yaw = _unwrap_near(np.array([task.target_yaw_rad]), grasp_yaw[hi])[0]
    reference, approach_offset = _phase_references(
        task, forecast, grid, position, grasp_velocity, grasp_yaw, target_yaw
    )
    input_reference = np.zeros((horizon, 4))
    input_reference[:, 0] = params.hover_thrust(params.hook.hook_mass)
    terminal = np.zeros(16)
    terminal[0:3] = task.target_position_m
    terminal[8] = target_yaw
    return GraspProblem(
        task=task,
        params=params,
        window=(lo, hi),
        horizon=horizon,
        active_horizon=active,
        elapsed_steps=elapsed_steps,
        initial_state=x0,
        initial_kappa=1.0,
        state_reference=reference,
        approach_offset=approach_offset,
        input_reference=input_reference,
        grasp_position=position,
        grasp_velocity=grasp_velocity,
        grasp_yaw=grasp_yaw,
        roughness=loop_roughness(position, task.step_s),
        approach_turn=float(turn),
        terminal_state=terminal,
    )


def _shrunk_grid(
    task: GraspTask, forecast: PayloadForecast, elapsed_steps: int
) -> tuple[int, int, int, int]:
    """(N_g_lo, N_g_hi, N, N_f − N_rp): the task's grid with the window and the active
    horizon shrunk by ``elapsed_steps`` = N_rp (Sec. III-C; the window opens at node 1 at
    the earliest). Raise :class:`ConfigError` if the window is not inside the horizon or has
    closed, or ``forecast`` is off the grid or ends before the active horizon."""
    lo, hi, horizon = task.grid()
    if not 0 < lo <= hi < horizon:
        raise ConfigError(
            f"grasp window {task.window_s} s must lie inside (0, {task.duration_s}) s "
            f"(on the grid: nodes {lo}..{hi} of {horizon})"
        )
    lo, hi = max(lo - elapsed_steps, 1), hi - elapsed_steps
    active = horizon - elapsed_steps
    if hi < 1:
        closed = -hi * task.step_s
        raise ConfigError(f"the grasp window closed {closed:.2f} s ago; nothing to plan")
    if abs(forecast.step - task.step_s) > 1e-9 or len(forecast.times) < active + 1:
        raise ConfigError(
            f"forecast: need {active + 1} points spaced {task.step_s} s, got "
            f"{len(forecast.times)} spaced {forecast.step:.4g} s"
        )
    return lo, hi, horizon, active


def _phase_references(
    task: GraspTask,
    forecast: PayloadForecast,
    grid: tuple[int, int, int, int],
    position: np.ndarray,
    grasp_velocity: np.ndarray,
    grasp_yaw: np.ndarray,
    target_yaw: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The state references ξ̃_r^i(k) of each node's phase (N, 16) and the approach offset
    (N, 3) [m] (:class:`GraspProblem`'s ``state_reference`` and ``approach_offset``).

    ``grid`` is (N_g_lo, N_g_hi, N, N_f − N_rp); ``position``, ``grasp_velocity`` and
    ``grasp_yaw`` are r_p [m], v_r [m/s] and ψ_r [rad] per node (N + 1, …), ``target_yaw``
    is ψ_f [rad]; ``forecast`` gives the payload's speed |v_p| [m/s] by which Phase 1 waits
    behind the loop on the approach axis (:attr:`GraspTask.phase1_behind`).
    """
    lo, hi, horizon, active = grid
    # The references of phases 1 and 2 are for the rod end: where, hanging, it puts the cup
    # on the payload's loop (the paper's hook point is the cup itself).
    forward, _, up = task.hook_cup_m
    heading = np.column_stack([np.cos(grasp_yaw), np.sin(grasp_yaw), np.zeros(len(grasp_yaw))])
    rod_end = position - forward * heading - [0.0, 0.0, up]
    reference = np.zeros((horizon, 16))
    nodes = np.arange(horizon)
    delayed = np.clip(nodes - task.delay_steps, 0, None)
    phase1, phase2 = nodes < lo, (nodes >= lo) & (nodes < hi)
    phase3 = nodes >= hi
    if task.phase1_behind == "path":
        reference[phase1, 0:3] = rod_end[delayed[phase1]]
        reference[phase1, 8] = grasp_yaw[delayed[phase1]]
    else:
        held = _hold_last(forecast.velocity[: active + 1, :2], horizon + 1)
        speed = np.linalg.norm(held, axis=1)
        behind = rod_end - (speed * task.delay_steps * task.step_s)[:, None] * heading
        reference[phase1, 0:3] = behind[nodes[phase1]]
        reference[phase1, 8] = grasp_yaw[nodes[phase1]]
    reference[phase2, 0:3] = rod_end[nodes[phase2]]
    reference[phase2, 3:6] = grasp_velocity[nodes[phase2]]
    reference[phase2, 8] = grasp_yaw[nodes[phase2]]
    reference[phase3, 0:3] = task.target_position_m
    reference[phase3, 8] = target_yaw

    # until the grasp, Phase 2 waits behind the loop along ψ_r (see phase2_standoff_m)
    approach_offset = np.zeros((horizon, 3))
    approach_offset[phase2] = -task.phase2_standoff_m * heading[nodes[phase2]]
    return reference, approach_offset


def cup_position(hook_state, cup):
    """Where the hook's cup is, for a hook-form state ξ̃ [m, inertial].

    The cup sits ``cup[2]`` along the rod from its end (eq. 2b's q; negative cup[2] is
    further down the rod) and ``cup[0]`` forward along the drone's heading; the heading is
    taken level, which is exact for a hanging rod and off by a second-order term when it
    swings. Works on CasADi expressions and on numbers alike.
    """
    alpha, beta, yaw = hook_state[12], hook_state[13], hook_state[8]
    q = rod_direction(alpha, beta)
    heading = ca.vertcat(ca.cos(yaw), ca.sin(yaw), 0)
    return hook_state[0:3] - cup[2] * q + cup[0] * heading


def loop_roughness(position: np.ndarray, step_s: float) -> np.ndarray:
    """Per node, the mean squared acceleration of ``position`` (n, 3) on a grid of ``step_s``
    [s] over the :data:`CALM_BEFORE_S` before it and :data:`CALM_AFTER_S` after it,
    (n,) [m²/s⁴] (the window clipped at the ends of the grid)."""
    n = len(position)
    squared = np.zeros(n)
    if n >= 3:
        acceleration = (position[2:] - 2 * position[1:-1] + position[:-2]) / step_s**2
        squared[1:-1] = np.sum(acceleration**2, axis=1)
    before, after = round(CALM_BEFORE_S / step_s), round(CALM_AFTER_S / step_s)
    sums = np.concatenate([[0.0], np.cumsum(squared)])
    nodes = np.arange(n)
    first, last = np.clip(nodes - before, 0, n), np.clip(nodes + after + 1, 0, n)
    return (sums[last] - sums[first]) / (last - first)


def _hold_last(values: np.ndarray, count: int) -> np.ndarray:
    """``values`` extended to ``count`` rows by repeating the last one."""
    extra = count - len(values)
    return values if extra <= 0 else np.concatenate([values, np.repeat(values[-1:], extra, 0)])


def _unwrap_near(angles: np.ndarray, anchor: float) -> np.ndarray:
    """Unwrap ``angles`` and shift them by whole turns so the first lies within π of anchor."""
    unwrapped = np.unwrap(angles)
    turns = np.round((anchor - unwrapped[0]) / (2 * np.pi))
    return unwrapped + 2 * np.pi * turns
