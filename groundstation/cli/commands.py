"""What the ``groundstation`` subcommands do (:mod:`groundstation.cli.parser` parses their
options).

Each ``run_<command>(args)`` returns the exit status; errors raised on purpose are
:class:`~groundstation.errors.HookgraspError` and reach ``main``, which prints them. The
heavy modules (planner, station, MuJoCo) are imported inside the command that needs them.
"""

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from groundstation.config.mission_file import (
    DEFAULT_MISSION,
    Mission,
    load_mission,
    mission_source,
    shipped_missions,
)
from groundstation.errors import HookgraspError
from groundstation.model.dynamics import HookedQuadrotor
from logs import world_log_path
from logs.errors import LogError

if TYPE_CHECKING:
    from groundstation.mission.report import MissionSummary

EXCITATION_STEP = 1e-3
"""Integration step of the model self-check [s]."""
MONTE_CARLO_RANDOM = 4
"""Random Monte-Carlo flights per ``analyze`` case, beside the 16 adversarial ones."""
BENCH_WITHOUT_MISSION = {
    "twin": "it times the twin on the paperclip, on flat ground and on rough ground of its own",
    "campaign": f"it flies {DEFAULT_MISSION}",
}
"""The benchmarks that take no mission, and what they run instead."""


def load(args: argparse.Namespace) -> Mission:
    """The mission of ``args.mission`` (see :func:`mission_source`)."""
    return load_mission(mission_source(args.mission))


def model_self_check(mission: Mission) -> list[str]:
    """Check the model the mission will fly with; return the report lines.

    Hover at the start pose must be an equilibrium before and after the grasp, and the drone
    and hook forms (eqs. 6 and 8) must agree under one second of excitation.
    """
    model = HookedQuadrotor()
    xi = np.zeros(16)
    xi[0:3] = mission.drone_start.position_m
    xi[8] = mission.drone_start.yaw_rad
    lines = []
    for kappa, phase in ((1.0, "before grasp"), (0.0, "after grasp")):
        load_mass = model.params.load_mass(kappa, mission.payload.mass_kg)
        u = np.array([model.params.hover_thrust(load_mass), 0.0, 0.0, 0.0])
        residual = np.max(np.abs(model.drone_derivative(xi, u, load_mass)))
        lines.append(
            f"hover {phase:12s} m_L = {load_mass:.3f} kg, F = {u[0]:.3f} N, |ξ̇| = {residual:.1e}"
        )
        if residual > 1e-9:
            raise HookgraspError(f"hover {phase} is not an equilibrium (|ξ̇| = {residual:.2e})")
    load_mass = model.params.load_mass(0.0, mission.payload.mass_kg)
    t = np.arange(0.0, 1.0, EXCITATION_STEP)
    hover = model.params.hover_thrust(load_mass)
    inputs = np.column_stack(
        [
            hover * (1 + 0.1 * np.sin(2 * np.pi * t)),
            5e-4 * np.sin(2 * np.pi * 1.3 * t),
            8e-4 * np.sin(2 * np.pi * 0.9 * t),
            np.zeros_like(t),
        ]
    )
    drone_form = model.simulate("drone", xi, inputs, load_mass, EXCITATION_STEP)
    hook_form = model.simulate("hook", model.hook_state(xi), inputs, load_mass, EXCITATION_STEP)
    gap = np.max(np.abs(model.hook_state(drone_form[-1])[0:3] - hook_form[-1, 0:3]))
    lines.append(f"drone vs hook form after 1 s of excitation: {gap:.1e} m apart")
    if gap > 1e-6:
        raise HookgraspError(f"the two model forms disagree by {gap:.2e} m")
    return lines


def run_check(args: argparse.Namespace) -> int:
    mission = load(args)
    print(mission.summary())
    print()
    print("model")
    for line in model_self_check(mission):
        print(f"  {line}")
    print()
    print("ok: the mission file is valid and the model is consistent")
    return 0


def run_missions(args: argparse.Namespace) -> int:
    """List the shipped missions: name, then the first line of the file's description."""
    missions = shipped_missions()
    width = max(map(len, missions))
    for name, source in missions.items():
        description = load_mission(source).description.strip()
        first = description.splitlines()[0] if description else "(no description)"
        print(f"{name:{width}s}  {first}")
    return 0


def run_plan(args: argparse.Namespace) -> int:
    from groundstation.plan.planner import GraspPlanner
    from groundstation.plan.problem import GraspTask
    from groundstation.plots import plot_plan
    from groundstation.stages import plan_scenario

    mission = load(args)
    print(
        f"mission {mission.name}: UGV at {mission.ugv.speed_m_s} m/s, window "
        f"{mission.grasp.window_s[0]}–{mission.grasp.window_s[1]} s of "
        f"{mission.grasp.duration_s} s"
    )
    planner = GraspPlanner(GraspTask.from_mission(mission))
    print(f"planner built in {planner.build_time_s:.1f} s")
    made = plan_scenario(mission, planner, args.settle, gains=False)
    plan = made.plan
    print(f"forecast: {len(made.forecast.times)} points from the twin")
    print(f"plan: {plan.status.value} — {plan.message}")
    if not plan.success:
        return 1
    position, velocity, yaw = plan.grasp_errors()
    print(
        f"grasp at {plan.grasp_time_s:.2f} s: hook {position * 1e3:.3f} mm from the payload, "
        f"{velocity * 1e2:.3f} cm/s from v_r, {np.rad2deg(yaw):.3f}° from ψ_r"
    )
    print(
        f"J = {plan.objective:.3f}, {plan.iterations} SQP iterations in "
        f"{plan.solve_time_s:.2f} s (QP {plan.timings.get('qp', 0.0):.2f} s), "
        f"max gap {plan.max_gap:.1e}"
    )
    figure = plot_plan(plan, args.out, mission.name)
    print(f"figure: {figure}")
    return 0


def run_bench(args: argparse.Namespace) -> int:
    from groundstation.bench.plan import bench_plan
    from groundstation.bench.report import format_table, jsonable
    from groundstation.bench.twin import bench_twin

    def progress(message: str) -> None:
        print(message, file=sys.stderr)

    if args.mission is not None and args.what in BENCH_WITHOUT_MISSION:
        raise HookgraspError(
            f"bench {args.what} takes no mission ({BENCH_WITHOUT_MISSION[args.what]}); "
            f"leave out {args.mission!r}"
        )
    if args.what == "plan":
        results = bench_plan(load(args), runs=args.runs, progress=progress)
    elif args.what == "station":
        from groundstation.bench.station import bench_station

        results = bench_station(load(args), progress=progress)
    elif args.what == "uplink":
        from groundstation.bench.uplink import run_bench_uplink

        results = run_bench_uplink(load(args), runs=args.runs, progress=progress)
    elif args.what == "campaign":
        from groundstation.campaign.bench import bench_campaign

        results = bench_campaign(runs=args.runs, progress=progress)
    elif args.what == "firmware":
        from groundstation.bench.firmware import run_bench_firmware

        results = run_bench_firmware(load(args), runs=args.runs, progress=progress)
    elif args.what == "replan":
        from groundstation.bench.replan import bench_replan

        results = bench_replan(load(args), replans=args.replans, progress=progress)
    else:
        results = bench_twin(runs=args.runs, progress=progress)
    print(json.dumps(jsonable(results), indent=2) if args.json else format_table(results))
    return 0


def run_mission(args: argparse.Namespace) -> int:
    from groundstation.cli.launcher import flight_log_path, fly

    if args.lockstep and not args.sim:
        raise HookgraspError("--lockstep needs --sim")
    source = mission_source(args.mission)
    mission = load_mission(source)
    kind = "hardware"
    if args.sim:
        kind = "simulated in lockstep" if args.lockstep else "simulated (sim_bridge)"
    if args.dry_run:
        print(f"mission {mission.name}: {kind}, dry run (no take-off, no log)", file=sys.stderr)
        args.log = None
        report = fly(args, mission, source if isinstance(source, Path) else None, dry_run=True)
        print(file=sys.stderr)
        print(report.to_json() if args.json else report.table())
        return 0 if report.ok else 1
    args.log = flight_log_path(args.log, mission.name, args.log_dir, args.overwrite)
    print(f"mission {mission.name}: {kind}, log {args.log}", file=sys.stderr)
    try:
        summary = fly(args, mission, source if isinstance(source, Path) else None)
    except KeyboardInterrupt:  # the station landed first (Station._land_on_exit)
        log = f"; log {args.log}" if args.log.exists() else ""
        print(f"\nstopped by Ctrl-C (a land was sent if the drone flew){log}", file=sys.stderr)
        return 130
    summary = with_figure(summary)
    world_log = world_log_path(summary.log_path)
    if args.sim and world_log.exists():
        summary = dataclasses.replace(summary, world_log_path=world_log)
    print(file=sys.stderr)
    print(summary.to_json() if args.json else summary.report())
    return 0 if summary.grasped else 1


def with_figure(summary: "MissionSummary") -> "MissionSummary":
    """``summary`` with the flight's figure drawn beside its log; a figure that cannot be
    drawn is reported on stderr and leaves the log as it is."""
    from groundstation.flight_figure import render_flight_figure

    try:
        figure = render_flight_figure(summary.log_path)
    except (HookgraspError, LogError, OSError, ValueError) as error:
        print(f"warning: no flight figure: {error}", file=sys.stderr)
        return summary
    return dataclasses.replace(summary, figure_path=figure)


def run_campaign(args: argparse.Namespace) -> int:
    from groundstation.bench.report import jsonable
    from groundstation.campaign.run import run_campaign as fly_campaign
    from groundstation.campaign.spec import load_campaign, seeds_campaign

    if (args.spec is None) == (args.mission is None):
        raise HookgraspError("give a campaign file or --mission NAME (with --seeds N)")
    if args.spec is not None:
        spec = load_campaign(args.spec)
    else:
        spec = seeds_campaign(args.mission, args.seeds, args.first_seed)
    result = fly_campaign(
        spec, args.out, executor=args.executor, workers=args.workers, address=args.address,
        progress_stream=sys.stderr, overwrite=args.overwrite,
    )  # fmt: skip
    print(json.dumps(jsonable(result.as_dict()), indent=2) if args.json else result.report())
    return 0


def run_analyze(args: argparse.Namespace) -> int:
    from groundstation.robust.analysis import AnalysisSettings
    from groundstation.robust.batch import paper_cases, run_batch
    from groundstation.robust.montecarlo import MonteCarloOptions

    mission = load(args)
    cases = paper_cases(speeds=args.speeds)[: args.cases]
    started = time.monotonic()
    # 16 adversarial flights (the δ box's corners, both signs of the worst-case η_0 and d)
    # and a few random ones per case: the random ones have never been the worst
    settings = AnalysisSettings(monte_carlo=MonteCarloOptions(random_samples=MONTE_CARLO_RANDOM))

    def progress(done: int, total: int, result) -> None:
        bar = "#" * round(30 * done / total)
        radius = "—" if result.radius_m is None else f"ρ* {result.radius_m * 1e2:.2f} cm"
        elapsed = time.monotonic() - started
        left = "" if done == total else f", about {elapsed / done * (total - done):.0f} s left"
        print(
            f"\r[{bar:30s}] {done}/{total} case {result.case.index}: {radius} "
            f"({elapsed:.0f} s{left})",
            end="",
            file=sys.stderr,
            flush=True,
        )

    print(
        f"IQC robustness analysis of {len(cases)} cases of {mission.name} on "
        f"{args.workers} worker(s) ({args.executor}): each case is planned, its LQR solved, "
        f"ρ* bounded and {16 + MONTE_CARLO_RANDOM} Monte-Carlo flights flown",
        file=sys.stderr,
    )
    result = run_batch(
        mission,
        cases,
        settings,
        progress=progress,
        workers=args.workers,
        executor=args.executor,
        address=args.address,
    )
    print(file=sys.stderr)
    print(result.to_json() if args.json else result.table())
    return 0 if result.solved else 1


def run_lap(args: argparse.Namespace) -> int:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")  # off-screen; must precede importing mujoco
    from groundstation.twin.render import render_lap

    seed = None if args.flat else args.seed
    render_lap(args.out, speed=args.speed, seed=seed, frames=args.frames)
    print(
        f"one lap at {args.speed} m/s on {'flat' if seed is None else 'rough'} ground: {args.out}"
    )
    return 0
