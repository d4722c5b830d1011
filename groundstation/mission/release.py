"""The release at the target: set the payload down, back the hook out of its loop, move clear.

The carry plan ends with the hook held at the target and the payload hanging in it. Landing
from there puts the payload on the floor under the hook, which then props the drone up. So
the station, through the drone's high-level go-to (:meth:`drivers.link.DroneLink.goto`):

1. descends slowly at the target until the mocap shows the payload resting (the drone's
   height above the payload has shrunk by ``slack_m``: the ring has left the hook's cup; or
   drone and payload stand still: the hook rests on the payload on the floor);
2. tells the drone it carries no payload any more (``send_shift(..., unloaded=True)``);
3. centres the hook's J in the loop, from the mocap's payload pose: the middle of the J's
   height (bottom bar to tip top) on the loop's centre, across the loop's axis too, so that
   the tip clears the loop's rim by as much above as the bar does below (about 0.9 cm);
4. backs the hook out along the loop's axis (the payload's x axis, on the side of the hook's
   −x: the tip is at the bar's front), first along the axis itself by :data:`FREE_M` (a
   payload resting on uneven ground tilts it), then by ``back_out_m`` across the ground and
   away. A payload that follows is a hook caught in the loop.

Then the mission lands as usual, beside the payload. A step that does not happen in its
time raises :class:`ReleaseError`; the mission then lands where it is.
"""

import asyncio
import math
from dataclasses import dataclass

import numpy as np

from groundstation.errors import ConfigError, HookgraspError
from groundstation.estimate.tracks import ring_centre
from groundstation.geometry import roll_pitch_yaw, rotation_matrix
from groundstation.model.params import HookHead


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
        The payload's loop following the hook this far while it backs out: the hook is
        caught in the loop [m].
    clear_m
        The hook (rod end) is clear once this far from the payload's loop across the
        ground [m]: the J's reach and a margin.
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
CENTRING_S = 0.5
"""Time each go-to that centres the J in the loop takes, and twice that to settle [s] ..."""
CENTRING_TOLERANCE_M = 0.003
"""... until the cup is this near its place in the loop [m] ..."""
CENTRING_MOVES = 4
"""... in at most this many go-tos (the J leaning on the loop's rim moves less than asked)."""


def cup_below_centre() -> float:
    """How far below the loop's centre the cup goes to centre the J's height in it [m]:
    the bar's axis half the tip's rise below the centre, the cup ``2·radius`` above the bar."""
    head = HookHead()
    return head.tip_rise / 2 - 2 * head.radius


RETRY_HEIGHTS_M = (0.0, -0.004, 0.004)
"""Where the J's middle is put against the loop's centre on each attempt [m, up]: centred,
then lower (a tip that caught the rim's top), then higher (a bar that caught its bottom);
each leaves at least 0.5 cm of the 0.9 cm clearance on the other side."""

FREE_M = 0.08
"""The first leg of the back-out runs along the loop's own axis, tilted with the payload
where it rests on uneven ground, this far [m]: the bar's and the tip's length and a margin."""


def back_out_direction(payload_quaternion_xyzw, yaw: float) -> np.ndarray:
    """The loop's axis (unit (3,), world), on the side of the hook's −x."""
    axis = rotation_matrix(payload_quaternion_xyzw, "xyzw")[:, 0]
    if float(np.linalg.norm(axis[:2])) < 0.3:
        raise ReleaseError("the payload lies on its side: its loop's axis is near vertical")
    heading = np.array([math.cos(yaw), math.sin(yaw)])
    return -axis if axis[:2] @ heading > 0 else axis


class CaughtError(ReleaseError):
    """The payload followed the hook as it backed out: the J is caught in the loop."""


async def release_payload(station, settings: ReleaseSettings, note=None) -> int:
    """Run the release of the module docstring on ``station`` (its tracks, link, clock);
    return the attempts it took.

    A hook caught in the loop (:class:`CaughtError`) sets the payload down again where it
    now is and backs out once more, the J centred :data:`RETRY_HEIGHTS_M` off the loop's
    centre in turn (on two class campaigns, 1 of 35 and 3 of 38 releases left
    the J caught on the loop's rim); ``note`` (text → None) hears of each retry. The last
    attempt's error is raised if none frees it.
    """
    names = station.options.bodies
    if names.drone not in station.tracks or names.payload not in station.tracks:
        raise ReleaseError("the mocap does not track the drone and the payload")
    *retried, last = RETRY_HEIGHTS_M
    for attempt, height in enumerate(retried, start=1):
        try:
            await _release_once(station, settings, height)
            return attempt
        except CaughtError as error:
            if note is not None:
                note(f"{error}; setting it down again and backing out with the J "
                     f"{100 * RETRY_HEIGHTS_M[attempt]:+.1f} cm off the loop's centre")  # fmt: skip
    await _release_once(station, settings, last)  # its CaughtError is the release's
    return len(RETRY_HEIGHTS_M)


async def _release_once(station, settings: ReleaseSettings, height: float) -> None:
    """Set down, centre the J ``height`` [m] above its middle in the loop, back out."""
    names = station.options.bodies
    tracks = station.tracks
    drone = tracks[names.drone]
    yaw = float(roll_pitch_yaw(drone.quaternion_xyzw, "xyzw")[2])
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
    back = back_out_direction(tracks[names.payload].quaternion_xyzw, yaw)
    centred = await _centre_in_loop(station, back, yaw, height)
    set_down = ring_centre(tracks[names.payload])
    freed = centred + FREE_M * back
    across = back[:2] / np.linalg.norm(back[:2])
    away = freed + settings.back_out_m * np.append(across, 0.0)
    speed = settings.back_out_speed_m_s
    await station.link.goto(freed, yaw, FREE_M / speed)
    await asyncio.sleep(FREE_M / speed + 0.2)
    await station.link.goto(away, yaw, settings.back_out_m / speed)
    await asyncio.sleep(settings.back_out_m / speed + 0.5)
    # judged by the loop, not the payload's bottom: a payload the J drags over on its side
    # keeps its bottom where it was set down while its loop follows the hook
    ring = ring_centre(tracks[names.payload])
    dragged = float(np.linalg.norm(ring[:2] - set_down[:2]))
    if dragged > settings.drag_m:
        raise CaughtError(f"the hook is caught: the payload's loop followed {dragged:.2f} m")
    clearance = float(np.linalg.norm(station.hook()[:2] - ring[:2]))
    if clearance < settings.clear_m:
        raise CaughtError(f"the hook is still {clearance:.2f} m from the loop (caught)")


async def _centre_in_loop(station, back: np.ndarray, yaw: float, height: float = 0.0) -> np.ndarray:
    """Move the drone until the cup is :func:`cup_below_centre` under the loop's centre
    (``height`` [m] higher) and on its axis (``back``), measured from the mocap after each
    go-to; return where it is."""
    names, tracks = station.options.bodies, station.tracks
    target = tracks[names.drone].position.copy()
    below = np.array([0.0, 0.0, cup_below_centre() - height])
    for _ in range(CENTRING_MOVES):
        place = ring_centre(tracks[names.payload]) - below
        miss = place - station.hook_cup()
        miss -= (miss @ back) * back  # across the loop's axis only
        if float(np.linalg.norm(miss)) < CENTRING_TOLERANCE_M:
            break
        target = target + miss
        await station.link.goto(target, yaw, CENTRING_S)
        await asyncio.sleep(3 * CENTRING_S)
    return target
