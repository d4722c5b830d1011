"""The release at the target: set the payload down, back the hook out of its loop, move clear.

The carry plan ends with the hook held at the target and the payload hanging in it. Landing
from there puts the payload on the floor under the hook, which then props the drone up. So
the station, through the drone's high-level go-to (:meth:`drivers.link.DroneLink.goto`):

1. descends slowly at the target until the mocap shows the payload resting (the drone's
   height above the payload has shrunk by ``slack_m``: the ring has left the hook's cup; or
   drone and payload stand still: the hook rests on the payload on the floor);
2. tells the drone it carries no payload any more (``send_shift(..., unloaded=True)``);
3. backs the hook out of the loop the way it came in (against the hook's motion relative to
   the payload at the planned grasp, across the ground) by ``back_out_m`` and away; a
   payload that follows is a hook caught in the loop.

Then the mission lands as usual, beside the payload. A step that does not happen in its
time raises :class:`ReleaseError`; the mission then lands where it is.
"""

import asyncio
import math
from dataclasses import dataclass

import numpy as np

from groundstation.errors import ConfigError, HookgraspError
from groundstation.mission.estimate import quaternion_to_rpy


class ReleaseError(HookgraspError, RuntimeError):
    """The release could not be done (the payload never came to rest, a body not tracked)."""


@dataclass(frozen=True)
class ReleaseSettings:
    """How the release at the target goes (module docstring).

    Attributes
    ----------
    descent_speed_m_s
        Speed of the set-down descent [m/s].
    max_descent_m
        Deepest set-down descent before giving up [m].
    slack_m
        The drone's height above the payload shrinks by this once the payload rests [m]: the
        ring's bar below the hook tip's top (1.4 cm above the cup) and a margin.
    back_out_m
        How far the hook moves back out of the loop and away, across the ground [m].
    back_out_speed_m_s
        Its speed [m/s].
    rest_s
        Drone and payload both still this long during the set-down: the hook rests on the
        payload, which rests on the floor [s].
    drag_m
        The payload following the hook this far while it backs out: the hook is caught
        in the loop [m].
    clear_m
        The hook (rod end) is clear once this far from the payload across the ground [m]:
        the payload's half-length and a margin.
    """

    descent_speed_m_s: float = 0.12
    max_descent_m: float = 0.6
    slack_m: float = 0.04
    back_out_m: float = 0.35
    back_out_speed_m_s: float = 0.12
    rest_s: float = 0.3
    drag_m: float = 0.05
    clear_m: float = 0.14

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not 0 < value < math.inf:
                raise ConfigError(f"ReleaseSettings.{name}: expected > 0, got {value!r}")


POLL_S = 0.05
"""How often the set-down checks the mocap [s]."""


def entry_direction(station) -> np.ndarray:
    """The hook's direction of travel through the loop at the planned grasp, across the
    ground (unit (2,)), relative to the payload: from the flown plan and its forecast."""
    active = station.machine.active
    outcome = station.outcomes.get(active.plan_id) if active is not None else None
    if outcome is None or outcome.states is None or active.grasp_time_s is None:
        raise ReleaseError("no flown plan to back out along")
    index = int(np.argmin(np.abs(outcome.times - active.grasp_time_s)))
    forecast = outcome.forecast
    payload_velocity = np.array(
        [np.interp(active.grasp_time_s, forecast.times, c) for c in forecast.velocity.T]
    )
    relative = outcome.states[index, 3:5] - payload_velocity[:2]  # ξ̃: ṙ_L is 3:6
    norm = float(np.linalg.norm(relative))
    if norm < 1e-3:
        raise ReleaseError("the plan met the payload at rest: no direction to back out along")
    return relative / norm


async def release_payload(station, settings: ReleaseSettings) -> None:
    """Run the release of the module docstring on ``station`` (its tracks, link, clock)."""
    names = station.options.bodies
    tracks = station.tracks
    if names.drone not in tracks or names.payload not in tracks:
        raise ReleaseError("the mocap does not track the drone and the payload")
    drone = tracks[names.drone]
    yaw = float(quaternion_to_rpy(drone.quaternion_xyzw)[2])
    entry = entry_direction(station)
    start = drone.position.copy()
    gap = float(drone.position[2] - tracks[names.payload].position[2])
    depth = settings.max_descent_m
    descent = depth / settings.descent_speed_m_s
    await station.link.goto(start - np.array([0.0, 0.0, depth]), yaw, descent)
    began = station.clock()
    still_since = None
    while True:
        await asyncio.sleep(POLL_S)
        drone, payload = tracks[names.drone], tracks[names.payload]
        now = station.clock()
        if drone.position[2] - payload.position[2] <= gap - settings.slack_m:
            break  # the ring hangs slack in the hook
        resting = abs(payload.velocity[2]) < 0.02 and abs(drone.velocity[2]) < 0.02
        if resting and now - began > 0.5:  # the hook rests on the payload resting on the floor
            still_since = now if still_since is None else still_since
            if now - still_since >= settings.rest_s:
                break
        else:
            still_since = None
        if now - began > descent + 1.0:
            raise ReleaseError(f"the payload did not come to rest within {depth:.2f} m")
    here = drone.position.copy()
    await station.link.goto(here, yaw, 0.3)  # stop the descent where the ring hangs slack
    active = station.machine.active
    station.link.send_shift(active.plan_id, np.zeros(3), True)
    await asyncio.sleep(0.5)
    set_down = tracks[names.payload].position.copy()
    away = here.copy()
    away[:2] -= settings.back_out_m * entry
    duration = settings.back_out_m / settings.back_out_speed_m_s
    await station.link.goto(away, yaw, duration)
    await asyncio.sleep(duration + 0.5)
    payload = tracks[names.payload].position
    dragged = float(np.linalg.norm(payload[:2] - set_down[:2]))
    if dragged > settings.drag_m:
        raise ReleaseError(f"the hook is caught: the payload followed {dragged:.2f} m")
    clearance = float(np.linalg.norm(station.hook()[:2] - payload[:2]))
    if clearance < settings.clear_m:
        raise ReleaseError(f"the hook is still {clearance:.2f} m from the payload (caught)")
