"""``groundstation bench replan``: the reaction loop, stage by stage, over a series of replans.

On the mission (default: rough terrain) the station's planning worker is started as the
station starts it (:func:`groundstation.worker.start_worker`: a spawned process with
single-threaded BLAS, the planner's functions compiled) and asked for

1. a cold plan, measured after the UGV has driven up to speed, starting
   :data:`COLD_LEAD_S` later;
2. ``replans`` replans at points spread evenly from 1 s into the plan to 1 s before its
   grasp, each as the station makes one: a :class:`~groundstation.plan_jobs.PlanJob` with
   ``previous_plan_id`` the last plan (so each shifts the plan before it), measured
   :data:`REPLAN_LEAD_S` before its start from the simulated world driven on to that time,
   and the drone measured off its plan by a seeded random 3 cm and 5 cm/s (the deviation a
   replan answers).

Every replan's first bundle (its head, :mod:`groundstation.bundling`: what the reaction
waits for) is then uploaded as a mission uploads it, at the link's
:data:`~drivers.crazyflie.app_link.UPLOAD_RATE`: the real
:class:`~drivers.crazyflie.link.CrazyflieLink` over ``udp://`` to
``python -m sim_bridge.fake_crazyflie`` behind the radio model (500 packets/s each way, no
loss), until the fake has confirmed the bundle's CRC.

Reported per stage (predict, plan, lqr, encode as the worker timed them; upload as the
link's report gives it), over the replans that succeeded: min, median, p95 and max [s]; the
reaction time of each replan, the sum of its five stages, as ``reaction_p50_s`` and
``reaction_p95_s``.

The other way a correction reaches the drone, terminal guidance's shift
(:mod:`groundstation.mission.guidance`), is measured at the same points: the loop's fresh
forecast over the guidance window from the same measurement, asked of the same worker
(submitted and received as the station does), the wait for the next forecast slot (a
deviation is measured at any instant of the forecast period: a seeded uniform draw) and
half the radio's round trip after the uploads; their sums as ``shift.reaction_p50_s`` and
``shift.reaction_p95_s``. The reference measured in the same run: the LQR of every replan's plan
solved again in this process by both routes of :func:`groundstation.control.lqr.solve_lqr`,
the per-tick CasADi function and the numpy route (batched numpy and a Python loop over the
ticks, the implementation before it), their ratio and the largest difference of their
gains. Timings are wall-clock on whatever the machine is doing; no test asserts on them.
"""

import asyncio
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from drivers.link import open_link
from groundstation.bench.uplink import fake_process
from groundstation.config.mission_file import Mission, default_mission
from groundstation.geometry import reorder_quaternion
from groundstation.mission.commands import SOON_REPLAN_ITERATIONS

COLD_LEAD_S = 2.0
"""The cold plan starts this long after its measurement [s]."""
REPLAN_LEAD_S = 0.5
"""A replan starts this long after its measurement [s]: the reaction loop's budget."""
SETTLE_S = 1.0
"""The UGV drives this long before the first measurement [s]."""
DRONE_OFFSET_M, DRONE_OFFSET_MPS = 0.03, 0.05
"""How far the measured drone is off its plan at a replan: position [m], velocity [m/s]."""
STAGES = ("predict", "plan", "lqr", "encode", "upload")


def _spread(values: list[float]) -> dict[str, float]:
    """min, median, p95 (linear interpolation between order statistics) and max."""
    if not values:
        return {}
    return {
        "min": min(values),
        "median": statistics.median(values),
        "p95": float(np.percentile(values, 95)),
        "max": max(values),
    }


def _track(body, t: float):
    """A :class:`~groundstation.estimate.tracks.BodyTrack` at station time ``t`` of a true body."""
    from groundstation.estimate.tracks import BodyTrack

    return BodyTrack(
        t,
        np.array(body.position, dtype=float),
        np.array(body.velocity, dtype=float),
        reorder_quaternion(body.quaternion, "wxyz", "xyzw"),
        np.array(body.angular_velocity, dtype=float),
    )


def _job(plan_id: int, start: float, measured: float, truth, hook, previous=None, **options):
    from groundstation.plan_jobs import PlanJob

    tracks = (_track(truth.car, measured), _track(truth.trailer, measured))
    return PlanJob(
        plan_id,
        start,
        measured,
        *tracks,
        _track(truth.payload, measured),
        np.asarray(hook, dtype=float),
        previous_plan_id=previous,
        dolly=_track(truth.dolly, measured),
        requested_at=measured,
        **options,
    )


def _offset(rng: np.random.Generator, size: float) -> np.ndarray:
    direction = rng.normal(size=3)
    return size * direction / np.linalg.norm(direction)


def _lqr_reference(mission: Mission, outcomes: list, progress) -> dict:
    """Both LQR routes on every replan's plan, back to back in this process (the reference)."""
    from groundstation.control.lqr import Linearization, LqrWeights
    from groundstation.model.dynamics import HookedQuadrotor
    from groundstation.stages import control_stage

    model = HookedQuadrotor()  # the worker's nominal model (the planner's default parameters)
    linearization = Linearization(model)
    weights = LqrWeights.from_controller_spec(mission.controller)
    rate = mission.controller.rate_hz
    times = {"casadi": [], "numpy": []}
    differences = []
    first = outcomes[0]
    warm = SimpleNamespace(times=first.times, states=first.states, inputs=first.inputs)
    control_stage(model, linearization, weights, warm, mission.payload.mass_kg, rate)  # builds
    for outcome in outcomes:
        plan = SimpleNamespace(times=outcome.times, states=outcome.states, inputs=outcome.inputs)
        gains = {}
        for route in times:
            started = time.perf_counter()
            _, schedule = control_stage(
                model, linearization, weights, plan, mission.payload.mass_kg, rate, route
            )
            times[route].append(time.perf_counter() - started)
            gains[route] = schedule.gains
        scale = float(np.abs(gains["numpy"]).max())
        differences.append(float(np.abs(gains["casadi"] - gains["numpy"]).max()) / scale)
        progress(
            f"lqr reference, plan {outcome.plan_id}: casadi {times['casadi'][-1]:.3f} s, "
            f"numpy {times['numpy'][-1]:.3f} s"
        )
    return {
        "lqr_casadi_s": _spread(times["casadi"]),
        "lqr_numpy_s": _spread(times["numpy"]),
        "ratio_lqr_numpy_over_casadi": _spread(
            [n / c for n, c in zip(times["numpy"], times["casadi"], strict=True)]
        ),
        "lqr_gain_difference_relative_max": max(differences, default=0.0),
    }


async def _upload_all(uri: str, bundles: list[bytes], cache: Path) -> tuple[list, float]:
    """The upload reports, and the link's one-way time after them [s]."""
    reports = []
    async with asyncio.timeout(60 + 30 * len(bundles)):
        async with open_link(uri, cache_dir=cache) as link:
            for index, data in enumerate(bundles):
                reports.append(await link.upload(data, slot=index % 2))
            return reports, link.statistics().one_way_s


def _shift_path(loop_forecast_s: list[float], one_way: float, seed: int) -> dict:
    """Terminal guidance's reaction (module docstring): wait, fresh forecast, radio."""
    from groundstation.mission.guidance import GuidanceSettings

    period = GuidanceSettings().forecast_period_s
    waits = np.random.default_rng(seed).uniform(0.0, period, len(loop_forecast_s)).tolist()
    reactions = [w + f + one_way for w, f in zip(waits, loop_forecast_s, strict=True)]
    return {
        "forecast_window_s": GuidanceSettings().window_s,
        "wait": _spread(waits),
        "forecast": _spread(loop_forecast_s),
        "radio_one_way_s": one_way,
        "reaction_p50_s": statistics.median(reactions) if reactions else None,
        "reaction_p95_s": float(np.percentile(reactions, 95)) if reactions else None,
    }


def _plans(mission: Mission, replans: int, seed: int, progress) -> tuple[dict, list]:
    """The cold plan's outcome and the replans' outcomes, from the station's worker process."""
    from groundstation.loop_forecast import LoopJob, run_loop_job
    from groundstation.mission.guidance import GuidanceSettings
    from groundstation.model.dynamics import HookedQuadrotor
    from groundstation.scenario import Scenario
    from groundstation.twin.predictor import measure
    from groundstation.worker import run_job, run_tail_job, start_worker, stop_worker

    rng = np.random.default_rng(seed)
    progress("starting the planning worker (builds and loads the planner)")
    executor, built = start_worker(mission)
    try:
        built.result()
        scenario = Scenario.from_mission(mission)
        scenario.drive(SETTLE_S)
        hook = scenario.drone_start_hook_state(HookedQuadrotor())
        now = time.monotonic()
        truth = measure(scenario.world, scenario.controller)
        cold = executor.submit(run_job, _job(1, now + COLD_LEAD_S, now, truth, hook)).result()
        loop_forecast_s = []
        progress(f"cold plan: {cold.reason} {_timings(cold)}")
        if not cold.success:
            return {"cold": cold}, []
        step = float(cold.times[1] - cold.times[0])
        last_point = max(1.0, (cold.grasp_time_s or cold.duration_s) - 1.0)
        points = np.round(np.linspace(1.0, last_point, replans) / step) * step
        previous, clock = cold, now
        outcomes, tail_times = [], []
        for index, point in enumerate(points):
            start = cold.start_time + float(point)
            measured = start - REPLAN_LEAD_S
            scenario.drive(measured - clock)
            clock = measured
            truth = measure(scenario.world, scenario.controller)
            shift = round((start - previous.start_time) / step)
            state = np.array(previous.states[shift, :16])
            state[0:3] += _offset(rng, DRONE_OFFSET_M)
            state[3:6] += _offset(rng, DRONE_OFFSET_MPS)
            job = _job(
                index + 2, start, measured, truth, state, previous.plan_id,
                iterations=SOON_REPLAN_ITERATIONS,
            )  # fmt: skip
            outcome = executor.submit(run_job, job).result()
            loop_job = LoopJob(
                plan_id=job.plan_id, measured_at=measured, car=job.car, trailer=job.trailer,
                payload=job.payload, dolly=job.dolly, revealed_parts=(), steer=None,
                until=measured + GuidanceSettings().window_s,
            )  # fmt: skip
            asked = time.perf_counter()
            executor.submit(run_loop_job, loop_job).result()
            loop_forecast_s.append(time.perf_counter() - asked)
            tail = None
            if outcome.success and outcome.tail_pending:  # as the station does, off the path
                tail = executor.submit(run_tail_job, outcome.plan_id).result()
                tail_times.append(tail.timings)
            verdict = "ok" if outcome.success else "failed: " + outcome.reason
            borrowed = "borrowed gains, " if outcome.tail_pending else ""
            progress(
                f"replan {index + 1}/{replans} at {point:.2f} s into plan 1: {verdict} "
                f"{_timings(outcome)}; head {len(outcome.bundle)} B ({borrowed}"
                f"{outcome.tail_offset_s or outcome.duration_s:.2f} s)"
                + ("" if tail is None else f"; tail {_timings(tail)}")
            )
            outcomes.append(outcome)
            if outcome.success:
                previous = outcome
        return {"cold": cold, "loop_forecast_s": loop_forecast_s, "tails": tail_times}, outcomes
    finally:
        stop_worker(executor)


def _timings(outcome) -> str:
    return ", ".join(f"{name} {value:.3f}" for name, value in outcome.timings.items())


def bench_replan(
    mission: Mission | None = None,
    replans: int = 12,
    seed: int = 1,
    progress: Callable[[str], None] = print,
) -> dict:
    """The figures of the module docstring for ``mission`` (default: rough terrain)."""
    mission = mission or default_mission()
    first, outcomes = _plans(mission, replans, seed, progress)
    cold = first["cold"]
    done = [o for o in outcomes if o.success]
    results: dict = {
        "mission": mission.name,
        "horizon_s": mission.grasp.duration_s,
        "replans": len(outcomes),
        "replans_failed": len(outcomes) - len(done),
        "failures": [o.reason for o in outcomes if not o.success],
        "replan_lead_s": REPLAN_LEAD_S,
        "cold": {**cold.timings, "success": cold.success},
    }
    if not done:
        return results | {"reaction_p50_s": None, "reaction_p95_s": None, "stages": {}}
    progress(f"uploading {len(done)} bundles through the fake Crazyflie's radio")
    with tempfile.TemporaryDirectory() as cache:
        arguments = ["--radio-loss", "0", "--radio-seed", str(seed), "--radio-clean-connect"]
        with fake_process("sim_bridge.fake_crazyflie", *arguments) as uri:
            reports, one_way = asyncio.run(_upload_all(uri, [o.bundle for o in done], Path(cache)))
    per_stage = {name: [o.timings[name] for o in done] for name in STAGES[:-1]}
    per_stage["upload"] = [r.duration for r in reports]
    reactions = [sum(values) for values in zip(*per_stage.values(), strict=True)]
    results |= {
        "stages": {name: _spread(values) for name, values in per_stage.items()},
        "reaction_p50_s": statistics.median(reactions),
        "reaction_p95_s": float(np.percentile(reactions, 95)),
        "reaction_s": _spread(reactions),
        "reaction_per_replan_s": reactions,
        "bundle_bytes": _spread([float(len(o.bundle)) for o in done]),
        "upload_packets": _spread([float(r.packets) for r in reports]),
        "tail_stages": {
            name: _spread([t[name] for t in first["tails"] if name in t])
            for name in ("tail_lqr", "tail_encode")
        },
        "reference": _lqr_reference(mission, done, progress),
        "shift": _shift_path(first["loop_forecast_s"], one_way, seed),
    }
    return results
