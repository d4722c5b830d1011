"""The options of each ``groundstation`` subcommand but ``review``
(:func:`groundstation.cli.review.add_review_parser`); :func:`groundstation.cli.parser.build_parser`
adds them in the order ``--help`` lists them.
"""

import argparse
import os
from collections.abc import Callable
from pathlib import Path

from groundstation.campaign.spans import span_argument
from groundstation.cli import commands as run
from groundstation.config.mission_file import DEFAULT_MISSION
from groundstation.executors import EXECUTORS
from groundstation.mission.guidance import GuidanceSettings

LOG_DIRECTORY = Path("flights")
"""Where ``mission`` writes each run's log when no ``--log`` names one (relative to the working
directory); :func:`groundstation.cli.launcher.flight_log_path` names the file."""
MISSION_HELP = (
    f"mission TOML file, or a shipped mission's name (groundstation missions); "
    f"default: {DEFAULT_MISSION}"
)
AddCommand = Callable[[str, str, str], argparse.ArgumentParser]
"""Adds a subcommand: ``(name, help, description)`` to its parser, with the shared options."""


def add_check_parser(command: AddCommand) -> None:
    """The ``check`` subcommand."""
    check = command(
        "check",
        "validate a mission file and self-check the dynamics model it flies with",
        "Parse a mission, print the task, and check the quadrotor-hook model: hover is an "
        "equilibrium before and after the grasp, and the drone and hook forms of the "
        "equations agree.",
    )
    check.add_argument("mission", nargs="?", help=MISSION_HELP)
    check.set_defaults(run=run.run_check)


def add_missions_parser(command: AddCommand) -> None:
    """The ``missions`` subcommand."""
    missions = command(
        "missions",
        "list the shipped missions, one line each",
        "The missions shipped in groundstation/scenarios, by the name every command takes "
        "in place of a mission file, with the first line of each one's description.",
    )
    missions.set_defaults(run=run.run_missions)


def add_plan_parser(command: AddCommand) -> None:
    """The ``plan`` subcommand."""
    plan = command(
        "plan",
        "forecast the payload with the twin and plan the grasp; print and plot the plan",
        "Stand the UGV on its path, drive it up to speed, forecast the payload with the "
        "digital twin, solve the grasp OCP (paper eq. 15) with the SQP planner, and write "
        "a figure of the plan (paths, κ and ε, rod angles, speeds).",
    )
    plan.add_argument("mission", nargs="?", help=MISSION_HELP)
    plan.add_argument(
        "--out", type=Path, default=Path("plan.png"), metavar="PNG", help="figure file"
    )
    plan.add_argument(
        "--settle",
        type=float,
        default=2.0,
        metavar="S",
        help="seconds the UGV drives before the forecast [s]",
    )
    plan.set_defaults(run=run.run_plan)


def add_bench_parser(command: AddCommand) -> None:
    """The ``bench`` subcommand: one benchmark per call, named by ``what``."""
    bench = command(
        "bench",
        "benchmarks with ratios against a reference measured in the same run",
        "plan: cold SQP, warm replan and IPOPT on the same transcription of a mission; "
        "station: mocap frame in to poses out at 360 Hz against python -m sim_bridge; twin: "
        "the forecast's real-time factor against the 1 ms world; uplink: a plan's bundle "
        "through the radio model; replan: a cold plan, then replans from perturbed "
        "measurements through the station's worker, per stage (predict, plan, lqr, encode, "
        "upload) and their sum, the reaction time, and terminal guidance's shift at the same "
        "points (fresh forecast, radio); campaign: the same lockstep runs of "
        f"{DEFAULT_MISSION} on one and on all workers (runs per hour, speed-up over real time, "
        "a worker's peak memory); firmware: "
        "the onboard core's 500 Hz tick on a plan's bundle, in C, through its binding and "
        "in the Python law, with its flops and the STM32F405's budget.",
    )
    bench.add_argument(
        "what", choices=["plan", "station", "twin", "uplink", "replan", "campaign", "firmware"],
        help="which benchmark (see above)",
    )  # fmt: skip
    bench.add_argument(
        "mission", nargs="?",
        help=f"{MISSION_HELP}; twin and campaign take none (refused)",
    )  # fmt: skip
    bench.add_argument(
        "--runs", type=int, default=3, metavar="N",
        help="plan: repetitions of each timing (cold, warm replan, one iteration, IPOPT); "
        "twin: timed forecasts per ground and model (and up to 3 starts of the error); "
        "uplink: uploads per link and loss; firmware: timing passes over the plan's ticks; "
        "campaign: lockstep runs per pass, rounded up to a multiple of the cores; station "
        "and replan do not use it",
    )  # fmt: skip
    bench.add_argument(
        "--replans", type=int, default=12, metavar="N",
        help="replan only: how many replans, spread over the cold plan",
    )  # fmt: skip
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.set_defaults(run=run.run_bench)


def add_analyze_parser(command: AddCommand) -> None:
    """The ``analyze`` subcommand."""
    analyze = command(
        "analyze",
        "IQC robustness batch (paper Sec. V): ρ* per case against Monte-Carlo flights",
        "For each case (UGV speed × drone start on the paperclip; 16 starts × the speeds, 48 "
        "by default) plan, compute the LTV-LQR, bound the hook's error at the grasp by the "
        f"IQC analysis (Riccati route) and fly {16 + run.MONTE_CARLO_RANDOM} Monte-Carlo runs "
        "of the nonlinear loop (16 adversarial, the rest random); print a table. A case "
        "takes from half a minute (flight_1) to a minute (rough_terrain) per worker on two "
        "cores; the progress line says how long the rest will take.",
    )
    analyze.add_argument("mission", nargs="?", help=MISSION_HELP)
    analyze.add_argument(
        "--cases", type=int, metavar="N", help="only the first N cases (default: all)"
    )
    analyze.add_argument(
        "--speeds",
        type=float,
        nargs="+",
        default=[0.6, 0.8, 1.0],
        metavar="V",
        help="UGV speeds [m/s]",
    )
    cores = os.cpu_count() or 1
    analyze.add_argument(
        "--workers", type=int, default=cores, metavar="N",
        help="processes (1: the cases run in this one); all the cores here",
    )  # fmt: skip
    analyze.add_argument(
        "--executor", choices=EXECUTORS, default="local", help="where the cases run"
    )
    analyze.add_argument(
        "--address", metavar="HOST:PORT", help="--executor ray: the cluster's address"
    )
    analyze.add_argument("--json", action="store_true", help="print one JSON object")
    analyze.set_defaults(run=run.run_analyze)


def add_lap_parser(command: AddCommand) -> None:
    """The ``lap`` subcommand."""
    lap = command(
        "lap",
        "render one lap of the UGV, trailer and payload on the terrain to a PNG",
        "Drive the UGV once round the paperclip in the MuJoCo world, revealing the rough "
        "terrain part by part, and save snapshots side by side (off-screen, EGL).",
    )
    lap.add_argument("--out", type=Path, default=Path("lap.png"), metavar="PNG", help="PNG file")
    lap.add_argument(
        "--speed", type=float, default=0.5, metavar="V", help="UGV reference speed [m/s]"
    )
    lap.add_argument("--seed", type=int, default=2, metavar="N", help="terrain seed")
    lap.add_argument("--flat", action="store_true", help="flat ground instead of rough")
    lap.add_argument("--frames", type=int, default=6, metavar="N", help="number of snapshots")
    lap.set_defaults(run=run.run_lap)


def add_campaign_parser(command: AddCommand) -> None:
    """The ``campaign`` subcommand."""
    campaign = command(
        "campaign",
        "many seeded lockstep missions over mission fields and faults: success rates",
        "Fly every run of a campaign file (groundstation.campaign.spec), or --mission NAME "
        "--seeds N, in lockstep on this machine's cores or a Ray cluster; write runs.csv, "
        "summary.json and, when some scalar value varies, success.png into --out, never over "
        "an earlier campaign's results unless --overwrite; print success rates "
        "with 95 % intervals (overall, per grid value, per bin of each sampled number), "
        "causes and the commands that replay each failure (lockstep, and real time with "
        "--rerun).",
    )
    campaign.add_argument("spec", nargs="?", type=Path, help="campaign TOML file")
    campaign.add_argument(
        "--mission", metavar="NAME",
        help="the mission when no campaign file is given: a shipped mission's name or a "
        "mission file, flown as it is with --seeds seeds",
    )  # fmt: skip
    campaign.add_argument(
        "--seeds", type=int, default=10, metavar="N", help="with --mission: how many seeds"
    )
    campaign.add_argument(
        "--first-seed", type=int, default=0, metavar="N", help="with --mission: the first"
    )
    campaign.add_argument(
        "--executor", choices=EXECUTORS, default="local", help="where the runs fly"
    )
    campaign.add_argument(
        "--address", metavar="HOST:PORT", help="--executor ray: the cluster's address"
    )
    campaign.add_argument(
        "--workers", type=int, metavar="N", help="processes (default: the cores here)"
    )
    campaign.add_argument(
        "--out", type=Path, default=Path("campaign"), metavar="DIR",
        help="results directory, refused if it holds an earlier campaign's results",
    )  # fmt: skip
    campaign.add_argument(
        "--overwrite", action="store_true",
        help="let --out replace an earlier campaign's results (they are removed first)",
    )  # fmt: skip
    campaign.add_argument("--json", action="store_true", help="print one JSON object")
    campaign.set_defaults(run=run.run_campaign)


def add_mission_parser(command: AddCommand) -> None:
    """The ``mission`` subcommand, whose options are many."""
    mission = command(
        "mission",
        "fly the whole mission: take off, predict, plan, upload, track, replan, grasp, land",
        "With --sim the MuJoCo world, the fake drone and the fake mocap start as a process "
        "on loopback and the station reaches them through the real drivers. Otherwise give "
        "the hardware: a profile (--hardware PROFILE.toml: link, mocap, rigid bodies, up "
        "axis; docs/hardware.md), or the drone (--crazyflie URI or --mavlink URL) and the "
        "mocap (--natnet HOST), the flags overriding the profile's fields. "
        "Writes an MCAP log, a new file per run unless --log names one, and prints a "
        "summary that says where the log is; exit status 0 only if the payload was grasped. "
        "--dry-run checks the link, the mocap's bodies and one plan, and stops before "
        "take-off: exit status 0 if everything is there.",
    )
    add = mission.add_argument
    add("mission", nargs="?", help=MISSION_HELP)
    add("--sim", action="store_true", help="fly against sim_bridge")
    add(
        "--hardware", metavar="PROFILE",
        help="hardware profile TOML (or a shipped profile's name: example, sim_bridge)",
    )  # fmt: skip
    add(
        "--dry-run", action="store_true",
        help="connect link and mocap, check every body is tracked, plan once, print what was "
        "found; never take off (exit 0 if ready, 1 if not)",
    )  # fmt: skip
    _add_mission_hardware_options(mission)
    _add_mission_log_options(mission)
    _add_mission_fault_options(mission)
    add("--signing-key", metavar="FILE", help="MAVLink 2 signing key file")
    _add_mission_simulated_world_options(mission)
    add(
        "--guidance-window", type=float, default=GuidanceSettings().window_s, metavar="S",
        help="terminal guidance this long before the grasp [s], 0 for none",
    )  # fmt: skip
    add(
        "--charge", choices=("model", "measured"), default="model",
        help="--lockstep: station computation charged by the latency model (deterministic) "
        "or as measured here",
    )  # fmt: skip
    add("--rerun", action="store_true", help="show the flight live in Rerun")
    add("--json", action="store_true", help="print the summary as JSON")
    mission.set_defaults(run=run.run_mission)


def _add_mission_hardware_options(mission: argparse.ArgumentParser) -> None:
    """The hardware: the drone's link, the mocap and the terrain news server."""
    add = mission.add_argument
    add("--crazyflie", metavar="URI", help="e.g. radio://0/80/2M/E7E7E7E7E7 or udp://HOST:PORT")
    add(
        "--mavlink", metavar="URL",
        help="e.g. udp:0.0.0.0:14550 (listen, as MAVProxy), udpout:HOST:PORT, tcp:HOST:PORT, "
        "/dev/ttyACM0,57600",
    )  # fmt: skip
    add("--natnet", metavar="HOST", help="the Motive host (required on hardware, or a profile's)")
    add(
        "--natnet-local",
        metavar="IP",
        help="this machine's address on the mocap network (default: 127.0.0.1 for a Motive "
        "on this machine, else every interface, 0.0.0.0)",
    )
    add(
        "--natnet-multicast",
        action=argparse.BooleanOptionalAction,
        help="Motive streams multicast (its default) instead of unicast (without either: "
        "the profile's, else unicast)",
    )
    add(
        "--natnet-up-axis", choices=("z", "y"),
        help="Motive's streaming up axis; y is converted to the station's z-up world (without "
        "it: the profile's, else z)",
    )  # fmt: skip
    add(
        "--news", metavar="HOST:PORT",
        help="hardware: subscribe to a terrain news server there, as --sim does to its own "
        "(python -m sim_bridge serves one on 127.0.0.1:19870; default: none)",
    )  # fmt: skip


def _add_mission_log_options(mission: argparse.ArgumentParser) -> None:
    """Where the flight log goes."""
    add = mission.add_argument
    add(
        "--log", type=Path, metavar="FILE",
        help="MCAP log, refused if it or the world log or figure beside it exists (default: a "
        "new TIME_MISSION.mcap in --log-dir)",
    )  # fmt: skip
    add("--log-dir", type=Path, default=LOG_DIRECTORY, metavar="DIR", help="where new logs go")
    add(
        "--overwrite", action="store_true",
        help="let --log replace an existing log (and the world log and figure beside it)",
    )  # fmt: skip


def _add_mission_fault_options(mission: argparse.ArgumentParser) -> None:
    """--sim: faults of the fake radio and the fake mocap."""
    add = mission.add_argument
    add("--radio-loss", type=float, default=0.0, metavar="P", help="--sim: mean packet loss, 0 … 1")
    add(
        "--radio-bit-errors",
        type=float,
        default=0.0,
        metavar="BER",
        help="--sim: probability that a bit on the air flips",
    )
    add(
        "--radio-latency",
        type=float,
        default=0.002,
        metavar="S",
        help="--sim: one-way radio latency [s]",
    )
    add(
        "--mocap-dropout", metavar="START_S:DURATION_S", action="append",
        help="--sim: tracking lost in that span (repeatable)",
    )  # fmt: skip
    add(
        "--radio-blackout", metavar="START_S:DURATION_S", action="append", type=span_argument,
        help="--sim: the radio silent both ways in that span, counted from the station's first "
        "packet, the mission's start (repeatable)",
    )  # fmt: skip


def _add_mission_simulated_world_options(mission: argparse.ArgumentParser) -> None:
    """--sim and --lockstep: the noise seed, the simulated clock and the world's truth scales."""
    add = mission.add_argument
    add(
        "--seed",
        type=int,
        default=0,
        metavar="N",
        help="--sim: seed of the fake radio and the IMU noise",
    )
    add(
        "--lockstep", action="store_true",
        help="--sim: one process on one simulated clock (deterministic, faster than real time)",
    )  # fmt: skip
    add("--mocap-rate", type=float, default=120.0, metavar="HZ", help="--lockstep: NatNet rate")
    for what, help in (
        ("inertia", "the world's drone inertia over the nominal"),
        ("friction", "the world's rod-joint friction over the nominal"),
        ("ugv-speed", "the world's UGV speed over the mission's"),
    ):
        add(
            f"--truth-{what}-scale",
            type=float,
            default=1.0,
            metavar="X",
            help=f"--lockstep: {help}",
        )
