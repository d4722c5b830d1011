"""The ``groundstation`` command. Only finished subcommands are listed."""

import argparse
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

from groundstation import __version__
from groundstation.errors import ConfigError, HookgraspError
from groundstation.logging_setup import configure_logging
from groundstation.mission.guidance import GuidanceSettings
from groundstation.mission_file import Mission, default_mission, load_mission
from groundstation.model.dynamics import HookedQuadrotor

log = logging.getLogger(__name__)

EXCITATION_STEP = 1e-3
"""Integration step of the model self-check [s]."""


def _model_self_check(mission: Mission) -> list[str]:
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


def _check(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission) if args.mission else default_mission()
    print(mission.summary())
    print()
    print("model")
    for line in _model_self_check(mission):
        print(f"  {line}")
    print()
    print("ok: the mission file is valid and the model is consistent")
    return 0


def _load(args: argparse.Namespace) -> Mission:
    config = getattr(args, "config", None)
    if config is not None and args.mission is not None:
        raise ConfigError("give the mission file once: as an argument or with --config")
    path = args.mission or config
    return load_mission(path) if path else default_mission()


def _plan(args: argparse.Namespace) -> int:
    from groundstation.plan.planner import GraspPlanner
    from groundstation.plan.problem import GraspTask
    from groundstation.plots import plot_plan
    from groundstation.scenario import Scenario

    mission = _load(args)
    print(
        f"mission {mission.name}: UGV at {mission.ugv.speed_m_s} m/s, window "
        f"{mission.grasp.window_s[0]}–{mission.grasp.window_s[1]} s of "
        f"{mission.grasp.duration_s} s"
    )
    scenario = Scenario.from_mission(mission)
    scenario.drive(args.settle)
    forecast = scenario.forecast(mission.grasp.duration_s)
    print(f"forecast: {len(forecast.times)} points from the twin")
    planner = GraspPlanner(GraspTask.from_mission(mission))
    print(f"planner built in {planner.build_time_s:.1f} s")
    plan = planner.plan(forecast, scenario.drone_start_hook_state(HookedQuadrotor()))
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


def _bench(args: argparse.Namespace) -> int:
    from groundstation.bench import bench_plan, bench_twin, format_table, jsonable

    def progress(message: str) -> None:
        print(message, file=sys.stderr)

    if args.what == "plan":
        results = bench_plan(_load(args), runs=args.runs, progress=progress)
    elif args.what == "station":
        from groundstation.bench_station import bench_station

        results = bench_station(_load(args), progress=progress)
    elif args.what == "uplink":
        from groundstation.bench_uplink import run_bench_uplink

        results = run_bench_uplink(_load(args), runs=args.runs, progress=progress)
    elif args.what == "campaign":
        from groundstation.campaign.bench import bench_campaign

        results = bench_campaign(runs=args.runs, progress=progress)
    elif args.what == "replan":
        from groundstation.bench_replan import bench_replan

        results = bench_replan(_load(args), replans=args.replans, progress=progress)
    else:
        results = bench_twin(runs=args.runs, progress=progress)
    print(json.dumps(jsonable(results), indent=2) if args.json else format_table(results))
    return 0


def _mission(args: argparse.Namespace) -> int:
    from groundstation.launcher import fly

    mission = _load(args)
    if args.lockstep and not args.sim:
        raise HookgraspError("--lockstep needs --sim")
    kind = "hardware"
    if args.sim:
        kind = "simulated in lockstep" if args.lockstep else "simulated (sim_bridge)"
    print(f"mission {mission.name}: {kind}, log {args.log}", file=sys.stderr)
    summary = fly(args, mission, args.mission or args.config)
    print(file=sys.stderr)
    print(summary.to_json() if args.json else summary.report())
    return 0 if summary.grasped else 1


def _campaign(args: argparse.Namespace) -> int:
    from groundstation.bench import jsonable
    from groundstation.campaign.run import run_campaign
    from groundstation.campaign.spec import load_campaign, seeds_campaign

    if (args.spec is None) == (args.mission is None):
        raise HookgraspError("give a campaign file or --mission NAME (with --seeds N)")
    if args.spec is not None:
        spec = load_campaign(args.spec)
    else:
        spec = seeds_campaign(args.mission, args.seeds, args.first_seed)
    result = run_campaign(
        spec, args.out, executor=args.executor, workers=args.workers, address=args.address,
        progress_stream=sys.stderr,
    )  # fmt: skip
    print(json.dumps(jsonable(result.as_dict()), indent=2) if args.json else result.report())
    return 0


def _analyze(args: argparse.Namespace) -> int:
    from groundstation.mission_file import shipped_missions
    from groundstation.robust.analysis import AnalysisSettings
    from groundstation.robust.batch import paper_cases, run_batch
    from groundstation.robust.montecarlo import MonteCarloOptions

    if args.mission is None and getattr(args, "config", None) is None:
        # the paper's batch flies the paperclip flight (Sec. VI-B), not the default mission
        mission = load_mission(shipped_missions()["flight_1"])
    else:
        mission = _load(args)
    cases = paper_cases(speeds=args.speeds)[: args.cases]
    started = time.monotonic()
    # 16 adversarial flights (the δ box's corners, both signs of the worst-case η_0 and d)
    # and 4 random ones per case: the random ones have never been the worst
    settings = AnalysisSettings(monte_carlo=MonteCarloOptions(random_samples=4))

    def progress(done: int, total: int, result) -> None:
        bar = "#" * round(30 * done / total)
        radius = "—" if result.radius_m is None else f"ρ* {result.radius_m * 1e2:.2f} cm"
        print(
            f"\r[{bar:30s}] {done}/{total} case {result.case.index}: {radius} "
            f"({time.monotonic() - started:.0f} s)",
            end="",
            file=sys.stderr,
            flush=True,
        )

    print(
        f"IQC robustness analysis of {len(cases)} cases of {mission.name} "
        f"(about a minute per case and worker on this machine)",
        file=sys.stderr,
    )
    result = run_batch(mission, cases, settings, progress=progress, workers=args.workers)
    print(file=sys.stderr)
    print(result.to_json() if args.json else result.table())
    return 0 if result.solved else 1


def _lap(args: argparse.Namespace) -> int:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")  # off-screen; must precede importing mujoco
    from groundstation.twin.render import render_lap

    seed = None if args.flat else args.seed
    render_lap(args.out, speed=args.speed, seed=seed, frames=args.frames)
    print(
        f"one lap at {args.speed} m/s on {'flat' if seed is None else 'rough'} ground: {args.out}"
    )
    return 0


def _review(args: argparse.Namespace) -> int:
    from logs.errors import LogError
    from logs.reader import open_log

    try:
        loss = open_log(args.log).loss_report()
        if loss is not None:
            print(f"warning: {args.log}: {loss}", file=sys.stderr)
        if args.save:
            from logs.rerun_view import save_review

            print(f"recording written: {save_review(args.log, args.save)}")
            return 0
        from logs.rerun_view import spawn_review

        spawn_review(args.log)
    except (LogError, OSError) as error:
        print(f"error: {args.log}: {error}", file=sys.stderr)
        return 2
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="groundstation",
        description="Ground station for hook-based aerial grasping from a moving platform.",
    )
    parser.add_argument("--version", action="version", version=f"hookgrasp {__version__}")
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more log output (-v, -vv)"
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    check = commands.add_parser(
        "check",
        help="validate a mission file and self-check the dynamics model it flies with",
        description=(
            "Parse a mission file (default: the paper's rough-terrain scenario), print the "
            "task, and check the quadrotor-hook model: hover is an equilibrium before and "
            "after the grasp, and the drone and hook forms of the equations agree."
        ),
    )
    check.add_argument("mission", nargs="?", type=Path, help="mission TOML file")
    check.set_defaults(run=_check)

    plan = commands.add_parser(
        "plan",
        help="forecast the payload with the twin and plan the grasp; print and plot the plan",
        description=(
            "Stand the UGV on its path, drive it up to speed, forecast the payload with the "
            "digital twin, solve the grasp OCP (paper eq. 15) with the SQP planner, and write "
            "a figure of the plan (paths, κ and ε, rod angles, speeds)."
        ),
    )
    plan.add_argument("mission", nargs="?", type=Path, help="mission TOML file")
    plan.add_argument("--out", type=Path, default=Path("plan.png"), help="figure file")
    plan.add_argument(
        "--settle", type=float, default=2.0, help="seconds the UGV drives before the forecast [s]"
    )
    plan.set_defaults(run=_plan)

    bench = commands.add_parser(
        "bench",
        help="benchmarks with ratios against a reference measured in the same run",
        description=(
            "plan: cold SQP, warm replan and IPOPT on the same transcription of a mission "
            "(default: rough terrain); station: mocap frame in to poses out at 360 Hz "
            "against python -m sim_bridge; twin: the forecast's real-time factor against "
            "the 1 ms world; uplink: a plan's bundle through the radio model; replan: a cold "
            "plan, then replans from perturbed measurements through the station's worker, "
            "per stage (predict, plan, lqr, encode, upload) and their sum, the reaction time, "
            "and terminal guidance's shift at the same points (fresh forecast, radio)."
        ),
    )
    bench.add_argument("what", choices=["plan", "station", "twin", "uplink", "replan", "campaign"])
    bench.add_argument("mission", nargs="?", type=Path, help="mission TOML file (not for twin)")
    bench.add_argument("--runs", type=int, default=3, help="repetitions of each timing")
    bench.add_argument("--replans", type=int, default=12, help="replan: how many replans")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.set_defaults(run=_bench)

    mission = commands.add_parser(
        "mission",
        help="fly the whole mission: take off, predict, plan, upload, track, replan, grasp, land",
        description=(
            "With --sim the MuJoCo world, the fake drone and the fake mocap start as a process "
            "on loopback and the station reaches them through the real drivers. Otherwise give "
            "the drone (--crazyflie URI or --mavlink URL) and the mocap (--natnet HOST). "
            "Writes an MCAP log and prints a summary; exit status 0 only if the payload was "
            "grasped."
        ),
    )
    mission.add_argument("mission", nargs="?", type=Path, help="mission TOML file")
    mission.add_argument("--config", type=Path, metavar="FILE", help="mission TOML file")
    mission.add_argument("--sim", action="store_true", help="fly against sim_bridge")
    mission.add_argument("--crazyflie", metavar="URI", help="e.g. radio://0/80/2M/E7E7E7E7E7")
    mission.add_argument("--mavlink", metavar="URL", help="e.g. udpout:192.0.2.1:14550")
    mission.add_argument("--natnet", metavar="HOST", help="the Motive host")
    mission.add_argument("--log", type=Path, default=Path("flight.mcap"), help="MCAP log")
    mission.add_argument(
        "--radio-loss",
        type=float,
        default=0.0,
        help="--sim: mean packet loss of the fake radio, 0 … 1",
    )
    mission.add_argument(
        "--radio-latency",
        type=float,
        default=0.002,
        help="--sim: one-way latency of the fake radio [s]",
    )
    mission.add_argument(
        "--mocap-dropout",
        metavar="START_S:DURATION_S",
        action="append",
        help="--sim: tracking lost in that span (repeatable)",
    )
    mission.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing key file")
    mission.add_argument(
        "--seed", type=int, default=0, help="--sim: seed of the fake radio and the IMU noise"
    )
    mission.add_argument(
        "--lockstep",
        action="store_true",
        help="--sim: one process on one simulated clock (deterministic, faster than real time)",
    )
    mission.add_argument(
        "--mocap-rate", type=float, default=120.0, help="--lockstep: NatNet frames per second"
    )
    mission.add_argument(
        "--truth-inertia-scale",
        type=float,
        default=1.0,
        help="--lockstep: the world's drone inertia over the nominal (model mismatch)",
    )
    mission.add_argument(
        "--truth-friction-scale",
        type=float,
        default=1.0,
        help="--lockstep: the world's rod-joint friction over the nominal (model mismatch)",
    )
    mission.add_argument(
        "--truth-ugv-speed-scale",
        type=float,
        default=1.0,
        help="--lockstep: the world's UGV speed over the mission's (model mismatch)",
    )
    mission.add_argument(
        "--guidance-window",
        type=float,
        default=GuidanceSettings().window_s,
        help="terminal guidance this long before the grasp [s] (0: none; default %(default)s)",
    )
    mission.add_argument(
        "--charge",
        choices=("model", "measured"),
        default="model",
        help="--lockstep: station computation charged by the latency model (deterministic) or "
        "as measured here (default: model)",
    )
    mission.add_argument("--rerun", action="store_true", help="show the flight live in Rerun")
    mission.add_argument("--json", action="store_true", help="print the summary as JSON")
    mission.set_defaults(run=_mission)

    analyze = commands.add_parser(
        "analyze",
        help="IQC robustness batch (paper Sec. V): ρ* per case against Monte-Carlo flights",
        description=(
            "For each case (UGV speed × drone start; the paper's 48 by default) plan, compute "
            "the LTV-LQR, bound the hook's error at the grasp by the IQC analysis (Riccati "
            "route) and fly Monte-Carlo runs of the nonlinear loop; print a table."
        ),
    )
    analyze.add_argument("mission", nargs="?", type=Path, help="mission TOML file")
    analyze.add_argument("--cases", type=int, default=None, help="only the first N cases")
    analyze.add_argument(
        "--speeds", type=float, nargs="+", default=[0.6, 0.8, 1.0], help="UGV speeds [m/s]"
    )
    analyze.add_argument("--workers", type=int, default=1, help="processes")
    analyze.add_argument("--json", action="store_true", help="print one JSON object")
    analyze.set_defaults(run=_analyze)

    lap = commands.add_parser(
        "lap",
        help="render one lap of the UGV, trailer and payload on the terrain to a PNG",
        description=(
            "Drive the UGV once round the paperclip in the MuJoCo world, revealing the rough "
            "terrain part by part, and save snapshots side by side (off-screen, EGL)."
        ),
    )
    lap.add_argument("--out", type=Path, default=Path("lap.png"), help="PNG file")
    lap.add_argument("--speed", type=float, default=0.5, help="UGV reference speed [m/s]")
    lap.add_argument("--seed", type=int, default=2, help="terrain seed")
    lap.add_argument("--flat", action="store_true", help="flat ground instead of rough")
    lap.add_argument("--frames", type=int, default=6, help="number of snapshots")
    lap.set_defaults(run=_lap)

    review = commands.add_parser(
        "review",
        help="open a flight log (MCAP) in Rerun with a prepared layout",
        description=(
            "3-D scene, planned against flown hook path, rod angles, tracking errors, solver "
            "and link timings, mission events. With --save the recording goes to an .rrd file "
            "and no viewer is started."
        ),
    )
    review.add_argument("log", type=Path, help="MCAP flight log")
    review.add_argument("--save", type=Path, help="write the recording here instead")
    review.set_defaults(run=_review)

    campaign = commands.add_parser(
        "campaign",
        help="many seeded lockstep missions over mission fields and faults: success rates",
        description=(
            "Fly every run of a campaign file (groundstation.campaign.spec), or --mission NAME "
            "--seeds N, in lockstep on this machine's cores or a Ray cluster; write runs.csv, "
            "summary.json and success.png, and print success rates with 95 % intervals, "
            "causes and the command that replays each failure."
        ),
    )
    campaign.add_argument("spec", nargs="?", type=Path, help="campaign TOML file")
    campaign.add_argument("--mission", help="instead of a file: a shipped mission or file")
    campaign.add_argument("--seeds", type=int, default=10, help="with --mission (default: 10)")
    campaign.add_argument("--first-seed", type=int, default=0, help="(default: 0)")
    campaign.add_argument(
        "--executor", choices=("local", "ray"), default="local", help="(default: local)"
    )
    campaign.add_argument("--address", help="--executor ray: the cluster's HOST:PORT")
    campaign.add_argument("--workers", type=int, help="processes (default: the cores here)")
    campaign.add_argument(
        "--out", type=Path, default=Path("campaign"), help="results directory (default: campaign)"
    )
    campaign.add_argument("--json", action="store_true", help="print one JSON object")
    campaign.set_defaults(run=_campaign)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    configure_logging(args.verbose)
    try:
        return args.run(args)
    except HookgraspError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
