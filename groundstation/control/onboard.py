"""The onboard tracking law as the firmware runs it (paper Sec. IV, lab §10.2 and §11).

At the attitude rate (500 Hz) the drone computes

    u = clamp(u*(t) − K(t) (ξ̂ − ξ*(t)))

from its state estimate ξ̂ (drone form, eq. 1), with the yaw error wrapped to (−π, π]; the
thrust is clamped to [thrust_min, thrust_max], each torque to ±torque_max, and the torques are
zero whenever the applied thrust is ≤ 0 (no thrust, no authority; lab §10.2). Everything here
is a pure function of arrays: the closed-loop simulation of :mod:`.closed_loop`, the
Monte-Carlo runs of :mod:`groundstation.robust.montecarlo` and the tests run it, and the
firmware's C core (``firmware/src/hg_law.c``, which the fake firmware of ``sim_bridge`` flies)
is checked against it to float32 rounding.

Reference and gains come from a :class:`TrackingSource`: two callables of plan time, built
either from a :class:`~groundstation.control.reference.Reference` and a
:class:`~groundstation.control.lqr.GainSchedule` (:meth:`TrackingSource.from_schedule`) or
from an uploaded bundle (:func:`groundstation.bundling.bundle_tracking_source`; this package
knows no wire format), or from any two callables with those signatures.

The rod angles in ξ̂ come from the rod's own pose (it is its own rigid body), by inverting
eq. (2b) (:func:`groundstation.geometry.rod_angles`); α and β are absolute angles (not
relative to the drone's body), as in the model.
"""

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from groundstation.control.lqr import GainSchedule
from groundstation.control.reference import ControlError, Reference
from groundstation.errors import ShapeError
from groundstation.geometry import wrap_angle
from groundstation.model.dynamics import N_INPUT, N_STATE, YAW
from groundstation.model.params import ActuatorLimits

ReferenceFunction = Callable[[float], tuple[np.ndarray, np.ndarray]]
"""Plan time [s] → (ξ*(t) (16,), u*(t) (4,))."""
GainFunction = Callable[[float], np.ndarray]
"""Plan time [s] → K(t) (4, 16)."""


def _checked(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    """:func:`~groundstation.checks.as_array`'s checks and messages, with the array methods
    instead of numpy's module functions (whose wrappers cost more than the check at 500 Hz)."""
    array = np.asarray(value, dtype=float)
    if array.shape != shape:
        raise ShapeError(f"{name}: expected {shape}, got {array.shape}")
    if not np.isfinite(array).all():
        raise ShapeError(f"{name}: contains NaN or infinity")
    return array


def tracking_error(xi, xi_ref) -> np.ndarray:
    """η = ξ − ξ* (16,) with the yaw entry wrapped to (−π, π] [SI units of each state]."""
    error = _checked("xi", xi, (N_STATE,)) - _checked("xi_ref", xi_ref, (N_STATE,))
    error[YAW] = wrap_angle(float(error[YAW]))
    return error


def saturate(u, limits: ActuatorLimits) -> np.ndarray:
    """Clamp u = [F, τ] to the actuator limits; zero torques when the clamped F ≤ 0 [N, N m]."""
    thrust, *torques = _checked("u", u, (N_INPUT,)).tolist()
    thrust = min(max(thrust, limits.thrust_min), limits.thrust_max)
    if not thrust > 0:
        return np.array([thrust, 0.0, 0.0, 0.0])
    # min(max(.)) on floats is np.clip's result, NaN included (a NaN stays NaN).
    return np.array(
        [thrust] + [min(max(t, -m), m) for t, m in zip(torques, limits.torque_max, strict=True)]
    )


def control_law(xi, xi_ref, u_ref, gain, limits: ActuatorLimits) -> np.ndarray:
    """u = sat(u* − K (ξ − ξ*)) of lab §10.2, with the yaw error wrapped.

    Parameters
    ----------
    xi
        State estimate ξ̂ (16,), drone form (eq. 1).
    xi_ref, u_ref
        ξ*(t) (16,) and u*(t) (4,) [N, N m].
    gain
        K(t) (4, 16) [input unit / state unit].
    limits
        Thrust and torque bounds.

    Returns
    -------
    The input to apply, (4,) [N, N m, body frame].
    """
    k = _checked("gain", gain, (N_INPUT, N_STATE))
    u = _checked("u_ref", u_ref, (N_INPUT,)) - k @ tracking_error(xi, xi_ref)
    return saturate(u, limits)


@dataclass(frozen=True)
class TrackingSource:
    """Where the onboard law reads ξ*(t), u*(t) and K(t) at plan time t [s]."""

    reference: ReferenceFunction
    """t → (ξ*(t), u*(t))."""
    gains: GainFunction
    """t → K(t)."""

    @classmethod
    def from_schedule(cls, reference: Reference, schedule: GainSchedule) -> "TrackingSource":
        """From the station's own reference and gain schedule (no compression)."""

        def reference_of(t: float) -> tuple[np.ndarray, np.ndarray]:
            return reference.state(float(t)), reference.input(float(t))

        return cls(reference_of, schedule.gain)


@dataclass(frozen=True)
class OnboardController:
    """The firmware's tracking controller: a source, the actuator limits and its rate."""

    source: TrackingSource
    limits: ActuatorLimits
    rate_hz: float = 500.0
    """Rate at which :meth:`command` is called [Hz] (lab §10.1)."""

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ControlError(f"rate_hz: must be > 0 Hz, got {self.rate_hz}")

    @property
    def period(self) -> float:
        """1 / rate [s]; the input is held over one period (zero-order hold)."""
        return 1.0 / self.rate_hz

    def command(self, t: float, xi_estimate) -> np.ndarray:
        """The input (4,) [N, N m] at plan time ``t`` [s] for the state estimate ξ̂ (16,)."""
        xi_ref, u_ref = self.source.reference(t)
        return control_law(xi_estimate, xi_ref, u_ref, self.source.gains(t), self.limits)
