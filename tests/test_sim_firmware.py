"""The fake firmware on its own and in the world: plan checks, slots, failsafes."""

import zlib
from dataclasses import replace

import numpy as np
import pytest
from test_control_cases import hover_plan
from test_sim_cases import make_bundle

from drivers.crazyflie.commands import StartRequest, decode_command, encode_command
from drivers.protocol.bundle import REFERENCE_CHANNELS, encode_bundle, reference_at
from drivers.protocol.chunk_sender import ChunkSender, SenderState
from drivers.protocol.chunking import CRTP_FRAMING
from drivers.protocol.start import StartStatus
from groundstation.config.mission_file import load_mission, shipped_missions
from groundstation.control.lqr import Linearization, solve_lqr
from groundstation.control.reference import reference_from_plan
from groundstation.model.dynamics import HookedQuadrotor
from sim_bridge.firmware import DroneFirmware, FirmwareConfig, Mode, hover_gain
from sim_bridge.firmware_interface import DroneCommand
from sim_bridge.onboard_tracking import CoreBundle
from sim_bridge.world_runner import MocapFeed, WorldRunner, scenario_with_drone

MODEL = HookedQuadrotor()
HOVER_Z = 1.1 + MODEL.params.hook.length


@pytest.fixture(scope="module")
def hover_bundle():
    """A 2 s hover at (0, 0, 1.5) with a (no-op) mass switch in the middle."""
    plan = hover_plan(MODEL, 2.0)
    masses = plan.load_masses.copy()
    masses[len(masses) // 2 :] += 1e-6  # a switch, so the bundle has its break
    reference = reference_from_plan(MODEL, plan.times, plan.hook_states, plan.inputs, masses)
    return make_bundle(reference, solve_lqr(reference, Linearization(MODEL)).schedule)


def hovering_firmware(**config) -> DroneFirmware:
    firmware = DroneFirmware(MODEL, FirmwareConfig(**config))
    feed(firmware, 0.0)
    firmware.tick(0.0)
    firmware.on_command(DroneCommand("takeoff", HOVER_Z, 0.1), 0.0)
    return firmware


def feed(firmware: DroneFirmware, t: float, position=(0.0, 0.0, HOVER_Z)) -> None:
    """The IMU and poses of a drone hovering still at ``position``."""
    firmware.imu(np.zeros(3), np.array([0.0, 0.0, 9.81]))
    firmware.on_pose("drone", np.array(position), np.array([0.0, 0.0, 0.0, 1.0]), t)
    firmware.on_pose("rod", np.array(position), np.array([0.0, 0.0, 0.0, 1.0]), t)


def run(firmware: DroneFirmware, start: float, end: float) -> None:
    for t in np.arange(start, end, 0.002):
        feed(firmware, float(t))
        firmware.tick(float(t))


def test_hover_gain_stabilizes_the_model_at_hover():
    mass = MODEL.params.hook.hook_mass
    gain = hover_gain(MODEL, mass, yaw=0.7)
    xi = np.zeros(16)
    xi[8] = 0.7
    a, b = Linearization(MODEL).jacobians(xi, [MODEL.params.hover_thrust(mass), 0, 0, 0], mass)
    assert np.linalg.eigvals(a - b @ gain).real.max() < 0


def upload(firmware: DroneFirmware, slot: int, blob: bytes, tag: int = 1) -> None:
    """Send ``blob`` into ``slot`` over the app channel, as the station's sender does."""
    sender = ChunkSender(blob, slot=slot, tag=tag, framing=CRTP_FRAMING)
    for step in range(2000):
        for packet in sender.poll(step * 0.01, budget=8):
            reply = firmware.on_app(packet, 0.0).reply
            if reply is not None:
                sender.handle(reply, step * 0.01)
        if sender.state in (SenderState.VERIFIED, SenderState.FAILED):
            return


def start(firmware: DroneFirmware, slot: int, crc: int, start_time: float) -> StartStatus:
    request = encode_command(StartRequest(5, slot, crc, round(start_time * 1e6)))
    return decode_command(firmware.on_app(request, 0.0).reply, from_drone=True).status


def test_a_bundle_not_verified_with_another_crc_or_corrupt_is_refused(hover_bundle):
    """START over the app channel: the slot's upload must be verified with the named CRC and
    decode (the onboard core's verdicts); a refused START leaves the hover as it was."""
    firmware = hovering_firmware()
    blob = encode_bundle(hover_bundle)
    assert start(firmware, 0, zlib.crc32(blob), 1.0) is StartStatus.NOT_VERIFIED
    upload(firmware, 0, blob)
    assert start(firmware, 0, zlib.crc32(blob) ^ 1, 1.0) is StartStatus.CRC_DIFFERS
    corrupt = bytearray(blob)
    corrupt[len(corrupt) // 2] ^= 0x40
    upload(firmware, 1, bytes(corrupt))
    assert start(firmware, 1, zlib.crc32(bytes(corrupt)), 1.0) is StartStatus.INVALID_BUNDLE
    run(firmware, 0.002, 1.5)
    assert firmware.mode is Mode.HOVER
    assert [reason for _, reason in firmware.refused] == [
        "upload not verified",
        f"slot holds crc {zlib.crc32(blob):08x}",
        "CRC mismatch",
    ]
    assert start(firmware, 0, zlib.crc32(blob), 1.6) is StartStatus.ACCEPTED
    run(firmware, 1.5, 1.7)
    assert firmware.mode is Mode.PLAN


def test_a_plan_outside_the_geofence_or_already_over_is_refused(hover_bundle):
    firmware = hovering_firmware(geofence_max=(2.5, 2.5, 1.0), geofence_margin=0.1)
    firmware.on_start(0, hover_bundle, 0.5)
    assert "geofence" in firmware.refused[-1][1]
    firmware = hovering_firmware()
    run(firmware, 0.002, 3.0)
    firmware.on_start(0, hover_bundle, 0.5)
    assert "ends before now" in firmware.refused[-1][1]
    assert firmware.mode is Mode.HOVER


def test_two_slots_switch_at_the_stated_time(hover_bundle):
    firmware = hovering_firmware()
    firmware.on_start(0, hover_bundle, 0.2)
    run(firmware, 0.002, 0.5)
    assert firmware.log_values(0.5)["mission.slot"] == 0
    firmware.on_start(1, hover_bundle, 1.0)
    run(firmware, 0.5, 0.998)
    assert firmware.mode is Mode.PLAN and firmware.log_values(1.0)["mission.slot"] == 0
    run(firmware, 0.998, 1.01)
    values = firmware.log_values(1.01)
    assert values["mission.slot"] == 1 and values["mission.state"] == int(Mode.PLAN)


def test_link_silence_makes_the_drone_hover_then_land():
    last_packet = [0.0]
    firmware = DroneFirmware(MODEL, link_time=lambda: last_packet[0])
    feed(firmware, 0.0)
    firmware.tick(0.0)
    firmware.on_command(DroneCommand("takeoff", HOVER_Z, 0.1), 0.0)
    modes = []
    for t in np.arange(0.002, 2.2, 0.002):
        if t < 0.5:
            last_packet[0] = t
        feed(firmware, float(t))
        firmware.tick(float(t))
        modes.append(firmware.mode)
    assert firmware.failsafe == "link"
    assert modes[int(0.95 / 0.002)] is Mode.HOVER and firmware.failsafe == "link"
    assert modes[-1] is Mode.LAND  # … for 1 s, then land


# -- in the world ---------------------------------------------------------------------------


def world_flight(config: FirmwareConfig, feed_config: MocapFeed, height: float, seconds: float):
    mission = load_mission(shipped_missions()["flight_3"])
    scenario = scenario_with_drone(mission)
    firmware = DroneFirmware(MODEL, config)
    runner = WorldRunner(scenario, firmware, mocap=feed_config, seed=1)
    runner.advance(0.2)
    firmware.on_command(DroneCommand("takeoff", height, 1.0), runner.time)
    rows = []
    while runner.time < seconds:
        runner.step()
        rows.append((runner.time, firmware.mode, runner.truth_state()[2], runner.hook_end()[2]))
    return runner, firmware, rows


def landed_row(rows):
    return next(r for r in rows if r[1] is Mode.LANDED)


def test_pose_stream_stopping_for_0_6_s_makes_the_drone_hover_then_land_on_the_ground():
    runner, firmware, rows = world_flight(
        FirmwareConfig(), MocapFeed(blackouts=((2.0, 0.6),)), 1.1, 8.5
    )
    failsafe_at = next(r[0] for r in rows if r[0] > 2.0 and r[1] is not Mode.HOVER)
    cut = landed_row(rows)
    print(
        f"\npose loss at 2.0 s: hover until {failsafe_at:.2f} s, landed at {cut[0]:.2f} s "
        f"with the drone at {cut[2]:.3f} m and the hook end at {cut[3] * 100:.1f} cm"
    )
    assert firmware.failsafe == "pose"
    assert 3.4 < failsafe_at < 3.7  # 0.5 s without poses, then 1 s of hover
    assert firmware.mode is Mode.LANDED and np.all(firmware.input == 0)
    assert np.all(runner.world.data.ctrl[runner._actuators] == 0)
    assert cut[3] < 0.1  # the hook (7 cm below the rod end) is on the ground at the cut
    descent = [r for r in rows if failsafe_at < r[0] < cut[0]]
    assert all(b[2] <= a[2] + 0.01 for a, b in zip(descent, descent[50:], strict=False))


def test_leaving_the_geofence_lands_the_drone():
    config = FirmwareConfig(geofence_max=(2.5, 2.5, 1.3), geofence_margin=0.2)
    _, firmware, rows = world_flight(config, MocapFeed(), 2.0, 8.0)
    highest = max(r[2] for r in rows)
    print(f"\ngeofence at 1.5 m: highest {highest:.3f} m, landed at {landed_row(rows)[0]:.2f} s")
    assert firmware.failsafe == "geofence"
    assert firmware.mode is Mode.LANDED
    assert highest < 1.65


def test_a_shift_of_the_flying_plan_moves_its_reference_smoothly(hover_bundle):
    firmware = hovering_firmware()
    firmware.on_start(0, hover_bundle, 0.1)
    run(firmware, 0.002, 0.2)
    plan_id = hover_bundle.plan_id
    firmware.on_shift(plan_id + 1, np.array([0.05, 0.0, 0.0]), False, 0.2)  # another plan
    run(firmware, 0.2, 0.3)
    assert firmware.shift == pytest.approx(np.zeros(3))
    firmware.on_shift(plan_id, np.array([0.05, -0.5, 0.0]), False, 0.3)  # y beyond the limit
    run(firmware, 0.3, 0.32)
    assert 0 < firmware.shift[0] < 0.01  # it starts moving, not jumping
    run(firmware, 0.32, 1.6)
    limit = firmware.config.shift_limit
    assert firmware.shift == pytest.approx([0.05, -limit, 0.0], abs=2e-3)
    xi_ref, _ = firmware._controller.source.reference(1.0)
    assert xi_ref[0] == pytest.approx(firmware.shift[0], abs=1e-6)  # the hover plan is at x = 0


def test_a_replan_that_carries_the_shift_takes_over_without_a_jump(hover_bundle):
    """The replan starts where the shifted reference is (its reference moved by the shift it
    carries): at the switch the flown reference stays where it was, and only the shift
    asked beyond the carried one decays."""
    firmware = hovering_firmware()
    firmware.on_start(0, hover_bundle, 0.1)
    run(firmware, 0.002, 0.2)
    firmware.on_shift(hover_bundle.plan_id, np.array([0.04, -0.02, 0.01]), False, 0.2)
    run(firmware, 0.2, 1.0)
    carried = np.array([0.03, -0.02, 0.01])  # the station's ask when it made the replan
    moved = replace(
        hover_bundle.reference,
        offsets=hover_bundle.reference.offsets
        + np.concatenate([carried, np.zeros(REFERENCE_CHANNELS - 3)]).astype(np.float32),
    )
    replan = replace(
        hover_bundle, plan_id=hover_bundle.plan_id + 1, reference=moved,
        carried_shift=tuple(carried),
    )  # fmt: skip
    firmware.on_start(1, replan, 1.2)
    run(firmware, 1.0, 1.198)
    before = firmware._controller.source.reference(1.198 - 0.1)[0][0:3]
    run(firmware, 1.198, 1.202)
    after = firmware._controller.source.reference(1.202 - 1.2)[0][0:3]
    assert firmware.shift == pytest.approx([0.01, 0.0, 0.0], abs=1e-3)  # the rest, decaying
    assert after == pytest.approx(before, abs=1e-3)
    run(firmware, 1.202, 2.5)
    assert firmware.shift == pytest.approx(np.zeros(3), abs=1e-3)


def test_no_payload_takes_its_weight_out_of_the_feed_forward_after_the_switch(hover_bundle):
    firmware = hovering_firmware()
    firmware.on_start(0, hover_bundle, 0.1)
    run(firmware, 0.002, 0.2)
    reference = firmware._controller.source.reference
    early, loaded = reference(0.5)[1][0], reference(1.5)[1][0]
    firmware.on_shift(hover_bundle.plan_id, np.zeros(3), True, 0.2)
    weight = (hover_bundle.load_mass_after - hover_bundle.load_mass_before) * 9.81
    rounding = 4 * float(np.spacing(np.float32(loaded)))  # the onboard core's float32
    assert loaded - reference(1.5)[1][0] == pytest.approx(weight, abs=rounding)
    assert reference(0.5)[1][0] == early  # before the switch the payload was never carried


def test_a_payload_seen_on_the_hook_late_is_carried_again(hover_bundle):
    """The station said "no payload" (its miss test gave up), then saw the grasp: the next
    shift of the plan without the flag puts the payload's weight back in the feed-forward."""
    firmware = hovering_firmware()
    firmware.on_start(0, hover_bundle, 0.1)
    run(firmware, 0.002, 0.2)
    reference = firmware._controller.source.reference
    loaded = reference(1.5)[1][0]
    firmware.on_shift(hover_bundle.plan_id, np.zeros(3), True, 0.2)
    assert reference(1.5)[1][0] < loaded
    firmware.on_shift(hover_bundle.plan_id, np.zeros(3), False, 0.3)
    assert reference(1.5)[1][0] == loaded


def test_a_tail_of_the_same_plan_stays_unloaded_and_flies_the_hook_alone(hover_bundle):
    """A plan flown in two parts: its tail, loaded throughout, keeps the head's "no payload"
    and takes the payload's whole weight out of the feed-forward (not its own jump)."""
    plan = hover_plan(MODEL, 2.0)
    payload = 0.1
    masses = plan.load_masses + payload
    reference = reference_from_plan(MODEL, plan.times, plan.hook_states, plan.inputs, masses)
    tail = make_bundle(reference, solve_lqr(reference, Linearization(MODEL)).schedule)
    assert tail.plan_id == hover_bundle.plan_id
    assert tail.load_mass_before == tail.load_mass_after > hover_bundle.load_mass_before
    firmware = hovering_firmware()
    firmware.on_start(0, hover_bundle, 0.1)
    run(firmware, 0.002, 0.2)
    firmware.on_shift(hover_bundle.plan_id, np.zeros(3), True, 0.2)
    firmware.on_start(1, tail, 0.5)
    run(firmware, 0.2, 0.7)
    lead = firmware.config.feedforward_lead
    thrust = firmware._controller.source.reference(0.1)[1][0]
    rounding = 4 * float(np.spacing(np.float32(thrust)))  # the onboard core's float32
    ahead = reference_at(tail, 0.1 + lead)[1][0]
    assert ahead - thrust == pytest.approx(payload * 9.81, abs=rounding)
    assert firmware.load_mass == pytest.approx(MODEL.params.hook.hook_mass)


# -- borrowed gains ---------------------------------------------------------------------------


def test_a_replans_head_flies_borrowed_gains_and_its_tail_takes_the_freed_slot(hover_bundle):
    """The head (no gains of its own) flies the flying plan's gains at the same drone-clock
    instants; the plan's tail, with its own, goes into the slot the lender flew from."""
    firmware = hovering_firmware()
    firmware.on_start(0, hover_bundle, 0.1)
    run(firmware, 0.002, 0.5)
    head = replace(hover_bundle, plan_id=hover_bundle.plan_id + 1, gains=None)
    assert firmware.on_start(1, head, 0.8).accepted
    run(firmware, 0.5, 0.9)
    assert firmware.mode is Mode.PLAN and firmware.flying_slot(0.9) == 1
    lender, offset = CoreBundle.from_bundle(hover_bundle), 0.8 - 0.1
    flown = firmware._controller.source.gains
    for t in (0.0, 0.05, 0.15):
        np.testing.assert_array_equal(flown(t), lender.gains_at(t + offset))
    tail = replace(hover_bundle, plan_id=head.plan_id)
    assert firmware.on_start(0, tail, 1.0).accepted  # the lender's slot is free
    run(firmware, 0.9, 1.1)
    assert firmware.mode is Mode.PLAN and firmware.flying_slot(1.1) == 0
    np.testing.assert_array_equal(firmware._controller.source.gains(0.05), lender.gains_at(0.05))
    assert not firmware.refused


def test_a_head_whose_lender_ended_before_its_start_is_dropped_and_the_drone_hovers(
    hover_bundle, caplog
):
    firmware = hovering_firmware()
    firmware.on_start(0, hover_bundle, 0.1)
    run(firmware, 0.002, 0.5)
    head = replace(hover_bundle, plan_id=hover_bundle.plan_id + 1, gains=None)
    assert firmware.on_start(1, head, 2.5).accepted  # a plan flies at the START …
    with caplog.at_level("WARNING", logger="sim_bridge.firmware"):
        run(firmware, 0.5, 3.0)  # … and ends at 2.1 s, before the head's start
    assert firmware.mode is Mode.HOVER
    assert firmware.app.flying_slot is None and firmware.app.pending_slot is None
    assert any("dropped" in r.message and "borrows gains" in r.message for r in caplog.records)
    end = reference_at(hover_bundle, hover_bundle.duration)[0][0:3]
    np.testing.assert_allclose(firmware.supervisor.setpoint, end, atol=1e-5)
    assert np.linalg.norm(firmware.estimator.state()[0:3] - end) < 0.05
    assert firmware.on_start(1, head, 3.2).status is StartStatus.UNFLYABLE
    assert firmware.refused[-1] == (1, "no plan to borrow gains")
