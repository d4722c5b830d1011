"""The payload's predicted motion and the grasp conditions it implies (paper eq. 9)."""

from dataclasses import dataclass

import numpy as np

from groundstation.errors import ShapeError
from groundstation.geometry import wrap_angle


@dataclass(frozen=True)
class PayloadForecast:
    """Predicted motion of the point the hook must hit, on the planner's time grid.

    Attributes
    ----------
    times
        (K,) seconds since the plan's start, uniformly spaced by the planner step.
    position
        (K, 3) position r_p of the point the hook must hit [m, inertial].
    velocity
        (K, 3) its velocity v_p [m/s, inertial].
    yaw
        (K,) the payload's yaw ψ_p [rad], unwrapped (continuous).
    held_from
        The time [s, as ``times``] from which the twin's payload, which slipped off the
        trailer there, is held on it where it last stood
        (:func:`groundstation.twin.predictor.hold_on_trailer`); None if it stayed on.
    """

    times: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    yaw: np.ndarray
    held_from: float | None = None

    def __post_init__(self) -> None:
        count = len(self.times)
        expected = {"position": (count, 3), "velocity": (count, 3), "yaw": (count,)}
        for name, shape in expected.items():
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != shape:
                raise ShapeError(f"forecast.{name}: expected {shape}, got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise ShapeError(f"forecast.{name}: contains NaN or infinity")
        if count < 2 or np.any(np.diff(self.times) <= 0):
            raise ShapeError("forecast.times: need at least two strictly increasing times")

    @property
    def step(self) -> float:
        """Spacing of the forecast's grid [s]."""
        return float(self.times[1] - self.times[0])

    @property
    def velocity_angle(self) -> np.ndarray:
        """ψ̄_p: the angle from the velocity's direction to the payload's body x axis [rad].

        Wrapped to (−π, π], so that R_z(ψ̄_p)·v_p points along body x (eq. 9). Where the
        payload stands still the velocity has no direction; ψ̄_p is then 0.
        """
        heading = np.arctan2(self.velocity[:, 1], self.velocity[:, 0])
        return wrap_angle(self.yaw - heading)

    def shifted(self, steps: int) -> "PayloadForecast":
        """The same forecast seen from ``steps`` grid points later (for replanning)."""
        start = self.times[steps]
        return PayloadForecast(
            times=self.times[steps:] - start,
            position=self.position[steps:],
            velocity=self.velocity[steps:],
            yaw=self.yaw[steps:],
            held_from=None if self.held_from is None else max(self.held_from - start, 0.0),
        )


def rotate_z(vectors: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotate (K, 3) vectors about the inertial z axis by (K,) angles [rad]."""
    c, s = np.cos(angles), np.sin(angles)
    x, y, z = vectors[:, 0], vectors[:, 1], vectors[:, 2]
    return np.column_stack([c * x - s * y, s * x + c * y, z])


APPROACHES = ("loop_axis", "paper")
"""How :func:`grasp_targets` treats eq. (9)'s second branch (see ``approach`` there)."""


def approach_turn(forecast: PayloadForecast, span: slice, approach: str = "loop_axis") -> float:
    """ϑ of eq. (9), one value for the whole plan [rad].

    Eq. (9) chooses the branch per instant from ψ̄_p. With the payload's body x axis near 90°
    from its velocity, ψ̄_p wanders across ±π/2 as the trailer sways, and a branch per
    instant makes ψ_r jump by ϑ between neighbouring nodes (on a payload at −77° on the
    trailer the references jumped by π back and forth over the window, and no replan of
    that run converged). Either branch threads the loop, so the plan takes one: the one
    the circular mean of ψ̄_p over ``span`` (the grasp window's samples) picks.
    """
    if approach not in APPROACHES:
        raise ValueError(f"approach must be one of {APPROACHES}, got {approach!r}")
    angle = forecast.velocity_angle[span]
    mean = float(np.arctan2(np.mean(np.sin(angle)), np.mean(np.cos(angle))))
    if abs(mean) <= np.pi / 2:
        return 0.0
    return float(np.sign(mean)) * (np.pi if approach == "loop_axis" else np.pi / 2)


ApproachFactor = float | tuple[tuple[float, float], ...]
"""ζ of eq. (9): one number, or rows (speed [m/s], ζ) read piecewise linearly in speed."""


def approach_factor(zeta: ApproachFactor, speed: np.ndarray) -> np.ndarray:
    """ζ at each horizontal payload speed [m/s] in ``speed``, an array of its shape.

    A number is ζ everywhere; rows (speed, ζ) are interpolated linearly between their
    speeds and held constant before the first and after the last (:func:`numpy.interp`).
    """
    speed = np.asarray(speed, dtype=float)
    if isinstance(zeta, float | int):
        factor = np.full(speed.shape, float(zeta))
    else:
        speeds, factors = np.array(zeta, dtype=float).T
        factor = np.interp(speed, speeds, factors)
    if not np.all(factor > 0):
        raise ValueError(f"zeta must be positive, got {zeta!r}")
    return factor


def grasp_targets(
    forecast: PayloadForecast, zeta: ApproachFactor, turn: float, lift: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Target hook yaw ψ_r and velocity v_r of eq. (9) along the forecast, for ϑ = ``turn``,
    with ``lift`` [m/s] added upward.

    With ϑ = 0 (the payload's body x axis within 90° of its velocity) the hook approaches
    along body x: ψ_r = ψ_p and v_r = v_p + ζ·R_z(ψ̄_p)·v_p, a relative velocity ζ·|v_p|
    along body x. Otherwise ψ_r = ψ_p − ϑ and v_r = v_p + ζ·R_z(ψ̄_p − ϑ)·v_p with
    (:func:`approach_turn`)

    - ``approach="paper"``: ϑ = ±π/2 as printed, from the side, along the body y
      axis nearer to the velocity;
    - ``approach="loop_axis"`` (default): ϑ = ±π, along the body x axis from the
      payload's front: hook yaw ψ_p ∓ π and a relative velocity ζ·|v_p| along the payload's
      −x axis. The loop of the world's payload can be threaded along its body x axis only.

    Either way the relative velocity points along the hook's heading ψ_r, and ψ_r is as
    continuous as the forecast's yaw. ζ is taken at each point's horizontal speed
    (:func:`approach_factor`).

    The lift is ours (eq. 9's v_r is level). The hook is a 10 g head on a pendulum; when its
    stem meets the loop's top bar level at the relative speed (0.7–0.9 m/s at the class's
    faster UGVs), the bar is struck 10 cm above the payload's base, the light payload tips
    forward and the ring leaves the cup before the drone has taken any load (class
    campaign, lockstep: the ring 7–20 cm ahead of the cup 0.3 s later, with the cup within
    0.5 cm of the loop's centre at the planned grasp). Rising, the cup meets the bar from
    below as the stem reaches it, and takes it up.

    Returns
    -------
    (yaw [rad] of shape (K,), velocity [m/s] of shape (K, 3)).
    """
    factor = approach_factor(zeta, np.linalg.norm(forecast.velocity[:, :2], axis=1))
    yaw = forecast.yaw - turn
    relative = rotate_z(forecast.velocity, forecast.velocity_angle - turn)
    velocity = forecast.velocity + factor[:, None] * relative
    velocity[:, 2] += lift
    return yaw, velocity
