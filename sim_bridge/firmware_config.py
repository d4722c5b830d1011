"""The fake firmware's settings, and the onboard core's configurations made from them.

:class:`FirmwareConfig` holds the failsafe limits, landing, estimation and shift settings of
:class:`~sim_bridge.firmware.DroneFirmware`; :func:`geofence` and :func:`supervisor_config`
turn it into the C core's ``hg_fence`` and ``hg_supervisor_config`` (``firmware/src``).
"""

from dataclasses import dataclass, field

from drivers.errors import InputError
from groundstation.control.shift_response import SHIFT_BANDWIDTH_RAD_S
from groundstation.model.dynamics import HookedQuadrotor
from groundstation.model.rotors import RotorLimits
from sim_bridge.estimator import EstimatorGains
from sim_bridge.onboard_app import Fence, SupervisorConfig, fence

STALL_SAMPLES = 512
"""Most ticks the C supervisor's stall test looks back over, + 1 (``HG_STALL_SAMPLES``)."""


@dataclass(frozen=True)
class FirmwareConfig:
    """Failsafe limits, landing and estimation settings of the fake firmware."""

    geofence_min: tuple[float, float, float] = (-2.5, -2.5, 0.0)
    """Lower corner of the allowed drone positions [m, inertial] (z unused: landing)."""
    geofence_max: tuple[float, float, float] = (2.5, 2.5, 2.6)
    """Upper corner [m, inertial]."""
    geofence_margin: float = 0.3
    """How far outside the fence the estimate may be before the drone lands [m]."""
    pose_timeout: float = 0.5
    """No drone pose for this long while flying → failsafe [s]."""
    link_timeout: float = 0.5
    """No radio packet for this long while flying → failsafe [s]."""
    failsafe_hover: float = 1.0
    """Hover this long before the failsafe landing [s]."""
    landing_speed: float = 0.3
    """Descent rate of the landing set point [m/s]."""
    ground_z: float = 0.0
    """Height of the ground under the drone [m]; touchdown is when the hook reaches it."""
    touchdown_clearance: float = 0.075
    """Rod end above the ground at touchdown [m]: the hook head's depth below the rod end
    (the twin's J: 7 cm stem and 3 mm capsule radius) and 2 mm."""
    touchdown_tolerance: float = 0.02
    """The thrust is cut at z ≤ z_touchdown + this [m]."""
    stall_time: float = 1.0
    """With the set point at the bottom, a drone that has moved less than ``stall_motion``
    in height for this long rests on its hook on higher ground: cut [s]."""
    stall_motion: float = 0.01
    """See ``stall_time`` [m]."""
    stall_hold_above: float = 0.15
    """A stall more than this above the touchdown height (the hook resting on something
    high, e.g. the payload on its trailer, 0.2 m and more) does not cut the motors: the
    drone hovers for ``failsafe_hover`` and descends again [m]. Below it the hook rests on
    the ground's own bumps (rough terrain reaches 0.12 m) and the motors are cut."""
    rate_hz: float = 500.0
    """Controller and estimator rate [Hz] (lab §10.1)."""
    estimator: EstimatorGains = field(default_factory=EstimatorGains)
    feedforward_lead: float = 0.03
    """The plan's feed-forward u*(t + lead) is read this far ahead [s] to make up for the
    rotors' lag, which the planner's and the LQR's model lack (the world's motor time
    constant, 30 ms); the reference state ξ*(t) and K(t) are read at t."""
    rotors: RotorLimits = field(default_factory=RotorLimits)
    """Thrust range of each rotor, for the mixer's saturation priorities."""
    shift_limit: float = 0.15
    """Largest reference shift the station may ask for, per axis [m]."""
    shift_bandwidth: float = SHIFT_BANDWIDTH_RAD_S
    """Natural frequency of the critically damped filter that moves the applied shift to
    the asked one [rad/s] (the shift's rate is added to the reference velocity); the
    station's guidance assumes this value (:mod:`groundstation.control.shift_response`)."""
    shift_speed_limit: float = 0.6
    """Fastest the applied shift moves [m/s]: above the filter's own peak rate ω_s·a/e for
    asked steps a up to ~14 cm (ω_s:
    :data:`~groundstation.control.shift_response.SHIFT_BANDWIDTH_RAD_S`)."""


def geofence(config: FirmwareConfig) -> Fence:
    """The fence of ``config`` (with its margin) as the core takes it."""
    return fence(config.geofence_min, config.geofence_max, config.geofence_margin)


def touchdown_height(config: FirmwareConfig, model: HookedQuadrotor) -> float:
    """Drone height [m] at which the hook end is ``touchdown_clearance`` above ground."""
    return config.ground_z + model.params.hook.length + config.touchdown_clearance


def supervisor_config(config: FirmwareConfig, model: HookedQuadrotor) -> SupervisorConfig:
    """The C supervisor's limits: ``config``'s, with the touchdown heights of ``model``'s rod
    and the stall time in ticks of ``rate_hz``."""
    samples = round(config.stall_time * config.rate_hz)
    if not 1 <= samples < STALL_SAMPLES:
        raise InputError(
            f"stall_time: {config.stall_time} s is {samples} ticks at {config.rate_hz} Hz, "
            f"expected 1 … {STALL_SAMPLES - 1}"
        )
    height = touchdown_height(config, model)
    return SupervisorConfig(
        fence=geofence(config),
        pose_timeout=config.pose_timeout,
        link_timeout=config.link_timeout,
        failsafe_hover=config.failsafe_hover,
        landing_step=config.landing_speed / config.rate_hz,
        touchdown_height=height,
        touchdown_floor=height - config.touchdown_clearance,
        touchdown_tolerance=config.touchdown_tolerance,
        stall_motion=config.stall_motion,
        stall_hold_above=config.stall_hold_above,
        stall_samples=samples,
    )
