"""One robustness case end to end: LFT, bound (Riccati or SDP route) and Monte-Carlo.

The pure core of ``groundstation analyze`` for one reference: build G_Δ (:mod:`.lft`) and the
extended system (:mod:`.iqc`), compute ρ* (:mod:`.riccati`, or :mod:`.sdp` then checked by
the Riccati equation with the SDP's multiplier), and fly the Monte-Carlo samples
(:mod:`.montecarlo`).
"""

import enum
import time
from dataclasses import dataclass, field

import numpy as np

from groundstation.control.lqr import GainSchedule
from groundstation.control.reference import Reference
from groundstation.model.dynamics import N_STATE, HookedQuadrotor
from groundstation.robust.iqc import AnalysisError, extended_system
from groundstation.robust.lft import uncertain_closed_loop
from groundstation.robust.montecarlo import MonteCarloOptions, MonteCarloResult, monte_carlo
from groundstation.robust.riccati import riccati_radius
from groundstation.robust.sdp import sdp_radius

PAPER_ELLIPSOID = (10,) * 3 + (100,) * 3 + (10,) * 3 + (100,) * 3 + (10,) * 4
"""Diagonal of A_0 = diag(10 I3, 100 I3, 10 I3, 100 I3, 10 I4) (paper Sec. VI-B)."""


class Route(enum.Enum):
    """How ρ* is computed."""

    RICCATI = "riccati"
    """Riccati equation, multiplier tuned by BFGS (certifies the whole interval)."""
    SDP = "sdp"
    """Gridded LMIs (the paper's), then the Riccati check with the SDP's multiplier."""


@dataclass(frozen=True)
class AnalysisSettings:
    """The analysis of paper Sec. VI-B, with this implementation's knobs."""

    ellipsoid: tuple[float, ...] = PAPER_ELLIPSOID
    """Diagonal of A_0 (16) [1 / state unit²]."""
    disturbance_bound: float = 0.02
    """β [N √s]."""
    pole: float = 1.0
    """λ of ψ = [1, 1/(s + λ)]ᵀ [1/s]."""
    route: Route = Route.RICCATI
    points: int = 50
    """N of the SDP route."""
    iterations: int = 150
    """BFGS iterations of the Riccati route's multiplier search."""
    budget: int = 150
    """Most Riccati sweeps of that search."""
    tolerance: float = 3e-4
    """The search ends after three BFGS steps that each gain less than this fraction."""
    knots: int = 10
    """Knots of the multiplier's time weight w(t) (< 2: the paper's constant M)."""
    reference_forcing: bool = True
    """Keep the forcing δ g(t) of the reference in the LFT (see :mod:`.lft`)."""
    monte_carlo: MonteCarloOptions | None = field(default_factory=MonteCarloOptions)
    """Monte-Carlo options, or None to skip the flights."""

    def __post_init__(self) -> None:
        if len(self.ellipsoid) != N_STATE or min(self.ellipsoid) <= 0:
            raise AnalysisError(f"ellipsoid: need {N_STATE} positive entries, got {self.ellipsoid}")
        if not isinstance(self.route, Route):
            valid = ", ".join(r.value for r in Route)
            raise AnalysisError(f"route: must be one of {valid}, got {self.route!r}")
        if not self.disturbance_bound > 0 or not self.pole > 0:
            raise AnalysisError("disturbance_bound and pole must be > 0")


@dataclass(frozen=True)
class CaseAnalysis:
    """ρ* and the Monte-Carlo check of one reference."""

    radius: float
    """ρ* [m]."""
    grid_radius: float | None
    """The SDP's own (grid-point) ρ* [m] on the SDP route, else None."""
    monte_carlo: MonteCarloResult | None
    bound_time: float
    """Wall time of the LFT and the bound [s]."""
    grasp_time: float
    """t_g [s, plan time]."""
    channel_sizes: tuple[int, ...]
    search_point: np.ndarray | None = field(default=None, repr=False)
    """Where the Riccati route's multiplier search ended, to warm-start a similar case."""

    @property
    def monte_carlo_worst(self) -> float | None:
        """max ‖e(t_g)‖ of the flights [m]."""
        return None if self.monte_carlo is None else self.monte_carlo.worst

    @property
    def ratio(self) -> float | None:
        """Monte-Carlo worst / ρ* (≤ 1 for a sound bound)."""
        worst = self.monte_carlo_worst
        return None if worst is None else worst / self.radius


def analyze_reference(
    model: HookedQuadrotor,
    reference: Reference,
    schedule: GainSchedule,
    settings: AnalysisSettings | None = None,
    start: np.ndarray | None = None,
) -> CaseAnalysis:
    """ρ* at the grasp time of ``reference`` flown with ``schedule``, and its Monte-Carlo check.

    ``start`` is the ``search_point`` of a similar case (the batch passes its previous
    case's), where the multiplier search begins if the Riccati equation is finite there.

    Raises
    ------
    AnalysisError
        If no bound could be certified.
    ControlError
        If the reference has no grasp.
    """
    settings = settings or AnalysisSettings()
    started = time.perf_counter()
    plant = uncertain_closed_loop(
        model, reference, schedule, reference_forcing=settings.reference_forcing
    )
    system = extended_system(plant, settings.pole, settings.disturbance_bound)
    ellipsoid = np.diag(settings.ellipsoid).astype(float)
    grid_radius = None
    if settings.route is Route.SDP:
        gridded = sdp_radius(system, ellipsoid, settings.reference_forcing, settings.points)
        grid_radius = gridded.radius
        bound = riccati_radius(
            system, ellipsoid, settings.reference_forcing, multiplier=gridded.multiplier
        )
    else:
        bound = riccati_radius(
            system,
            ellipsoid,
            settings.reference_forcing,
            iterations=settings.iterations,
            knots=settings.knots,
            budget=settings.budget,
            start=start,
            tolerance=settings.tolerance,
        )
    bound_time = time.perf_counter() - started
    flights = None
    if settings.monte_carlo is not None:
        flights = monte_carlo(
            model,
            reference,
            schedule,
            plant,
            ellipsoid,
            settings.disturbance_bound,
            settings.monte_carlo,
        )
    return CaseAnalysis(
        radius=bound.radius,
        grid_radius=grid_radius,
        monte_carlo=flights,
        bound_time=bound_time,
        grasp_time=float(reference.grasp_time),
        channel_sizes=plant.channel_sizes,
        search_point=bound.search_point,
    )
