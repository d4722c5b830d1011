"""Tests of the digital twin's payload forecast (twin.predictor, paper Sec. III-A).

The truth is the world at 1 ms with the UGV's controller in the loop; the twin is started
from the truth's state as a perfect motion capture gives it and runs at its own step. The
forecast is compared with what the truth then does. Figures are printed (``pytest -s``).
"""

import time
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from groundstation.errors import ConfigError, ShapeError
from groundstation.twin.path import paperclip
from groundstation.twin.predictor import (
    BodyMeasurement,
    InitialStateNoise,
    PayloadPredictor,
    PredictionModel,
    PredictorConfig,
    benchmark_twin,
    measure,
)
from groundstation.twin.terrain import Terrain
from groundstation.twin.ugv_controller import UgvController
from groundstation.twin.world import LOAD, UGV, TerrainRevealer, World, WorldConfig

HORIZON = 10.0
"""Forecast length compared with the truth [s]."""


def _truth(speed: float, terrain: Terrain | None, settle: float):
    """The truth world after ``settle`` seconds of driving, and a function that runs it on."""
    path = paperclip()
    world = World(WorldConfig(car_position=(0.8, 0.0), car_yaw=np.pi / 2), terrain)
    controller = UgvController(path, speed)
    revealer = TerrainRevealer(interval=0.0) if terrain is not None else None

    def run(duration: float, record: list | None = None) -> None:
        for _ in range(round(duration / controller.period)):
            if revealer is not None:
                revealer(world)
            cmd = controller.update(world.car_state())
            world.set_ugv_command(cmd.steer, cmd.duty)
            world.step(round(controller.period / world.model.opt.timestep))
            if record is not None:
                record.append(world.data.site(LOAD + "ring_centre").xpos.copy())

    run(settle)
    return path, world, controller, run


def _future(world, run) -> np.ndarray:
    """Ring centre of the truth on the 0.05 s grid for HORIZON seconds [m]."""
    record = [world.data.site(LOAD + "ring_centre").xpos.copy()]
    run(HORIZON, record)
    return np.array(record)[::2]


@pytest.mark.parametrize(
    "timestep, model",
    [
        (0.001, PredictionModel.full()),
        (0.005, PredictionModel.full()),
        (0.025 / 3, PredictionModel()),  # the default: the lighter model at 25/3 ms
        (0.025 / 3, PredictionModel(payload="fixed")),
    ],
)
def test_forecast_from_the_true_state_on_flat_ground(timestep, model):
    """Flat ground, 0.8 m/s: the twin predicts the ring centre 10 s ahead within 2 cm, with
    the world's model and with the lighter ones (measured: 0.3 cm and 0.7–0.9 cm)."""
    path, world, controller, run = _truth(0.8, None, settle=3.0)
    twin = PayloadPredictor(path, 0.8, PredictorConfig(timestep=timestep, model=model))
    start = time.perf_counter()
    forecast = twin.predict(measure(world, controller), HORIZON)
    wall = time.perf_counter() - start
    truth = _future(world, run)
    error = np.linalg.norm(forecast.position - truth, axis=1)
    speed = np.linalg.norm(forecast.velocity, axis=1)
    print(
        f"\ntwin at {1000 * timestep:.2f} ms, {model}: {HORIZON / wall:.0f}x real time, max error "
        f"{100 * error.max():.2f} cm, at 10 s {100 * error[-1]:.2f} cm"
    )
    assert forecast.times[-1] == pytest.approx(HORIZON)
    assert forecast.step == pytest.approx(0.05)
    assert error.max() < 0.02
    assert np.median(speed) == pytest.approx(0.8, rel=0.05)
    assert np.all(np.abs(np.diff(forecast.yaw)) < 0.2)  # unwrapped, continuous


def test_forecast_error_table_with_noise_and_rough_terrain():
    """Measured, not bounded tightly: errors of the 10 s forecast with noisy initial states
    (5 mm, 0.01 rad, 0.02 m/s, 0.05 rad/s on every body, seeded) on flat and rough ground."""
    rows = []
    for label, terrain in (("flat", None), ("rough", Terrain(seed=2))):
        path, world, controller, run = _truth(0.5, terrain, settle=6.0)
        if terrain is not None:
            assert len(terrain.revealed) == terrain.n_parts  # the twin knows all of it
        measurement = measure(world, controller)
        twin = PayloadPredictor(path, 0.5, terrain=terrain)
        forecasts = [twin.predict(measurement, HORIZON)]
        rng = np.random.default_rng(11)
        for _ in range(2):
            forecasts.append(twin.predict(measurement, HORIZON, InitialStateNoise(), rng))
        truth = _future(world, run)
        for k, forecast in enumerate(forecasts):
            error = np.linalg.norm(forecast.position - truth, axis=1)
            rows.append((label, "exact" if k == 0 else f"noise {k}", error.max(), error[-1]))
    print("\nterrain  start     max error [cm]  error at 10 s [cm]")
    for label, start, worst, last in rows:
        print(f"{label:8s} {start:9s} {100 * worst:14.2f} {100 * last:19.2f}")
    for label, start, worst, _ in rows:
        assert np.isfinite(worst)
        if label == "flat":
            assert worst < 0.05, (label, start)


@pytest.mark.parametrize(
    "terrain, horizon, tolerance",
    [(None, HORIZON, 1e-9), (Terrain(seed=2), 3.0, 1e-4)],
    ids=["flat", "rough"],
)
def test_lean_bookkeeping_changes_nothing_but_rounding(terrain, horizon, tolerance):
    """Single-geom bodies and the lean solver are the same physics as the world's
    bookkeeping: on the plane the forecasts agree to 1e-9 m for 10 s; on rough ground the
    rounding differences grow with the bouncing (1e-9 m in 1 s, 1e-5 m in 5 s, up to
    centimetres after 15 s: the forecast there is chaotic), so they agree within 0.1 mm for
    3 s."""
    path, world, controller, _ = _truth(0.5, terrain, settle=2.0)
    measurement = measure(world, controller)
    world_bookkeeping = PredictionModel(single_geom_bodies=False, lean_solver=False)
    twins = [
        PayloadPredictor(path, 0.5, PredictorConfig(model=model), terrain)
        for model in (PredictionModel(), world_bookkeeping)
    ]
    lean, plain = (twin.predict(measurement, horizon) for twin in twins)
    np.testing.assert_allclose(lean.position, plain.position, rtol=0, atol=tolerance)
    np.testing.assert_allclose(lean.yaw, plain.yaw, rtol=0, atol=50 * tolerance)
    sparse = mujoco.mjtJacobian.mjJAC_SPARSE if terrain else mujoco.mjtJacobian.mjJAC_DENSE
    assert twins[0].world.model.opt.jacobian == sparse  # sparse on the height field only
    assert twins[1].world.model.opt.jacobian == mujoco.mjtJacobian.mjJAC_AUTO


def test_lean_twin_has_one_collision_geom_per_body():
    """The twin leaves out the loop's geoms (only the hook touches them) and puts the ground
    plane on a body of its own; the world's own model keeps both as the world has them."""
    lean = PayloadPredictor(paperclip(), 0.5).world.model
    collides = (lean.geom_contype | lean.geom_conaffinity) != 0
    bodies = lean.geom_bodyid[collides]
    assert len(set(bodies.tolist())) == len(bodies)  # one collision geom per body
    assert lean.body(int(lean.geom_bodyid[lean.geom("ground").id])).name == "ground"
    assert lean.site(LOAD + "ring_centre").id >= 0
    assert lean.body(LOAD + "body").mass[0] == pytest.approx(
        World().model.body(LOAD + "body").mass[0]
    )
    full = PayloadPredictor(
        paperclip(), 0.5, PredictorConfig(timestep=0.005, model=PredictionModel.full())
    ).world.model
    ring = mujoco.mj_name2id(full, mujoco.mjtObj.mjOBJ_GEOM, LOAD + "ring_0")
    assert ring >= 0 and int(full.geom_bodyid[full.geom("ground").id]) == 0
    assert lean.body(UGV + "trailer").mass[0] == full.body(UGV + "trailer").mass[0]


def test_bad_predictor_inputs():
    path = paperclip()
    with pytest.raises(ConfigError):
        PredictorConfig(timestep=0.02)
    with pytest.raises(ConfigError):
        PayloadPredictor(path, 0.5, PredictorConfig(timestep=0.01))  # 25 ms is not 2.5 steps
    with pytest.raises(ConfigError):
        PredictionModel(tyres="box")
    with pytest.raises(ConfigError):
        PredictionModel(payload="welded")
    with pytest.raises(ConfigError):
        PayloadPredictor(path, 0.5, PredictorConfig(grid_step=0.03))  # not a whole control step
    twin = PayloadPredictor(path, 0.5)
    world = World()
    m = measure(world)
    with pytest.raises(ConfigError):
        twin.predict(m, 0.0)
    with pytest.raises(ConfigError):
        twin.predict(m, 1.0, noise=InitialStateNoise())
    with pytest.raises(ShapeError):
        BodyMeasurement(np.zeros(2), np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3))


def test_benchmark_reports_a_real_time_factor():
    """The bench figure exists and is computed from a real forecast (no timing assertion)."""
    bench = benchmark_twin(horizon=2.0)
    print(f"\ntwin benchmark: {bench.real_time_factor:.0f}x real time at {bench.timestep} s")
    assert bench.horizon == 2.0 and bench.wall_time > 0
    assert bench.real_time_factor == pytest.approx(bench.horizon / bench.wall_time)


def test_a_payload_that_slips_off_in_the_twin_is_held_on_the_trailer():
    """Measured half off the plate's side, the twin's free payload falls at once; the forecast
    holds it where it stood instead, riding with the trailer's seat (its offset there kept)."""
    path, world, controller, _ = _truth(0.8, None, settle=3.0)
    m = measure(world, controller)
    seat = world.data.site(UGV + "payload_seat")
    side = seat.xmat.reshape(3, 3)[:, 1]  # the plate's lateral axis
    off = replace(m.payload, position=m.payload.position + 0.2 * side)  # plate half width 0.15
    twin = PayloadPredictor(path, 0.8)
    forecast = twin.predict(replace(m, payload=off), 3.0)
    assert forecast.held_from == pytest.approx(0.0, abs=0.05)
    stays = twin.predict(m, 3.0)
    assert stays.held_from is None
    # held: the ring keeps its height over the ground while the trailer runs on, 20 cm aside
    height = forecast.position[:, 2]
    assert np.ptp(height) < 0.02
    gap = np.linalg.norm(forecast.position[:, :2] - stays.position[:, :2], axis=1)
    assert np.all(np.abs(gap - 0.2) < 0.03)


def test_holding_on_the_trailer_keeps_the_offset_from_the_last_standing_sample():
    from groundstation.twin.predictor import hold_on_trailer

    k = np.arange(100)
    yaw_trailer = 0.01 * k  # turning
    frame = np.zeros((100, 3, 3))
    frame[:, 0, 0], frame[:, 0, 1] = np.cos(yaw_trailer), -np.sin(yaw_trailer)
    frame[:, 1, 0], frame[:, 1, 1] = np.sin(yaw_trailer), np.cos(yaw_trailer)
    frame[:, 2, 2] = 1.0
    seat = np.column_stack([0.01 * k, np.zeros(100), np.full(100, 0.3)])
    offset = np.array([0.05, 0.02, 0.15])
    ring = seat + np.einsum("kij,j->ki", frame, offset)
    ring[60:, 2] -= 0.004 * (k[60:] - 59) ** 2  # sinks from sample 60 on
    yaw = yaw_trailer + 0.3
    sunk = ring.copy()
    held = hold_on_trailer(sunk, yaw.copy(), seat, frame, offset[2])
    assert held == 60  # the last sample within 1 cm of the start height (sunk 0.4, 1.6, ... cm)
    expected = seat + np.einsum("kij,j->ki", frame, offset)
    np.testing.assert_allclose(sunk[:held], ring[:held])
    np.testing.assert_allclose(sunk[held:, :2], expected[held:, :2], atol=1e-12)
    flat = ring[:60].copy()
    assert hold_on_trailer(flat, yaw[:60].copy(), seat[:60], frame[:60], offset[2]) is None
    np.testing.assert_array_equal(flat, ring[:60])
    fallen = sunk.copy()  # measured off the plate already: forecast as the twin has it
    fallen[:, 2] = ring[:, 2] - 0.1
    assert hold_on_trailer(fallen.copy(), yaw.copy(), seat, frame, offset[2]) is None
