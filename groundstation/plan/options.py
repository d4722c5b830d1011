"""The planner's and the SQP's settings: typed, frozen, checked when made.

:class:`PlannerOptions` is what :class:`~groundstation.plan.planner.GraspPlanner` takes: its
iteration budgets, tolerances and node-search settings, with the SQP's own
(:class:`SqpOptions`, read by :class:`~groundstation.plan.sqp.SqpSolver`) in its ``sqp``
field. The planner and the solver read their settings from the options they are built
with; the defaults are the values the fields' docstrings were measured with. A field of the
wrong type or out of its range raises :class:`~groundstation.errors.ConfigError`, naming the
field, when the options are made.
"""

import math
import numbers
from dataclasses import dataclass

from groundstation.errors import ConfigError
from groundstation.plan.hpipm import MODES

RECHOOSE_LEAD_S = 4.0
"""A replan starting this long or longer before the flown plan's grasp searches the grasp
node again (:meth:`~groundstation.plan.planner.GraspPlanner.replan`'s ``rechoose``, in
:class:`~groundstation.pipeline.PipelineWorker`): the terrain revealed since the node was
chosen may show a calmer stretch of the loop's path."""


def _fault(options, name: str, fault: str) -> ConfigError:
    return ConfigError(f"{type(options).__name__}.{name} = {getattr(options, name)!r}: {fault}")


def _integer(options, name: str, least: int) -> None:
    value = getattr(options, name)
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise _fault(options, name, "must be an integer")
    if value < least:
        raise _fault(options, name, f"must be at least {least}")
    object.__setattr__(options, name, int(value))


def _real(options, name: str, low: float, above: bool = False) -> None:
    """A finite number at least ``low`` (above it with ``above``), stored as a float."""
    value = getattr(options, name)
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise _fault(options, name, "must be a finite number")
    if value < low or (above and value == low):
        raise _fault(options, name, f"must be {'above' if above else 'at least'} {low}")
    object.__setattr__(options, name, float(value))


def _instance(options, name: str, kind: type) -> None:
    if not isinstance(getattr(options, name), kind):
        raise _fault(options, name, f"must be a {kind.__name__}")


def _tuple_of(options, name: str, kind: type) -> None:
    """A sequence of ``kind`` (not bool), stored as a tuple."""
    value = getattr(options, name)
    if isinstance(value, str | bytes) or not hasattr(value, "__iter__"):
        raise _fault(options, name, f"must be a sequence of {kind.__name__}")
    items = tuple(value)
    if any(isinstance(v, bool) or not isinstance(v, kind) for v in items):
        raise _fault(options, name, f"must be a sequence of {kind.__name__}")
    object.__setattr__(options, name, items)


@dataclass(frozen=True)
class QpSettings:
    """One of HPIPM's presets with the settings set after it (see
    :meth:`~groundstation.plan.hpipm.OcpQp.solve`)."""

    mode: str
    """HPIPM's preset: one of :data:`~groundstation.plan.hpipm.MODES`."""
    iter_max: int
    """Interior-point iterations allowed."""
    ric_alg: int | None = None
    """HPIPM's Riccati recursion: 0 the classical one, 1 the square-root one; None leaves
    the preset's."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise _fault(self, "mode", f"must be one of {', '.join(MODES)}")
        _integer(self, "iter_max", least=1)
        if self.ric_alg is not None and (
            isinstance(self.ric_alg, bool) or self.ric_alg not in (0, 1)
        ):
            raise _fault(self, "ric_alg", "must be 0, 1 or None")

    @property
    def settings(self) -> dict:
        """The settings as :meth:`~groundstation.plan.hpipm.OcpQp.solve` takes them."""
        settings = {"iter_max": self.iter_max}
        if self.ric_alg is not None:
            settings["ric_alg"] = self.ric_alg
        return settings


@dataclass(frozen=True)
class SqpOptions:
    """The settings of :class:`~groundstation.plan.sqp.SqpSolver`."""

    regularization: float = 1e-6
    """δ: added to the diagonal of the exact Hessian's stage blocks (the terminal block is
    δ·I), and the floor the eigenvalues of clipped blocks are raised to."""
    merit_memory: int = 4
    """Iterations the non-monotone line search looks back."""
    cost_scale: float = 0.5
    """The QP's cost is handed to HPIPM times this (its multipliers come back divided by it).
    HPIPM's settings are relative to the cost's scale; ½ is what CasADi's interface passes, and
    the iteration counts here were measured with it."""
    exact_qp: QpSettings = QpSettings("speed", iter_max=20, ric_alg=0)
    """HPIPM's mode and settings for a QP with the exact Hessian: 8-10 iterations from HPIPM's
    own start. One that is not convex fails (in 2-4 iterations, or 20) and is solved again
    with clipped blocks."""
    clipped_qps: tuple[QpSettings, ...] = (
        QpSettings("robust", iter_max=100),
        QpSettings("speed", iter_max=100),
    )
    """HPIPM's modes tried in turn on a QP with clipped blocks ("speed" failed on some of them
    where "robust" did not)."""
    reuse_step: float = 0.05
    """An iteration reuses the last evaluated Hessian blocks (at an earlier iterate, with the
    multipliers there) while the steps since then add up to less than this (in their largest
    component, SI units): it then evaluates first derivatives only, 2 ms instead of 7 at
    N = 330. Measured: the same iterations as with the Hessian evaluated every time on the
    rough-terrain and short tasks (0.3 cost the short task two more iterations: a Hessian from
    0.1 away made its convergence linear). 0: the Hessian is evaluated every iteration."""
    hot_start: bool = True
    """Start a QP from the last solution of its shape (HPIPM's ``warm_start=3``: its
    multipliers and slacks, a zero step) when the iterate is where that solution's full step
    led. The slacks of the box constraints are then exact and the rest nearly so: near
    convergence the QP is solved in 1-3 interior-point iterations instead of 8-9 (measured on
    the rough-terrain task; the SQP's iterates were the same). If that fails the QP is solved
    from HPIPM's own start."""
    fixed_state_room: float = 1e-10
    """How far the QP's bounds of the fixed terminal state are set apart. With equal bounds
    HPIPM's interior point stopped at its minimal step on QPs that were convex (10-20
    iterations lost, and a clipped Hessian after); 1e-11 apart it solved them in 9. The step
    then moves the terminal state by at most this, which the next iterate's clipping to the
    bounds turns into a shooting gap of that size."""
    probe_penalty: float = 1e6
    """Weight of the penalties that hold a prediction's grasp rows, terminal state and active
    bounds (:meth:`~groundstation.plan.sqp.SqpSolver.predict`): they are then met to about
    1e-6."""
    probe_qp: QpSettings = QpSettings("speed", iter_max=5, ric_alg=0)
    """HPIPM's settings for a prediction's QP (it has no inequality: HPIPM returns after one
    Riccati recursion)."""
    qp_cache: int = 8
    """QP shapes (active horizon, grasp node) kept built (each holds HPIPM's workspace)."""

    def __post_init__(self) -> None:
        _real(self, "regularization", low=0.0, above=True)
        _integer(self, "merit_memory", least=1)
        _real(self, "cost_scale", low=0.0, above=True)
        _instance(self, "exact_qp", QpSettings)
        _tuple_of(self, "clipped_qps", QpSettings)
        _real(self, "reuse_step", low=0.0)
        _instance(self, "hot_start", bool)
        _real(self, "fixed_state_room", low=0.0)
        _real(self, "probe_penalty", low=0.0, above=True)
        _instance(self, "probe_qp", QpSettings)
        _integer(self, "qp_cache", least=1)


@dataclass(frozen=True)
class PlannerOptions:
    """The settings of :class:`~groundstation.plan.planner.GraspPlanner` and its node
    search (:class:`~groundstation.plan.node_search.NodeSearch`), and the SQP's."""

    replan_iterations: int = 3
    """Real-time iterations a replan may take (one QP each)."""
    replan_tolerance: float = 1e-7
    """A replan stops iterating once its residuals are below this ..."""
    replan_settled: float = 1e-4
    """... and its last step changed J by less than this, relative. (After a 3 cm, 5 cm/s
    perturbation on rough terrain the second step left residuals of 3e-10 and changed J by
    1e-5 relative, the third by 1e-8: the second is solved by the "solved" standard, which asks
    for residuals below 1e-6 and J within 0.5 % of IPOPT's.)"""
    replan_reuse_step: float = 0.3
    """A replan's Hessian reuse (:attr:`SqpOptions.reuse_step`): its first iteration runs on
    the previous plan's Hessian blocks, shifted; with this its second does too (after a 3 cm,
    5 cm/s perturbation on rough terrain the first step was 0.1 and the replan's iterates the
    same to 3e-12 as with the Hessian evaluated there, 6 ms sooner)."""
    globalized_iterations: int = 20
    """A replan whose real-time iterations did not converge (the forecast moved too far for
    full steps) is solved again from its shifted guess with the line search, for at most this
    many iterations, rather than keeping the flying plan that the forecast has left (0: it is
    not)."""
    rechoose_least_ahead_s: float = 3.0
    """A replan that searches the grasp node again (``rechoose``) keeps it at least this long
    after its start [s]: the replans and the terminal guidance of the last seconds need it."""
    first_nodes: tuple[float, ...] = (0.5, 0.25, 0.75, 0.0, 1.0)
    """Where in the window the first solve, from the initial guess, pins the grasp (as a
    fraction of the window); the next is tried only if it does not converge."""
    newton_reach: int = 2
    """Farthest a Newton step on the node (the parabola through a node and its neighbours) is
    trusted; beyond it, J over the nodes was not parabolic enough (from the window's centre on
    rough terrain its vertex was 3 nodes away, the minimum 18)."""
    far_tolerance: float = 1e-3
    """SQP tolerance of the first solve, from the initial guess, far from the optimum: its
    solution serves to predict from, and ranks against nodes whose J differs by percents (on
    rough terrain 1e-5 took one iteration more and the predictions from it chose the same
    nodes). The nodes a march reaches are solved to :attr:`ranking_tolerance` all the same: on
    flight 1 the J of one solved to this, 0.03 off, sent a Newton step the wrong way, and the
    search took 5 node solves instead of 3."""
    ranking_tolerance: float = 1e-5
    """SQP tolerance of the solves that only rank grasp nodes (relative change of J and largest
    violation). Neighbouring nodes near the optimum differ by about 1e-3 in J, so this ranks
    them; the winner alone is then solved to :attr:`final_tolerance` (if it is not already)."""
    ranking_iterations: int = 12
    """SQP iterations allowed to a ranking solve (they took 2-5 on the shipped tasks)."""
    ranking_violation: float = 1e-3
    """Largest constraint violation of a solve whose objective may rank its grasp node."""
    final_tolerance: float = 1e-7
    """SQP tolerance of the winner's solve: its residuals end well below the 1e-6 that "solved"
    asks for, and its objective moved by less than 1e-7 relative in its last step. A winner
    whose ranking solve already left residuals below this is kept as it is (on rough terrain
    they were 1e-8, and continuing moved J by 2e-7 relative, in one more iteration)."""
    final_iterations: int = 30
    """SQP iterations allowed to the winner's solve."""
    sqp: SqpOptions = SqpOptions()
    """The SQP's settings."""

    def __post_init__(self) -> None:
        _integer(self, "replan_iterations", least=1)
        _real(self, "replan_tolerance", low=0.0, above=True)
        _real(self, "replan_settled", low=0.0, above=True)
        _real(self, "replan_reuse_step", low=0.0)
        _integer(self, "globalized_iterations", least=0)
        _real(self, "rechoose_least_ahead_s", low=0.0)
        _tuple_of(self, "first_nodes", numbers.Real)
        if not self.first_nodes or not all(0.0 <= f <= 1.0 for f in self.first_nodes):
            raise _fault(
                self, "first_nodes", "must be fractions of the window, 0 to 1, at least one"
            )
        _integer(self, "newton_reach", least=0)
        _real(self, "far_tolerance", low=0.0, above=True)
        _real(self, "ranking_tolerance", low=0.0, above=True)
        _integer(self, "ranking_iterations", least=1)
        _real(self, "ranking_violation", low=0.0, above=True)
        _real(self, "final_tolerance", low=0.0, above=True)
        _integer(self, "final_iterations", least=1)
        _instance(self, "sqp", SqpOptions)
