"""Physical grasping by contact: a kinematic hook sweep through the loop (twin.grasp_detector).

The hook head alone (the ``probe/`` part) is driven along a prescribed path at the grasp
speed of 1.3 m/s along the payload's x axis (lab §3.3, §15), then climbs and stops. Only
contact between the hook's capsules and the loop's capsules can lift the payload.
"""

import numpy as np
import pytest

from groundstation.errors import ConfigError
from groundstation.twin.bodies import Contact
from groundstation.twin.grasp_detector import GraspCriteria, GraspDetector
from groundstation.twin.world import DRONE, LOAD, PROBE, World, WorldConfig

GRASP_SPEED = 1.3
"""Hook speed along the payload's x axis through the loop [m/s] (lab §3.3)."""
BAR_BELOW_RING_CENTRE = 0.009
"""Height of the ring centre above the hook's bottom bar during the pass [m]: the middle of
the band (−19 mm … +2 mm) in which the J fits through the ring's 22 mm inner radius."""


def _probe_velocity(t: float) -> np.ndarray:
    """Prescribed hook velocity [m/s; payload frame] at time t [s] after the start.

    1.3 m/s along x from 0.3 m behind the ring; 0.02 s after the ring plane is crossed the
    hook climbs (up to 0.6 m/s) and slows to rest within 0.8 s.
    """
    t_climb = 0.3 / GRASP_SPEED + 0.02
    if t < t_climb:
        return np.array([GRASP_SPEED, 0.0, 0.0])
    tau = t - t_climb
    vx = GRASP_SPEED * max(0.0, 1 - tau / 0.8)
    vz = 0.6 * min(1.0, tau / 0.1) * max(0.0, 1 - max(0.0, tau - 0.4) / 0.6)
    return np.array([vx, 0.0, vz])


def _sweep(
    side_offset: float,
    duration: float = 2.0,
    contact: Contact | None = None,
    timestep: float = 0.001,
):
    """Run one sweep; return the world, the detector and the number of steps with contact
    between the hook and anything."""
    config = WorldConfig(
        car_position=(0.0, 0.0),
        car_yaw=0.3,
        hook_probe=True,
        contact=contact or Contact(),
        timestep=timestep,
    )
    world = World(config)
    yaw = config.probe_yaw()
    axes = np.array(
        [[np.cos(yaw), np.sin(yaw), 0.0], [-np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
    )  # rows: payload x, y, z in the inertial frame
    ring = world.data.site(LOAD + "ring_centre").xpos.copy()
    height = world.config.head.stem_length - BAR_BELOW_RING_CENTRE
    pos = ring + axes.T @ np.array([-0.3, side_offset, height])
    world.set_probe(pos, np.zeros(3))
    world.step(round(0.3 / timestep))  # let the payload settle on the plate, hook held still
    detector = GraspDetector(world, PROBE)
    dt = world.model.opt.timestep
    probe_geoms = {world.model.geom(PROBE + n).id for n in ("hook_stem", "hook_bar", "hook_tip")}
    touches = 0
    for k in range(round(duration / dt)):
        vel = axes.T @ _probe_velocity(k * dt)
        pos = pos + vel * dt
        world.set_probe(pos, vel)
        world.step()
        detector.update()
        con = world.data.contact
        touches += int(
            np.any(np.isin(con.geom1[: world.data.ncon], list(probe_geoms)))
            or np.any(np.isin(con.geom2[: world.data.ncon], list(probe_geoms)))
        )
    return world, detector, touches


@pytest.mark.parametrize("timestep", [0.001, 0.002])
def test_sweep_through_the_loop_lifts_the_payload(timestep):
    """Through the loop at 1.3 m/s: the payload is carried off the trailer, by contact only."""
    world, detector, touches = _sweep(0.0, timestep=timestep)
    status = detector.status
    print(
        f"\ngrasp: at t = {status.time:.3f} s, payload {status.lift_height:.3f} m above the "
        f"plate, ring {100 * status.hook_distance:.1f} cm from the hook cup at the end"
    )
    assert world.model.neq == 0  # no weld or any other equality constraint exists
    assert touches > 0
    assert status.grasped
    assert status.lifted  # still hanging at the end, 1.2 s after the hook stopped
    assert status.lift_height > 0.25
    assert status.hook_distance < 0.05
    assert world.payload_tilt() < np.radians(60)


def test_sweep_beside_the_loop_does_not():
    """The same sweep 5 cm to the side never touches the loop; the payload stays put."""
    world, detector, touches = _sweep(0.05, duration=1.0)
    seat = world.data.site("ugv/payload_seat").xpos
    assert touches == 0
    assert not detector.status.grasped
    assert not detector.status.lifted
    assert abs(detector.status.lift_height) < 1e-3
    assert np.linalg.norm(world.body_pose(LOAD + "body")[0][:2] - seat[:2]) < 2e-3


@pytest.mark.parametrize(("side_offset", "grasps"), [(0.0, True), (0.05, False)])
def test_drone_hook_on_its_free_rod(side_offset, grasps):
    """The drone's own hook: the drone body is driven along the same path, level, and the rod
    swings freely on its universal joint. Through the loop it grasps; 5 cm aside it does not."""
    world = World(WorldConfig(car_position=(0.0, 0.0), car_yaw=0.0, drone_position=(0, 0, 1.5)))
    model, data = world.model, world.data
    joint = model.joint(DRONE + "free")
    qpos, qvel = joint.qposadr[0], joint.dofadr[0]

    def place(position, velocity):
        data.qpos[qpos : qpos + 7] = [*position, 1.0, 0.0, 0.0, 0.0]
        data.qvel[qvel : qvel + 6] = [*velocity, 0.0, 0.0, 0.0]

    ring = data.site(LOAD + "ring_centre").xpos.copy()
    lift = world.config.head.stem_length - BAR_BELOW_RING_CENTRE + world.config.hook.length
    pos = ring + np.array([-0.3, side_offset, lift])
    for _ in range(300):
        place(pos, np.zeros(3))
        world.step()
    detector = GraspDetector(world, DRONE)
    dt = model.opt.timestep
    swing = 0.0
    for k in range(round(2.0 / dt)):
        vel = _probe_velocity(k * dt)
        pos = pos + vel * dt
        place(pos, vel)
        world.step()
        detector.update()
        swing = max(swing, abs(data.joint(DRONE + "hook_y").qpos[0]))
    print(
        f"\ndrone hook, {100 * side_offset:.0f} cm aside: grasped {detector.status.grasped}, "
        f"lift {detector.status.lift_height:.3f} m, rod swing up to {np.degrees(swing):.0f} deg"
    )
    assert detector.status.grasped == grasps
    assert detector.status.lifted == grasps
    if grasps:
        assert detector.status.lift_height > 0.25
    else:
        assert swing < 1e-6  # nothing touched the hook


def test_grasp_outcome_survives_random_contact_parameters():
    """Seeded draws of the contact parameters (lab §16 pitfall 18): hit holds, miss misses."""
    rng = np.random.default_rng(2026)
    for _ in range(4):
        contact = Contact(
            hook_friction=(rng.uniform(0.2, 1.5), 0.005, 0.0001),
            hook_solref=(rng.uniform(0.003, 0.02), 1.0),
            payload_friction=(rng.uniform(0.3, 1.5), 0.005, 0.0001),
            payload_solref=(rng.uniform(0.003, 0.02), 1.0),
        )
        _, hit, _ = _sweep(0.0, contact=contact)
        _, miss, touches = _sweep(0.05, duration=1.0, contact=contact)
        assert hit.status.grasped and hit.status.lifted, contact
        assert not miss.status.grasped and touches == 0, contact


def test_detector_on_a_resting_payload():
    world = World(WorldConfig(hook_probe=True))
    world.set_probe([0.0, 0.0, 1.0], np.zeros(3))
    detector = GraspDetector(world, PROBE)
    for _ in range(200):
        world.step()
        detector.update()
    status = detector.status
    assert not status.grasped and status.time is None
    assert not status.lifted and not status.with_hook
    with pytest.raises(ConfigError):
        GraspCriteria(hold=0.0)
