"""Tracking control (paper Sec. IV): the reference in the drone's representation, the
LTV-LQR gain schedule, the onboard law the firmware runs, and the closed loop on the model."""

from groundstation.control.closed_loop import (
    ClosedLoopOptions,
    ClosedLoopResult,
    perturbed_params,
    simulate_closed_loop,
)
from groundstation.control.lqr import (
    GainSchedule,
    Linearization,
    LqrSolution,
    LqrWeights,
    solve_lqr,
)
from groundstation.control.onboard import OnboardController, TrackingSource, control_law
from groundstation.control.reference import ControlError, Reference, reference_from_plan

__all__ = [
    "ClosedLoopOptions",
    "ClosedLoopResult",
    "ControlError",
    "GainSchedule",
    "Linearization",
    "LqrSolution",
    "LqrWeights",
    "OnboardController",
    "Reference",
    "TrackingSource",
    "control_law",
    "perturbed_params",
    "reference_from_plan",
    "simulate_closed_loop",
    "solve_lqr",
]
