"""The twin as the station uses it, on the paper's rough terrain (Sec. III-A, VI-B).

The truth is the world of the sim bridge: a 2 ms step, the UGV controller run on its own
25 ms schedule, terrain parts revealed 1.4 s apart while it drives. The station's view of it
is the motion capture at 240 Hz through the station's own trackers (α-β filtered velocities,
no dolly body: the dolly is estimated from car and trailer, steering and the controller's
reference unknown), and a twin whose terrain knows only the parts revealed so far. Each
forecast is compared with what the truth then does, for as long as the car stays on ground
the twin knew. Figures are printed (``pytest -s``).
"""

from dataclasses import dataclass, replace

import mujoco
import numpy as np
import pytest

from groundstation.config.mission_file import load_mission, shipped_missions
from groundstation.errors import ConfigError
from groundstation.estimate.tracks import (
    BodyTrack,
    TrackingFilter,
    dolly_from_drawbar,
    track_body,
    ugv_measurement,
)
from groundstation.mission.options import UGV_TRACKING
from groundstation.mission.ugv_shadow import UgvShadow
from groundstation.scenario import mission_path, mission_terrain
from groundstation.twin.path import paperclip
from groundstation.twin.predictor import (
    SHORT_HORIZON_TWIN,
    PayloadPredictor,
    PredictorConfig,
    measure,
)
from groundstation.twin.terrain import Terrain
from groundstation.twin.ugv_controller import UgvController, drive
from groundstation.twin.world import LOAD, UGV, TerrainRevealer, World, WorldConfig

MOCAP_RATE = 240.0
"""Motion-capture frames per second [Hz] (the fake NatNet server's default)."""
TRACKED = {"ugv": UGV + "chassis", "trailer": UGV + "trailer", "payload": LOAD + "body"}
"""Mocap rigid bodies of the UGV (as the sim bridge streams them; no dolly)."""


@dataclass
class Snapshot:
    time: float
    station: object  # UgvMeasurement from the station's trackers
    truth: object  # UgvMeasurement from the world's state
    revealed: frozenset
    shadow_steer: float | None  # the station's UgvShadow


@dataclass
class Run:
    times: np.ndarray
    ring: np.ndarray
    under: list
    reveals: list
    snapshots: list


def _drive_like_the_sim_bridge(
    speed: float, duration: float, snapshot_times, gains: TrackingFilter | None = None
) -> Run:
    """The rough-terrain mission's world for ``duration`` seconds, with mocap tracks (the
    trackers' ``gains``, default :class:`TrackingFilter`) and the UGV's shadow."""
    gains = gains or TrackingFilter()
    mission = load_mission(shipped_missions()["rough_terrain"])
    path = mission_path(mission)
    start = path.position(0.0)
    config = WorldConfig(
        car_position=(float(start[0]), float(start[1])),
        car_yaw=float(path.heading(0.0)),
        timestep=0.002,
    )
    world = World(config, mission_terrain(mission))
    controller = UgvController(path, speed, config.car)
    revealer = TerrainRevealer(interval=mission.terrain.min_reveal_interval_s, start=1.0)
    hitch = world.model.body(UGV + "drawbar").pos.copy()
    shadow = UgvShadow(path, speed)
    tracks: dict = {}
    times, ring, under, snapshots = [], [], [], []
    pending = sorted(snapshot_times)
    next_ugv = next_frame = 0.0
    while world.time < duration:
        if world.time + 1e-9 >= next_ugv:
            command = controller.update(world.car_state())
            world.set_ugv_command(command.steer, command.duty)
            next_ugv += controller.period
        world.step()
        revealer(world)
        if world.time + 1e-9 >= next_frame:
            next_frame += 1.0 / MOCAP_RATE
            for name, body in TRACKED.items():
                position, (w, x, y, z) = world.body_pose(body)
                tracks[name] = track_body(
                    tracks.get(name), position, np.array([x, y, z, w]), world.time, gains
                )
            shadow.update(tracks["ugv"])
        times.append(world.time)
        ring.append(world.data.site(LOAD + "ring_centre").xpos.copy())
        under.append(world.parts_under_wheels())
        if pending and world.time >= pending[0] - 1e-9:
            pending.pop(0)
            dolly = dolly_from_drawbar(tracks["ugv"], tracks["trailer"], hitch)
            station = ugv_measurement(tracks["ugv"], dolly, tracks["trailer"], tracks["payload"])
            snapshots.append(
                Snapshot(
                    world.time,
                    station,
                    measure(world, controller),
                    world.terrain.revealed,
                    shadow.steer,
                )
            )
    return Run(np.array(times), np.array(ring), under, list(revealer.log), snapshots)


def _known_for(run: Run, snapshot: Snapshot, horizon: float) -> float:
    """How long after the snapshot the truth's wheels stay off parts the twin did not know."""
    for k in np.nonzero(run.times > snapshot.time)[0]:
        if run.times[k] > snapshot.time + horizon:
            break
        new = {part for t, part in run.reveals if t <= run.times[k]} - snapshot.revealed
        if run.under[k] & new:
            return float(run.times[k] - snapshot.time)
    return horizon


@pytest.mark.slow
def test_station_forecast_on_rough_terrain_revealed_over_time():
    """The rough-terrain mission at 0.5 m/s: from the station's mocap estimate and the terrain
    known at the time, the twin forecasts the ring centre within 8 cm for 5 s and 10 cm for
    10 s wherever the ground ahead was known, 5 cm in the median (measured with the default
    twin: 0.9–5.4 cm and 0.9–7.5 cm, median 4.8 cm; with the world's own model at 5 ms:
    0.9–2.4 cm and 0.9–3.7 cm, median 1.4 cm; the twin's lean collision and solver
    bookkeeping changed none of these by 0.01 cm). Before the
    dolly was restored from car and trailer, the station's forecast was off by 7 cm to 3 m
    once the terrain was rough: the estimated dolly, tilted by the drawbar's pitch, tilted
    the restored trailer into the ground."""
    mission = load_mission(shipped_missions()["rough_terrain"])
    speed = mission.ugv.speed_m_s
    snapshot_times = [3.5, 6.5, 9.5, 12.5, 15.5, 18.5]
    run = _drive_like_the_sim_bridge(speed, 29.0, snapshot_times)
    assert len(run.reveals) == 6 and len(run.snapshots) == len(snapshot_times)
    terrain = mission_terrain(mission)  # the twin's own copy, as the station's worker has
    twin = PayloadPredictor(mission_path(mission), speed, PredictorConfig(), terrain)
    rows = []
    for snapshot in run.snapshots:
        for part in snapshot.revealed:
            terrain.reveal(part)
        known = _known_for(run, snapshot, 10.0)
        for label, measurement in (("station", snapshot.station), ("truth", snapshot.truth)):
            forecast = twin.predict(measurement, 10.0)
            t = snapshot.time + forecast.times
            truth = np.column_stack([np.interp(t, run.times, c) for c in run.ring.T])
            error = np.linalg.norm(forecast.position - truth, axis=1)
            inside = forecast.times <= known + 1e-9
            first = error[inside & (forecast.times <= 5.0)].max()
            rows.append(
                (snapshot.time, len(snapshot.revealed), label, known, first, error[inside].max())
            )
    print("\n  t [s]  parts  start    known [s]  max error 5 s [cm]  max error 10 s [cm]")
    for t, parts, label, known, first, whole in rows:
        figures = f"{known:9.2f}  {100 * first:18.2f}  {100 * whole:19.2f}"
        print(f"{t:7.2f}  {parts:5d}  {label:7s}  {figures}")
    for t, _, label, known, first, whole in rows:
        assert first < 0.08, (t, label)
        if known >= 5.0:
            assert whole < 0.10, (t, label)
    station = [whole for _, _, label, _, _, whole in rows if label == "station"]
    assert np.median(station) < 0.05
    assert sum(known >= 9.99 for _, _, _, known, _, _ in rows) >= 6  # most see 10 s of ground


def test_loop_forecast_one_second_ahead_from_the_station():
    """The loop forecasts of terminal guidance, as the station makes them: the world's own
    model (SHORT_HORIZON_TWIN) from the UGV's faster trackers (UGV_TRACKING) and its
    shadow's steering, one second ahead on the rough-terrain mission once every part is
    revealed. Closer to the world than the plan's lighter twin from the drone's trackers with
    the steering read off the yaw rate, and the worst within 2 cm (measured at 0.5 m/s over
    16 starts: median 0.36 cm, 90th percentile 0.51 cm, worst 0.7 cm; the plan's twin 0.48,
    1.60 and 4.4 cm)."""
    mission = load_mission(shipped_missions()["rough_terrain"])
    speed, times = mission.ugv.speed_m_s, [10.0 + 0.75 * k for k in range(16)]
    terrain = mission_terrain(mission)
    for part in range(terrain.n_parts):
        terrain.reveal(part)
    rows = {}
    for label, gains, config, steer in (
        ("plan twin, drone trackers", TrackingFilter(), PredictorConfig(), False),
        ("loop twin, UGV trackers, shadow", UGV_TRACKING, SHORT_HORIZON_TWIN, True),
    ):
        run = _drive_like_the_sim_bridge(speed, times[-1] + 1.2, times, gains)
        twin = PayloadPredictor(mission_path(mission), speed, config, terrain)
        errors = []
        assert all(len(snapshot.revealed) == terrain.n_parts for snapshot in run.snapshots)
        for snapshot in run.snapshots:
            measurement = snapshot.station
            if steer:
                measurement = replace(measurement, steer=snapshot.shadow_steer)
            forecast = twin.predict(measurement, 1.0)
            t = snapshot.time + forecast.times[-1]
            truth = np.array([np.interp(t, run.times, c) for c in run.ring.T])
            errors.append(float(np.linalg.norm(forecast.position[-1] - truth)))
        rows[label] = np.array(errors)
    for label, errors in rows.items():
        print(f"\n{label}: 1 s ahead median {100 * np.median(errors):.2f} cm, "
              f"90th percentile {100 * np.percentile(errors, 90):.2f} cm")  # fmt: skip
    plan, loop = rows.values()
    assert np.median(loop) < np.median(plan)
    assert np.percentile(loop, 90) < np.percentile(plan, 90)
    assert loop.max() < 0.02


def test_trailer_restored_from_car_and_trailer_alone():
    """On rough terrain the dolly estimated from the drawbar (x along the bar) is tilted by the
    bar's pitch; the twin ignores it and restores dolly and rear frame from the joints'
    geometry, so the restored trailer is the measured one and its wheels are on the ground."""
    terrain = Terrain(seed=0)
    world = World(WorldConfig(car_position=(0.8, 0.0), car_yaw=np.pi / 2, timestep=0.0025), terrain)
    for part in range(terrain.n_parts):
        world.reveal(part)
    controller = UgvController(paperclip(), 0.5)
    twin = PayloadPredictor(paperclip(), 0.5, terrain=terrain)
    hitch = world.model.body(UGV + "drawbar").pos.copy()
    worst = 0.0
    for _ in range(12):
        drive(world, controller, 0.5)
        truth = measure(world, controller)
        tracks = [_track(getattr(truth, name)) for name in ("car", "trailer", "payload")]
        dolly = dolly_from_drawbar(tracks[0], tracks[1], hitch)
        station = ugv_measurement(tracks[0], dolly, tracks[1], tracks[2])
        worst = max(worst, _angle(station.dolly.quaternion, truth.dolly.quaternion))
        twin._restore(station)
        restored = twin.world.data.body(UGV + "trailer")
        assert _angle(restored.xquat, truth.trailer.quaternion) < 1e-6
        np.testing.assert_allclose(restored.xpos, truth.trailer.position, atol=2e-3)
        dolly_body = twin.world.data.body(UGV + "dolly")
        assert _angle(dolly_body.xquat, truth.dolly.quaternion) < 1e-3
        np.testing.assert_allclose(
            twin.world.data.joint(UGV + "turntable").qvel,
            world.data.joint(UGV + "turntable").qvel,
            atol=1e-6,
        )
        assert twin.world.terrain_penetration() < 0.005
    assert worst > np.radians(2)  # the estimated dolly really was tilted


def _track(b):
    """A track holding a measured body as it is (the station's filters left out)."""
    w, x, y, z = b.quaternion
    return BodyTrack(0.0, b.position, b.velocity, np.array([x, y, z, w]), b.angular_velocity)


def _angle(q1, q2) -> float:
    """Rotation angle between two (w, x, y, z) quaternions [rad]."""
    dot = abs(float(np.dot(q1, q2) / np.linalg.norm(q1) / np.linalg.norm(q2)))
    return 2 * np.arccos(min(1.0, dot))


def test_revealing_ground_under_a_standing_car_lifts_it_clear():
    """A part revealed under the wheels would leave them inside the height field (the car then
    crawled 5 cm in 5 s); the world lifts the vehicle out, and it drives on at speed."""
    terrain = Terrain(seed=0)
    world = World(WorldConfig(car_position=(0.8, 0.0), car_yaw=np.pi / 2), terrain)
    world.step(400)
    under = world.parts_under_wheels()
    assert under
    load_on_trailer = _payload_in_trailer(world)
    start = world.car_state().position.copy()
    lifts = [world.reveal(part) for part in sorted(under)]
    assert max(lifts) > 0.01
    assert world.terrain_penetration() <= 0.003
    np.testing.assert_allclose(_payload_in_trailer(world), load_on_trailer, atol=1e-9)
    world.step(500)  # it drops onto the new ground; the payload stays where it stood
    assert np.linalg.norm(_payload_in_trailer(world) - load_on_trailer) < 0.01
    log = drive(world, UgvController(paperclip(), 0.5), 5.0)
    assert np.linalg.norm(world.car_state().position - start) > 1.5
    assert np.median(log.speed[-40:]) == pytest.approx(0.5, abs=0.05)
    assert world.payload_tilt_on_plate() < np.radians(2)  # still standing on the trailer


def _payload_in_trailer(world: World) -> np.ndarray:
    trailer = world.data.body(UGV + "trailer")
    mujoco.mj_forward(world.model, world.data)
    return trailer.xmat.reshape(3, 3).T @ (world.data.body(LOAD + "body").xpos - trailer.xpos)


def test_revealing_ground_away_from_the_wheels_lifts_nothing():
    terrain = Terrain(seed=0)
    world = World(WorldConfig(car_position=(0.8, 0.0), car_yaw=np.pi / 2), terrain)
    world.step(200)
    free = sorted(set(range(terrain.n_parts)) - world.parts_under_wheels())
    assert free
    before = world.data.qpos.copy()
    assert world.reveal(free[0]) == 0.0
    np.testing.assert_array_equal(world.data.qpos, before)


def test_lift_that_cannot_clear_is_an_error():
    world = World(WorldConfig(car_position=(0.8, 0.0), car_yaw=np.pi / 2))
    world.data.qpos[world.model.joint(UGV + "free").qposadr[0] + 2] = -0.2  # sunk below ground
    with pytest.raises(ConfigError):
        world.lift_clear(rounds=1)


def test_unknown_steering_is_estimated_from_the_yaw_rate():
    """A mocap gives no steering angle: the twin takes the kinematic bicycle's from the car's
    yaw rate and speed, which in the paperclip's curve is the controller's within 0.05 rad."""
    world = World(WorldConfig(car_position=(0.8, 0.0), car_yaw=np.pi / 2, timestep=0.0025))
    controller = UgvController(paperclip(), 0.8)
    drive(world, controller, 2.0)  # into the first semicircle
    measured = measure(world, controller)
    twin = PayloadPredictor(paperclip(), 0.8)
    assert controller.steer > 0.3
    assert twin._steer(replace(measured, steer=None)) == pytest.approx(controller.steer, abs=0.05)
    assert twin._steer(measured) == controller.steer
