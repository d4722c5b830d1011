"""The digital twin's payload forecast (paper Sec. III-A, lab §8).

From a measured state of car, dolly, trailer and payload (poses and velocities, as a motion
capture system gives them: :mod:`.measurement`), the known path and the terrain known so far,
the twin runs its own copy of the world with the UGV's controller in the loop, at the
controller's own 40 Hz, and returns a :class:`~groundstation.plan.forecast.PayloadForecast` of
the loop's ring centre (the point the hook must hit, lab §3.3) on the planner's time grid.

The twin's model is the world's made lighter (:class:`~.prediction_model.PredictionModel`:
sphere tyres, a plane while the known ground is all flat, lean collision and solver
bookkeeping), stepped at 25/3 ms. The measured state is written into it as
:func:`~.measurement.restore_state` says. A payload that slips off the trailer in the twin
is held on it where it last stood (:func:`hold_on_trailer`).

The measurement, its noise and the prediction model are part of the twin's public face and
are imported from here by the station.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from time import perf_counter, process_time

import mujoco
import numpy as np

from groundstation.errors import ConfigError
from groundstation.geometry import yaw_angles
from groundstation.plan.forecast import PayloadForecast
from groundstation.twin.measurement import (
    BodyMeasurement,
    InitialStateNoise,
    UgvMeasurement,
    measure,
    restore_state,
    steer_in_effect,
)
from groundstation.twin.path import ClosedPath, paperclip
from groundstation.twin.prediction_model import PredictionModel
from groundstation.twin.terrain import Terrain
from groundstation.twin.ugv_controller import UgvController
from groundstation.twin.world import LOAD, UGV, World, WorldConfig

__all__ = [
    "SHORT_HORIZON_TWIN",
    "BodyMeasurement",
    "InitialStateNoise",
    "PayloadPredictor",
    "PredictionModel",
    "PredictorConfig",
    "TwinBenchmark",
    "UgvMeasurement",
    "benchmark_twin",
    "forecast_errors",
    "measure",
]


@dataclass(frozen=True)
class PredictorConfig:
    """How the twin simulates.

    Attributes
    ----------
    timestep : float
        Physics step of the twin [s] (the authors' predictor: 5 ms, lab §8; ours 25/3 ms,
        three steps per 25 ms control period: with the default :class:`PredictionModel` it
        forecasts the world at 1 ms 10 s ahead within 1 cm on flat ground and within 2–5 cm
        (median over starts) on rough terrain at 0.5 m/s, against 0.4 cm and 1–3.5 cm for the
        world's own model at 5 ms, four times faster on flat ground and 2.5 times on rough;
        ``groundstation bench twin`` prints the table. At 12.5 ms, two steps per period, it
        is 1.5 times faster again but the errors double on flat ground and reach 40 cm on
        rough ground at 1 m/s: the payload's contact on the plate, whose time constant
        MuJoCo keeps at two steps or more, is too soft then). On rough ground the forecast
        is chaotic: moving the start by 10 µm moves the median error by ±0.3 cm, and
        rounding differences of 1e-9 m grow to centimetres in 15 s.
    grid_step : float
        Spacing of the forecast [s] (the planner's h = 0.05 s).
    smoothing_passes : int
        Passes of a [0.3, 0.4, 0.3] kernel over the velocity (lab §8 uses ten).
    world : WorldConfig
        Parameters of the twin's world (the drone and probe are left out).
    model : PredictionModel
        How the twin's model is lighter than the world's.
    """

    timestep: float = 0.025 / 3
    grid_step: float = 0.05
    smoothing_passes: int = 10
    world: WorldConfig = field(default_factory=WorldConfig)
    model: PredictionModel = field(default_factory=PredictionModel)

    def __post_init__(self) -> None:
        if not 0 < self.timestep <= 0.0125:
            raise ConfigError(
                f"PredictorConfig.timestep must be in (0, 0.0125] s, got {self.timestep!r}"
            )
        if not self.grid_step > 0 or self.smoothing_passes < 0:
            raise ConfigError("PredictorConfig: grid_step > 0 and smoothing_passes >= 0")


SHORT_HORIZON_TWIN = PredictorConfig(timestep=0.0025, model=PredictionModel.full())
"""The twin of short forecasts (the loop's, for terminal guidance: one or two seconds): the
world's own model at 2.5 ms. One second ahead from a true state it is within 0.2–0.5 cm
(median over starts on rough terrain at 0.6 and 0.85 m/s) where the plan's lighter twin at
25/3 ms is 1.3–1.8 cm off; a second of forecast costs about 26 ms of processor time against
12 ms (``groundstation bench twin`` prints both)."""


class PayloadPredictor:
    """The digital twin: forecasts the payload from a measured UGV state.

    Parameters
    ----------
    path : ClosedPath
        The UGV's reference path.
    speed : float
        Its reference speed [m/s].
    config : PredictorConfig
    terrain : Terrain or None
        The scenario's terrain (only its revealed parts are ever used); ``None`` is flat.
    """

    def __init__(
        self,
        path: ClosedPath,
        speed: float,
        config: PredictorConfig | None = None,
        terrain: Terrain | None = None,
    ) -> None:
        self.path = path
        self.speed = float(speed)
        self.config = config or PredictorConfig()
        wc = replace(
            self.config.world, drone_position=None, hook_probe=False, timestep=self.config.timestep
        )
        self.terrain = terrain or Terrain(seed=None)
        self.world = World(wc, self.terrain, self.config.model.edit(wc))
        model = self.world.model
        self._terrain_geom = model.geom("terrain").id
        self._ground_geom = model.geom("ground").id
        self._terrain_collision = (
            int(model.geom_contype[self._terrain_geom]),
            int(model.geom_conaffinity[self._terrain_geom]),
        )
        self._ground_z = float(model.geom_pos[self._ground_geom, 2])
        self._load = model.body(LOAD + "body").id
        self._ring = model.site(LOAD + "ring_centre").id
        self._seat = model.site(UGV + "payload_seat").id
        self._fixed_payload = self.config.model.payload == "fixed"
        self._controller = UgvController(path, speed, wc.car)
        period = self._controller.period
        self._substeps = round(period / self.config.timestep)
        if abs(self._substeps * self.config.timestep - period) > 1e-9:
            raise ConfigError(f"timestep must divide the control period {period} s")
        ratio = self.config.grid_step / period
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError(f"grid_step must be a multiple of the control period {period} s")
        self._per_grid = round(ratio)

    def _restore(self, m: UgvMeasurement) -> None:
        """Write the measured state into the twin's MuJoCo data, on the ground known now."""
        model, data = self.world.model, self.world.data
        mujoco.mj_resetData(model, data)
        self.terrain.apply(model)
        self._use_ground(plane=self.config.model.flat_plane and not self.terrain.revealed)
        restore_state(self.world, m, self._steer(m), self._fixed_payload)

    def _use_ground(self, plane: bool) -> None:
        """Put the tyres on the plane at z = 0, the height field out of collision, or on the
        height field, the plane just below its zero level (the ground beyond the field); and
        store the constraint Jacobian as the model wants it on that ground."""
        model = self.world.model
        t = self._terrain_geom
        model.geom_contype[t], model.geom_conaffinity[t] = (
            (0, 0) if plane else self._terrain_collision
        )
        model.geom_pos[self._ground_geom, 2] = 0.0 if plane else self._ground_z
        model.opt.jacobian = self.config.model.jacobian(plane)

    def _steer(self, m: UgvMeasurement) -> float:
        """The steering in effect [rad] (:func:`~.measurement.steer_in_effect`)."""
        car = self.world.config.car
        return steer_in_effect(m, car.wheelbase, self._controller.gains.steer_max)

    def predict(
        self,
        measurement: UgvMeasurement,
        horizon: float,
        noise: InitialStateNoise | None = None,
        rng: np.random.Generator | None = None,
    ) -> PayloadForecast:
        """Forecast the ring centre for ``horizon`` seconds on the planner's grid.

        Parameters
        ----------
        measurement : UgvMeasurement
            The state now (forecast time 0).
        horizon : float
            Length of the forecast [s] (rounded up to whole grid steps).
        noise : InitialStateNoise, optional
            Noise added to ``measurement`` first (needs ``rng``).
        rng : numpy.random.Generator, optional

        Returns
        -------
        PayloadForecast
            Times 0, h, 2h, … [s]; ring-centre position [m] and velocity [m/s]; payload
            yaw [rad], unwrapped.
        """
        if not horizon > 0:
            raise ConfigError(f"horizon must be positive, got {horizon!r}")
        if noise is not None:
            if rng is None:
                raise ConfigError("noise needs a seeded rng (numpy.random.Generator)")
            measurement = noise.corrupt(measurement, rng)
        self._restore(measurement)
        world, controller = self.world, self._controller
        controller.reset(world.car_state(), measurement.reference_lead, self._steer(measurement))
        n_grid = int(np.ceil(horizon / self.config.grid_step - 1e-9))
        n_control = n_grid * self._per_grid
        # One sample per control period; the rows of MuJoCo's arrays are copied in place.
        data = world.data
        site_xpos, site_xmat, xquat = data.site_xpos, data.site_xmat, data.xquat
        ring, attitude = np.empty((n_control + 1, 3)), np.empty((n_control + 1, 4))
        seat, frame = np.empty((n_control + 1, 3)), np.empty((n_control + 1, 9))
        ring[0], attitude[0] = site_xpos[self._ring], xquat[self._load]
        seat[0], frame[0] = site_xpos[self._seat], site_xmat[self._seat]
        for k in range(1, n_control + 1):
            cmd = controller.update(world.car_state())
            world.set_ugv_command(cmd.steer, cmd.duty)
            world.step(self._substeps)
            ring[k], attitude[k] = site_xpos[self._ring], xquat[self._load]
            seat[k], frame[k] = site_xpos[self._seat], site_xmat[self._seat]
        yaw = np.unwrap(yaw_angles(attitude, "wxyz"))
        resting = self.world.config.payload.ring_centre_height
        held = hold_on_trailer(ring, yaw, seat, frame.reshape(-1, 3, 3), resting)
        vel = np.gradient(ring, controller.period, axis=0)
        for _ in range(self.config.smoothing_passes):
            inner = 0.3 * vel[:-2] + 0.4 * vel[1:-1] + 0.3 * vel[2:]
            vel = np.vstack([vel[:1], inner, vel[-1:]])
        k = slice(None, None, self._per_grid)
        return PayloadForecast(
            times=np.arange(n_grid + 1) * self.config.grid_step,
            position=ring[k],
            velocity=vel[k],
            yaw=yaw[k],
            held_from=None if held is None else held * controller.period,
        )


SLIPPED_OFF_M = 0.05
"""The twin's ring this far below its resting height over the trailer's seat [m]: its payload
has left the plate (a payload standing or rocking on it keeps that height within ~1 cm)."""
STILL_ON_M = 0.01
"""… and the last sample within this of it [m] is where it last stood on the plate."""


def hold_on_trailer(
    ring: np.ndarray, yaw: np.ndarray, seat: np.ndarray, frame: np.ndarray, resting: float
) -> int | None:
    """Where the twin's payload slips off the trailer, hold it on it instead; in place.

    A grasp needs the payload on the trailer, and near the plate's edge on rough ground
    whether a free payload slips off is decided by millimetres the twin does not know:
    planning a grasp of a payload lying on the ground helps no one, and if the real one
    falls the station sees it (:mod:`groundstation.mission.watch`). So from the last sample
    where the payload stood on the plate (``STILL_ON_M``, before it sank ``SLIPPED_OFF_M``)
    the ring rides with the trailer's seat frame at its offset there, and the yaw turns with
    the trailer. A payload measured off the plate already is forecast as the twin has it.

    Parameters
    ----------
    ring, yaw
        (K, 3) ring centre [m, inertial] and (K,) payload yaw [rad, unwrapped].
    seat, frame
        (K, 3) position [m] and (K, 3, 3) orientation of the trailer's ``payload_seat`` site.
    resting
        The ring centre's height over the seat with the payload standing on it [m].

    Returns
    -------
    The sample held from, or None if the payload stayed on the trailer (or was off it at
    the start).
    """
    offset = np.einsum("kji,kj->ki", frame, ring - seat)  # the ring in the seat's frame
    height = offset[:, 2]
    if height[0] < resting - SLIPPED_OFF_M / 2:
        return None
    sunk = np.flatnonzero(height < resting - SLIPPED_OFF_M)
    if not sunk.size:
        return None
    standing = np.flatnonzero(height[: sunk[0]] >= resting - STILL_ON_M)
    k = int(standing[-1]) if standing.size else 0
    ring[k:] = seat[k:] + np.einsum("kij,j->ki", frame[k:], offset[k])
    trailer_yaw = np.unwrap(np.arctan2(frame[:, 1, 0], frame[:, 0, 0]))
    yaw[k:] = trailer_yaw[k:] + (yaw[k] - trailer_yaw[k])
    return k


@dataclass(frozen=True)
class TwinBenchmark:
    """Speed of one forecast (for ``groundstation bench twin``).

    Attributes
    ----------
    horizon : float
        Forecast length [s].
    wall_time : float
        Wall-clock time of :meth:`PayloadPredictor.predict` [s].
    timestep : float
        The twin's physics step [s].
    cpu_time : float
        Processor time of the same call [s] (less disturbed by other processes on a shared
        machine than the wall clock).
    """

    horizon: float
    wall_time: float
    timestep: float
    cpu_time: float = float("nan")

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.horizon / self.wall_time

    @property
    def cpu_real_time_factor(self) -> float:
        """Simulated seconds per second of processor time."""
        return self.horizon / self.cpu_time


def _driven_world(speed: float, terrain_seed: int | None, settle: float, timestep: float = 0.001):
    """The world with the UGV following the paperclip for ``settle`` seconds, all terrain known."""
    terrain = None if terrain_seed is None else Terrain(seed=terrain_seed)
    world = World(
        WorldConfig(car_position=(0.8, 0.0), car_yaw=np.pi / 2, timestep=timestep), terrain
    )
    if terrain is not None:
        for part in range(terrain.n_parts):
            world.reveal(part)
    controller = UgvController(paperclip(), speed)
    _run(world, controller, settle)
    return world, controller


def _run(world: World, controller: UgvController, duration: float, record: list | None = None):
    steps = round(controller.period / world.model.opt.timestep)
    for _ in range(round(duration / controller.period)):
        cmd = controller.update(world.car_state())
        world.set_ugv_command(cmd.steer, cmd.duty)
        world.step(steps)
        if record is not None:
            record.append(world.data.site(LOAD + "ring_centre").xpos.copy())


def benchmark_twin(
    horizon: float = 17.0,
    speed: float = 0.8,
    config: PredictorConfig | None = None,
    terrain_seed: int | None = None,
) -> TwinBenchmark:
    """Time one forecast of ``horizon`` seconds from a UGV driving the paperclip.

    On flat ground, or on the rough terrain of ``terrain_seed`` with every part known. The
    paper's budget is a 17 s horizon; DESIGN.md asks for at least 100x real time."""
    world, controller = _driven_world(speed, terrain_seed, 2.0, timestep=0.0025)
    terrain = None if terrain_seed is None else world.terrain
    twin = PayloadPredictor(paperclip(), speed, config, terrain)
    measurement = measure(world, controller)
    wall, cpu = perf_counter(), process_time()
    twin.predict(measurement, horizon)
    cpu, wall = process_time() - cpu, perf_counter() - wall
    return TwinBenchmark(horizon, wall, twin.config.timestep, cpu)


def forecast_errors(
    configs: dict[str, PredictorConfig],
    speed: float,
    terrain_seed: int | None = None,
    starts: int = 3,
    horizon: float = 10.0,
    settle: float = 6.0,
    spacing: float = 3.0,
) -> dict[str, list[float]]:
    """Largest forecast error of each twin against the world at 1 ms [m], per start.

    The world drives the paperclip at ``speed`` on flat ground or on the rough terrain of
    ``terrain_seed`` (all of it known); after ``settle`` seconds and then every ``spacing``
    seconds each twin forecasts ``horizon`` seconds from the world's true state, and the
    forecast ring centre is compared with the world's over the whole horizon."""
    world, controller = _driven_world(speed, terrain_seed, settle)
    terrain = None if terrain_seed is None else world.terrain
    twins = {name: PayloadPredictor(paperclip(), speed, c, terrain) for name, c in configs.items()}
    errors: dict[str, list[float]] = {name: [] for name in configs}
    for start in range(starts):
        if start:
            _run(world, controller, spacing)
        measurement = measure(world, controller)
        record = [world.data.site(LOAD + "ring_centre").xpos.copy()]
        _run(world, controller, horizon, record)
        for name, twin in twins.items():
            forecast = twin.predict(measurement, horizon)
            truth = np.array(record)[:: round(twin.config.grid_step / controller.period)]
            n = min(len(truth), len(forecast.position))
            errors[name].append(
                float(np.linalg.norm(forecast.position[:n] - truth[:n], axis=1).max())
            )
    return errors
