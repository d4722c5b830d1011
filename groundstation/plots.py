"""Figures a person would rather look at than read: one plan, like the paper's Fig. 6 top."""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; no screen is assumed
import matplotlib.pyplot as plt
import numpy as np

from groundstation.plan.solve import Plan
from groundstation.plan.transcription import EPSILON, KAPPA


def plot_plan(plan: Plan, path: Path, title: str = "") -> Path:
    """Write a four-panel figure of ``plan`` to ``path`` (PNG or PDF by suffix).

    Panels: hook and payload paths from above with the grasp point; κ and ε over time with
    the window; the rod angles α, β; the hook's speed against the payload's and the grasp
    target's, with the solver's statistics in the title.
    """
    problem, k = plan.problem, plan.grasp_index
    t = plan.times
    lo, hi = problem.window
    hook, payload = plan.states[:, 0:3], problem.grasp_position
    figure, axes = plt.subplots(2, 2, figsize=(11, 8))

    top = axes[0, 0]
    top.plot(payload[:, 0], payload[:, 1], color="tab:blue", label="payload (forecast)")
    top.plot(hook[:, 0], hook[:, 1], color="tab:orange", label="hook (plan)")
    top.plot(*hook[0, 0:2], "o", color="tab:orange", label="start")
    top.plot(*problem.terminal_state[0:2], "s", color="tab:green", label="target")
    if k is not None:
        top.plot(*hook[k, 0:2], "*", color="tab:red", markersize=14, label=f"grasp {t[k]:.2f} s")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.set_aspect("equal", adjustable="datalim")
    top.legend(loc="best", fontsize=8)
    top.set_title("from above")

    switch = axes[0, 1]
    switch.plot(t, plan.states[:, KAPPA], label="κ (load not yet grasped)")
    switch.step(t[:-1], plan.inputs[:, EPSILON], where="post", label="ε (grasp index)")
    switch.axvspan(t[lo], t[hi], color="0.9", label="grasp window")
    switch.set_xlabel("t [s]")
    switch.legend(loc="center right", fontsize=8)
    switch.set_title("complementarity (eqs. 12–14)")

    rod = axes[1, 0]
    rod.plot(t, np.rad2deg(plan.states[:, 12]), label="α")
    rod.plot(t, np.rad2deg(plan.states[:, 13]), label="β")
    rod.set_xlabel("t [s]")
    rod.set_ylabel("rod angle [°]")
    rod.legend(fontsize=8)
    rod.set_title("hook rod")

    speed = axes[1, 1]
    speed.plot(t, np.linalg.norm(plan.states[:, 3:6], axis=1), label="hook")
    speed.plot(t, np.linalg.norm(problem.grasp_velocity, axis=1), "--", label="grasp target v_r")
    speed.axvspan(t[lo], t[hi], color="0.9")
    speed.set_xlabel("t [s]")
    speed.set_ylabel("speed [m/s]")
    speed.legend(fontsize=8)
    speed.set_title("speed")

    errors = plan.grasp_errors()
    figure.suptitle(
        f"{title}  {plan.status.value}: J = {plan.objective:.2f}, {plan.iterations} SQP "
        f"iterations, {plan.solve_time_s:.2f} s; at the grasp {errors[0] * 1e3:.2f} mm, "
        f"{errors[1] * 1e2:.2f} cm/s, {np.rad2deg(errors[2]):.2f}°",
        fontsize=10,
    )
    figure.tight_layout()
    path = Path(path)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
