"""The payload's predicted motion and the grasp conditions it implies (paper eq. 9)."""

from dataclasses import dataclass

import numpy as np

from groundstation.errors import ShapeError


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
    """

    times: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    yaw: np.ndarray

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
        return PayloadForecast(
            times=self.times[steps:] - self.times[steps],
            position=self.position[steps:],
            velocity=self.velocity[steps:],
            yaw=self.yaw[steps:],
        )


def wrap_angle(angle):
    """Wrap angles to (−π, π] [rad]."""
    return np.pi - np.mod(np.pi - np.asarray(angle, dtype=float), 2 * np.pi)


def rotate_z(vectors: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotate (K, 3) vectors about the inertial z axis by (K,) angles [rad]."""
    c, s = np.cos(angles), np.sin(angles)
    x, y, z = vectors[:, 0], vectors[:, 1], vectors[:, 2]
    return np.column_stack([c * x - s * y, s * x + c * y, z])


APPROACHES = ("loop_axis", "paper")
"""How :func:`grasp_targets` treats eq. (9)'s second branch (see ``approach`` there)."""


def grasp_targets(
    forecast: PayloadForecast, zeta: float, approach: str = "loop_axis"
) -> tuple[np.ndarray, np.ndarray]:
    """Target hook yaw ψ_r and velocity v_r of eq. (9) along the forecast.

    When the payload's body x axis is within 90° of its velocity (|ψ̄_p| ≤ π/2) the hook
    approaches along body x: ψ_r = ψ_p and v_r = v_p + ζ·R_z(ψ̄_p)·v_p, a relative velocity
    ζ·|v_p| along body x. Otherwise ψ_r = ψ_p − ϑ and v_r = v_p + ζ·R_z(ψ̄_p − ϑ)·v_p with

    - ``approach="paper"``: ϑ = sgn(ψ̄_p)·π/2 as printed, from the side, along the body y
      axis nearer to the velocity;
    - ``approach="loop_axis"`` (default): ϑ = sgn(ψ̄_p)·π, along the body x axis from the
      payload's front: hook yaw ψ_p ∓ π and a relative velocity ζ·|v_p| along the payload's
      −x axis. The loop of the world's payload can be threaded along its body x axis only.

    Either way the relative velocity points along the hook's heading ψ_r.

    Returns
    -------
    (yaw [rad] of shape (K,), velocity [m/s] of shape (K, 3)).
    """
    if not zeta > 0:
        raise ValueError(f"zeta must be positive, got {zeta!r}")
    if approach not in APPROACHES:
        raise ValueError(f"approach must be one of {APPROACHES}, got {approach!r}")
    angle = forecast.velocity_angle
    side = np.abs(angle) > np.pi / 2
    turn = np.pi if approach == "loop_axis" else np.pi / 2
    theta = np.where(side, np.sign(angle) * turn, 0.0)
    yaw = forecast.yaw - theta
    velocity = forecast.velocity + zeta * rotate_z(forecast.velocity, angle - theta)
    return yaw, velocity
