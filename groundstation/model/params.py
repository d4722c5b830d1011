"""Physical parameters of the aerial manipulator, one frozen dataclass per physical thing.

Values default to the paper's Table I; where the paper is silent they come from the authors'
hardware (the lab hardware notes, docs/sources.md, cited by section as "lab §N"). Where the
sources disagree, the choice and the alternatives are written beside the field.

Frames: the inertial frame is z-up (gravity along −z); the body frame is x forward, y left,
z up, with roll-pitch-yaw angles λ = (φ, θ, ψ) and R = R_z(ψ) R_y(θ) R_x(φ).
"""

import enum
from dataclasses import dataclass, field

from groundstation.errors import ConfigError


def _require_positive(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not value > 0:
            raise ConfigError(f"{owner}.{name} must be positive, got {value!r}")


@dataclass(frozen=True)
class Quadrotor:
    """The drone body without the hook (paper Table I; rotor layout from lab §1)."""

    mass: float = 0.605
    """Mass m [kg] (Table I; lab §1 gives 0.625 and 0.635 as firmware parameter defaults)."""
    inertia_x: float = 1.5e-3
    """Principal inertia J_x [kg m², body frame] (Table I)."""
    inertia_y: float = 1.45e-3
    """Principal inertia J_y [kg m², body frame] (Table I; the flight scripts pass 1.5e-3)."""
    inertia_z: float = 2.66e-3
    """Principal inertia J_z [kg m², body frame] (Table I)."""
    rotor_x_front: float = 0.074
    """Body-x distance of the front rotor pair from the CoM [m] (lab §1, asymmetric frame)."""
    rotor_x_rear: float = 0.091
    """Body-x distance of the rear rotor pair from the CoM [m] (lab §1)."""
    rotor_y: float = 0.087
    """Body-y distance of every rotor from the CoM [m] (lab §1)."""
    rotor_z: float = 0.036
    """Height of the rotor plane above the CoM [m] (lab §1)."""
    yaw_torque_per_thrust: float = 5.954e-3
    """Reaction yaw torque per newton of rotor thrust [m].

    lab §1 gives 0.5954 (as MuJoCo gear and in the firmware) and calls it implausible; it is
    100 times the ratio usual for Crazyflie-class propellers (about 0.006 m), so we read it
    as a units slip and use 0.5954/100."""
    motor_time_constant: float = 0.03
    """First-order lag of rotor thrust [s]. No source gives it; 30 ms is typical of a
    Bolt-class quadrotor with OneShot125 ESCs."""

    def __post_init__(self) -> None:
        _require_positive(
            "quadrotor",
            mass=self.mass,
            inertia_x=self.inertia_x,
            inertia_y=self.inertia_y,
            inertia_z=self.inertia_z,
            rotor_x_front=self.rotor_x_front,
            rotor_x_rear=self.rotor_x_rear,
            rotor_y=self.rotor_y,
            motor_time_constant=self.motor_time_constant,
        )


class JointFriction(enum.Enum):
    """How the viscous friction of the rod's universal joint enters the model.

    ``INTERNAL_TORQUE`` (default): a torque −c·(ω_rod − ω_body)⊥ between rod and body that
    acts on the rod and reacts on the drone, so momentum is conserved and the drone-position
    form ξ (eq. 6) and the hook-position form ξ̃ (eq. 8) describe the same motion.

    ``PAPER``: the paper's −b·[α̇, β̇] added to the joint equations only (eq. 6). It acts like
    an external force on the point mass that nobody reacts to: ξ and ξ̃ then drift apart
    (see ``tests/test_model.py::test_paper_friction_breaks_consistency``).
    """

    INTERNAL_TORQUE = "internal_torque"
    PAPER = "paper"


@dataclass(frozen=True)
class HookRod:
    """The massless rod on a 2-DoF universal joint at the drone's CoM, with the hook at its end."""

    length: float = 0.4
    """Rod length L from joint to the lumped hook mass [m] (Table I)."""
    hook_mass: float = 0.01
    """Hook mass m_hook [kg] (Table I; the authors' twin uses 0.02 for the stem, lab §2)."""
    friction: float = 0.29
    """Viscous friction b of the joint [1/s] (Table I prints "rad s").

    Measured by logarithmic decrement with the drone body fixed and the hook alone swinging,
    so the joint's damping coefficient is c = b·m_hook·L² [N m s/rad]."""
    friction_model: JointFriction = JointFriction.INTERNAL_TORQUE
    """Which form of the friction the dynamics use (see :class:`JointFriction`)."""

    def __post_init__(self) -> None:
        _require_positive("hook", length=self.length, hook_mass=self.hook_mass)
        if self.friction < 0:
            raise ConfigError(f"hook.friction must be non-negative, got {self.friction!r}")
        if not isinstance(self.friction_model, JointFriction):
            valid = ", ".join(m.value for m in JointFriction)
            raise ConfigError(
                f"hook.friction_model must be one of {valid}, got {self.friction_model!r}"
            )

    @property
    def joint_damping(self) -> float:
        """Damping coefficient c = b·m_hook·L² of the joint [N m s/rad]."""
        return self.friction * self.hook_mass * self.length**2


@dataclass(frozen=True)
class HookHead:
    """The open J at the rod end (our shape; the authors' prongs of lab §2 hang 5–8.5 cm low).

    In the hook frame (origin at the rod end, axes of the rod body: x along the drone's x when
    the rod hangs straight down, z up along the rod): a stem goes straight down, a bottom bar
    runs forward (+x) and a tip rises forward. The cup between stem and tip, open upward,
    takes the loop's top bar; flying +x through the loop puts it there.
    """

    stem_length: float = 0.07
    """Length of the stem below the rod end [m]."""
    bar_length: float = 0.03
    """Length of the horizontal bottom bar, forward from the stem's foot [m]."""
    tip_forward: float = 0.008
    """Forward run of the tip beyond the bottom bar [m]."""
    tip_rise: float = 0.02
    """Rise of the tip above the bottom bar [m]."""
    radius: float = 0.003
    """Radius of every capsule of the head [m] (lab §2 boxes are 0.003 half-thick)."""

    def __post_init__(self) -> None:
        _require_positive(
            "HookHead", stem_length=self.stem_length, bar_length=self.bar_length,
            tip_forward=self.tip_forward, tip_rise=self.tip_rise, radius=self.radius,
        )  # fmt: skip

    @property
    def bar_height(self) -> float:
        """Height of the bottom bar's axis in the hook frame [m] (negative: below the rod end)."""
        return -self.stem_length

    @property
    def cup(self) -> tuple[float, float, float]:
        """The middle of the cup, where the loop's bar sits when grasped [m, hook frame].

        This is the point the planner brings to the loop's centre (``GraspTask.hook_cup_m``);
        the rod end, the model's hook point, is above and behind it.
        """
        return (self.bar_length / 2, 0.0, self.bar_height + 2 * self.radius)


@dataclass(frozen=True)
class ParameterUncertainty:
    """Half-widths of the uncertain parameters of the robustness analysis (paper Sec. V-A)."""

    inertia_x: float = 3e-4
    """δJ_x [kg m²] (Table I)."""
    inertia_y: float = 3e-4
    """δJ_y [kg m²] (Table I)."""
    friction: float = 0.1
    """δb [1/s] (Table I)."""


@dataclass(frozen=True)
class ActuatorLimits:
    """Bounds on the control input u = [F, τ_x, τ_y, τ_z] (eq. 6)."""

    thrust_min: float = 0.0
    """Least total thrust F [N]."""
    thrust_max: float = 8.0
    """Greatest total thrust F [N] (the Bolt firmware's thrust cap, lab §10.2)."""
    torque_max: tuple[float, float, float] = (0.3, 0.3, 0.3)
    """Greatest |τ| about body x, y, z [N m] (the authors' 1-DoF model, lab §1)."""

    def __post_init__(self) -> None:
        if not 0 <= self.thrust_min < self.thrust_max:
            raise ConfigError(
                f"limits: need 0 <= thrust_min < thrust_max, got {self.thrust_min}, "
                f"{self.thrust_max}"
            )
        if len(self.torque_max) != 3 or min(self.torque_max) <= 0:
            raise ConfigError(f"limits.torque_max must be 3 positive values, got {self.torque_max}")


@dataclass(frozen=True)
class AerialManipulator:
    """Everything the dynamics model needs: drone, hook, limits and gravity."""

    quadrotor: Quadrotor = field(default_factory=Quadrotor)
    hook: HookRod = field(default_factory=HookRod)
    limits: ActuatorLimits = field(default_factory=ActuatorLimits)
    uncertainty: ParameterUncertainty = field(default_factory=ParameterUncertainty)
    gravity: float = 9.81
    """Gravitational acceleration g [m/s², along −z of the inertial frame]."""

    def load_mass(self, kappa: float, payload_mass: float):
        """Lumped mass at the rod's end, m_L = m_hook + (1 − κ)·m_load (eq. 15f) [kg].

        ``kappa`` may be a number or a CasADi expression: κ = 1 before the grasp, 0 after.
        """
        return self.hook.hook_mass + (1 - kappa) * payload_mass

    def hover_thrust(self, load_mass: float) -> float:
        """Thrust that holds the drone and the hanging load still, (m + m_L)·g [N]."""
        return (self.quadrotor.mass + load_mass) * self.gravity
