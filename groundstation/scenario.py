"""A mission file turned into the twin's objects: path, terrain, world, controller, predictor.

Used by the offline commands (``plan``, ``bench``) to stand the UGV on its path at the
mission's start, drive it up to speed, and forecast the payload, as the station does from
mocap in flight.
"""

from dataclasses import dataclass, replace

import numpy as np

from groundstation.config.mission_file import Mission
from groundstation.config.mission_schema import PathKind, TerrainKind
from groundstation.errors import ConfigError
from groundstation.model.dynamics import HookedQuadrotor
from groundstation.plan.forecast import PayloadForecast
from groundstation.twin.bodies import Payload, TerrainSpec
from groundstation.twin.path import ClosedPath, paperclip
from groundstation.twin.predictor import PayloadPredictor, PredictorConfig, measure
from groundstation.twin.terrain import Terrain
from groundstation.twin.ugv_controller import UgvController
from groundstation.twin.world import World, WorldConfig


def mission_path(mission: Mission) -> ClosedPath:
    """The UGV's reference path of ``mission``, starting at its start arc length."""
    if mission.ugv.path is PathKind.PAPERCLIP:
        return paperclip(start_s=mission.ugv.start_arc_length_m)
    path = ClosedPath.from_points(mission.ugv.path_points_m)
    if mission.ugv.start_arc_length_m:
        raise ConfigError("ugv.start_arc_length_m is supported for the paperclip path only")
    return path


def mission_terrain(mission: Mission) -> Terrain:
    """The mission's terrain, none of it revealed yet (flat if the mission says so)."""
    spec = mission.terrain
    if spec.kind is TerrainKind.FLAT:
        return Terrain(seed=None)
    low, high = spec.height_range_m
    if low != 0.0:
        raise ConfigError(
            f"terrain.height_range_m: the twin draws heights from 0, got {spec.height_range_m}"
        )
    return Terrain(TerrainSpec(spacing=spec.grid_spacing_m, height_max=high), seed=spec.seed)


def mission_payload(mission: Mission) -> Payload:
    """The payload body of ``mission``'s world and twin: the mission's mass m_load, the
    shipped geometry (the loop's capsules add 1.2 g)."""
    return Payload(mass=mission.payload.mass_kg)


@dataclass
class Scenario:
    """The world of a mission, with the UGV driving and the twin that forecasts it."""

    mission: Mission
    path: ClosedPath
    terrain: Terrain
    world: World
    controller: UgvController
    predictor: PayloadPredictor

    @classmethod
    def from_mission(cls, mission: Mission, timestep: float = 0.002) -> "Scenario":
        path = mission_path(mission)
        terrain = mission_terrain(mission)
        start = path.position(0.0)
        config = WorldConfig(
            car_position=(float(start[0]), float(start[1])),
            car_yaw=float(path.heading(0.0)),
            payload_yaw=mission.ugv.payload_yaw_on_trailer_rad,
            payload=mission_payload(mission),
            timestep=timestep,
        )
        world = World(config, terrain)
        speed = mission.ugv.speed_m_s
        controller = UgvController(path, speed, config.car)
        predictor_config = PredictorConfig(world=replace(config, timestep=0.005))
        predictor = PayloadPredictor(path, speed, predictor_config, terrain)
        return cls(mission, path, terrain, world, controller, predictor)

    def drive(self, seconds: float) -> None:
        """Let the UGV follow its path for ``seconds`` under its controller."""
        period = self.controller.period
        substeps = round(period / self.world.model.opt.timestep)
        for _ in range(round(seconds / period)):
            command = self.controller.update(self.world.car_state())
            self.world.set_ugv_command(command.steer, command.duty)
            self.world.step(substeps)

    def forecast(self, horizon: float) -> PayloadForecast:
        """The twin's forecast of the payload from the world's state now."""
        return self.predictor.predict(measure(self.world, self.controller), horizon)

    def drone_start_hook_state(self, model: HookedQuadrotor) -> np.ndarray:
        """ξ̃ of the drone hovering at the mission's start pose, rod hanging."""
        xi = np.zeros(16)
        xi[0:3] = self.mission.drone_start.position_m
        xi[8] = self.mission.drone_start.yaw_rad
        return model.hook_state(xi)
