"""The MAVLink DroneLink against the fake MAVLink vehicle on UDP loopback.

Every scenario runs under ``asyncio.timeout``, so a hang fails the test instead of blocking.
The fake listens on a free port (port 0), so parallel runs do not clash.
"""

import asyncio
import math
import os
import socket
import subprocess
import sys
import time
import zlib
from dataclasses import replace

import numpy as np
import pytest
from link_fixtures import mission_bundle_bytes, run, wait_until
from pymavlink.dialects.v20 import common as mavlink

from drivers.errors import InputError, LinkError
from drivers.link import open_link
from drivers.mavlink.link import MavlinkLink
from drivers.mavlink.protocol import decode_rod_pose
from sim_bridge.fake_mavlink import FakeMavlinkVehicle
from sim_bridge.firmware_interface import MocapEchoFirmware
from sim_bridge.radio import MAVLINK_PACKET_SIZE, RadioConfig, RadioModel

KEY = bytes(range(100, 132))
FAST = dict(connect_timeout=3.0, command_timeout=0.3, command_attempts=2)


@pytest.fixture(scope="module")
def bundle_bytes() -> bytes:
    """A 17 s mission bundle (plan 9, about 5 KB)."""
    return mission_bundle_bytes(plan_id=9)


def test_the_bundle_uploads_verifies_and_starts(bundle_bytes):
    firmware = MocapEchoFirmware()

    async def scenario():
        async with (
            FakeMavlinkVehicle(firmware, port=0) as fake,
            open_link(fake.uri, **FAST) as link,
        ):
            report = await link.upload(bundle_bytes, slot=0)
            await link.start(0, at_time=time.monotonic() + 1.0)
            return report, fake.verified_crc(0), link.statistics(), fake.drone_time()

    report, confirmed, statistics, now = run(scenario)
    print(
        f"\nMAVLink upload: {report.size} bytes in {report.packets} TUNNEL messages, "
        f"{report.duration * 1e3:.1f} ms, TIMESYNC round trip {statistics.latency:.2f} ms"
    )
    assert 3000 < len(bundle_bytes) < 8192
    assert report.crc == zlib.crc32(bundle_bytes) == confirmed
    assert statistics.last_upload == report
    [(slot, bundle, start_time)] = firmware.started
    assert slot == 0 and bundle.plan_id == 9
    assert now < start_time < now + 1.5  # on the vehicle clock, about a second ahead


def test_the_upload_survives_loss_by_resending(bundle_bytes):
    async def scenario():
        async with (
            FakeMavlinkVehicle(MocapEchoFirmware(), port=0, loss=0.2, seed=3) as fake,
            open_link(fake.uri, **FAST) as link,
        ):
            report = await link.upload(bundle_bytes, slot=1)
            return report, fake.verified_crc(1), fake.counters["lost"]

    report, confirmed, lost = run(scenario)
    assert lost > 0 and report.resent > 0
    assert confirmed == report.crc == zlib.crc32(bundle_bytes)


def test_the_upload_verifies_through_bit_errors_that_the_radio_does_not_resend(bundle_bytes):
    """At 10⁻³ a full TUNNEL frame (145 bytes) is lost with 1 − (1 − 10⁻³)^1160 = 69 %, both
    ways; the bench (``groundstation bench uplink``) times it."""
    config = RadioConfig(max_size=MAVLINK_PACKET_SIZE, error_retries=0)
    radio = RadioModel.create(config, seed=4)
    radio.impairment = replace(config, bit_error_rate=1e-3)

    async def scenario():
        async with (
            FakeMavlinkVehicle(MocapEchoFirmware(), port=0, radio=radio) as fake,
            open_link(fake.uri, upload_rate=450.0, **FAST) as link,  # below the radio's 500/s
        ):
            report = await link.upload(bundle_bytes, slot=0)
            print(f"\nTUNNEL upload at a bit-error rate of 1e-3: {report}")
            return report, fake.verified_crc(0)

    report, confirmed = run(scenario)
    chunks = -(-len(bundle_bytes) // 122)
    assert confirmed == report.crc == zlib.crc32(bundle_bytes)
    assert radio.uplink.counters.garbled > chunks and radio.downlink.counters.garbled > 0
    assert chunks < report.resent < 1.5 * chunks / 0.31


def test_a_slot_that_did_not_verify_or_is_no_bundle_is_refused_at_start(bundle_bytes):
    firmware = MocapEchoFirmware()

    async def scenario():
        async with (
            FakeMavlinkVehicle(firmware, port=0) as fake,
            open_link(fake.uri, **FAST) as link,
        ):
            fake.blackout(1.0)
            with pytest.raises(LinkError, match="did not answer the upload"):
                await link.upload(bundle_bytes, slot=0)
            await wait_until(lambda: not fake.blacked_out, 2.0)
            with pytest.raises(LinkError, match="NOT_VERIFIED"):
                await link.start(0, time.monotonic() + 1.0)
            await link.upload(os.urandom(700), slot=1)
            with pytest.raises(LinkError, match="INVALID_BUNDLE"):
                await link.start(1, time.monotonic() + 1.0)
            with pytest.raises(LinkError, match="nothing was uploaded"):
                await MavlinkLink.start(link, 2, 0.0)

    run(scenario)
    assert firmware.started == []


def test_commands_reach_the_firmware_and_poses_arrive_in_the_world_frame():
    firmware = MocapEchoFirmware()
    position = np.array([0.5, -1.25, 1.5])
    angle = 0.3  # about z, world frame: q = (0, 0, sin(a/2), cos(a/2))
    quaternion = np.array([0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2)])

    async def scenario():
        async with (
            FakeMavlinkVehicle(firmware, port=0) as fake,
            open_link(fake.uri, **FAST) as link,
        ):
            await link.arm()
            await link.takeoff(1.0, duration=2.0)
            link.send_pose("drone", position, quaternion)
            link.send_pose("rod", position - [0, 0, 0.5], [0.0, 0.0, 0.0, 1.0])
            await wait_until(lambda: firmware.poses["rod"] > 0, 2.0)

            def echoed(sample):
                return np.allclose(sample.position, position, atol=1e-5)

            async for sample in link.telemetry():
                if echoed(sample):
                    break
            await link.land()
            await link.stop()
            return sample, fake.armed

    sample, armed = run(scenario)
    kinds = [command.kind for command in firmware.commands]
    assert kinds == ["arm", "takeoff", "land", "stop"] and not armed
    assert firmware.commands[1].height == 1.0 and firmware.commands[1].duration == 2.0
    np.testing.assert_allclose(firmware.position, position, atol=1e-6)
    np.testing.assert_allclose(sample.attitude, [0.0, 0.0, angle], atol=1e-6)
    np.testing.assert_allclose(sample.hook_angles, [0.0, 0.0], atol=1e-6)
    assert sample.battery == pytest.approx(3.9) and sample.mission_state == 2


def _pose_stamp(message) -> int:
    """The vehicle-clock stamp [µs] of an ``ATT_POS_MOCAP`` or a rod-pose ``TUNNEL``."""
    if message.get_type() == "ATT_POS_MOCAP":
        return message.time_usec
    return decode_rod_pose(bytes(message.payload[: message.payload_length]))[0]


def test_poses_are_stamped_with_their_exposure_time_on_the_vehicle_clock():
    pose = ([0.5, -1.25, 1.5], [0.0, 0.0, 0.0, 1.0])

    async def scenario():
        async with (
            FakeMavlinkVehicle(MocapEchoFirmware(), port=0) as fake,
            open_link(fake.uri, **FAST) as link,
        ):
            assert link._clock.known  # synchronised while connecting
            await wait_until(lambda: fake.drone_time() > 0.1, 1.0)  # 30 ms ago: after boot
            sent = []
            link._port.send_latest = lambda name, message: sent.append((name, message))
            stamps = {}
            for name in ("drone", "rod"):
                now = time.monotonic()
                link.send_pose(name, *pose, exposure_time=now - 0.030)
                link.send_pose(name, *pose)
                link.send_pose(name, *pose, exposure_time=now + 1.0)  # the future: now
                stamps[name] = [_pose_stamp(message) for _, message in sent[-3:]]
                assert [key for key, _ in sent[-3:]] == [name] * 3
            vehicle_now = fake.drone_time()
            for bad in (math.nan, math.inf, -math.inf):
                with pytest.raises(InputError, match="exposure time"):
                    link.send_pose("drone", *pose, exposure_time=bad)
            return stamps, vehicle_now, len(sent)

    stamps, vehicle_now, count = run(scenario)
    assert count == 6  # the refused poses queued nothing
    for past, now, future in stamps.values():
        assert now - past == pytest.approx(30_000, abs=1_000)  # [µs]
        assert future - now == pytest.approx(0, abs=1_000)
        assert now * 1e-6 == pytest.approx(vehicle_now, abs=0.01)  # the vehicle clock


def test_with_the_right_key_everything_is_signed_and_works(bundle_bytes, tmp_path):
    key_file = tmp_path / "vehicle.key"
    key_file.write_text(KEY.hex() + "\n")

    async def scenario():
        async with (
            FakeMavlinkVehicle(MocapEchoFirmware(), port=0, signing_key=KEY) as fake,
            open_link(fake.uri, signing_key=key_file, **FAST) as link,
        ):
            await link.arm()
            report = await link.upload(bundle_bytes, slot=0)
            return report, fake

    report, fake = run(scenario)
    assert report.crc == fake.verified_crc(0)
    assert sum(fake.refused.values()) == 0 and fake._mav.signing.goodsig_count > 0


def test_an_unsigned_link_is_refused_with_a_reason():
    firmware = MocapEchoFirmware()

    async def scenario():
        async with FakeMavlinkVehicle(firmware, port=0, signing_key=KEY) as fake:
            link = await MavlinkLink.connect(fake.uri, **FAST)  # heartbeats are readable
            try:
                async with asyncio.timeout(3.0):
                    with pytest.raises(LinkError, match="no signing key") as refusal:
                        await link.arm()
                    with pytest.raises(LinkError, match="did not answer the upload"):
                        await link.upload(b"x" * 300, slot=0)
                return fake, str(refusal.value)
            finally:
                await link.close()

    fake, reason = run(scenario)
    assert "COMMAND_ACK" in reason
    assert fake.refused["COMMAND_LONG"] == FAST["command_attempts"]
    assert fake.refused["TUNNEL"] > 0 and fake.counters["refused_unsigned"] > 0
    assert firmware.commands == [] and firmware.app.upload_status(0) is None


def test_a_wrong_key_is_refused_both_ways():
    firmware = MocapEchoFirmware()

    async def scenario():
        async with FakeMavlinkVehicle(firmware, port=0, signing_key=KEY) as fake:
            with pytest.raises(LinkError, match="failed the signature check"):
                await MavlinkLink.connect(fake.uri, signing_key=bytes(32), connect_timeout=1.0)
            # a wrongly signed COMMAND_LONG straight from pymavlink gets no answer
            host, port = fake.uri.removeprefix("udpout://").split(":")
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                sock.bind(("127.0.0.1", 0))
                codec = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
                codec.signing.secret_key, codec.signing.sign_outgoing = b"\x01" * 32, True
                codec.signing.link_id, codec.signing.timestamp = 7, fake._mav.signing.timestamp
                command = mavlink.MAVLink_command_long_message(
                    1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
                )
                before = fake.counters["refused_bad_signature"]
                sock.sendto(command.pack(codec), (host, int(port)))
                await wait_until(lambda: fake.counters["refused_bad_signature"] > before, 2.0)
            return fake

    fake = run(scenario)
    assert fake.refused["COMMAND_LONG"] == 1 and firmware.commands == []
    assert fake.counters["commands"] == 0


def test_heartbeat_loss_is_detected_and_recovery_seen():
    async def scenario():
        async with (
            FakeMavlinkVehicle(MocapEchoFirmware(), port=0, heartbeat_rate=10.0) as fake,
            open_link(fake.uri, loss_timeout=0.3, **FAST) as link,
        ):
            assert not link.statistics().lost
            fake.blackout(1.0)
            await wait_until(lambda: link.statistics().lost, 2.0)
            await wait_until(lambda: not link.statistics().lost, 3.0)
            return link.statistics()

    statistics = run(scenario)
    assert statistics.losses == 1 and statistics.connected


def test_the_event_loop_keeps_ticking_during_an_upload(bundle_bytes):
    async def scenario():
        async with FakeMavlinkVehicle(MocapEchoFirmware(), port=0) as fake:
            link = await MavlinkLink.connect(fake.uri, upload_rate=300.0, **FAST)
            ticks: list[float] = []

            async def ticker():
                while True:
                    ticks.append(time.monotonic())
                    await asyncio.sleep(0.001)

            task = asyncio.create_task(ticker())
            try:
                report = await link.upload(bundle_bytes, slot=0)
            finally:
                task.cancel()
                await link.close()
            return report, np.diff(ticks)

    report, gaps = run(scenario)
    assert report.duration > 0.1  # paced: long enough to see blocking
    assert gaps.size > 20 and gaps.max() < 0.1  # generous: a blocking recv would take ≥ 0.1 s


def test_connecting_to_nothing_fails_quickly_with_a_link_error():
    async def scenario():
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.bind(("127.0.0.1", 0))
            port = sock.getsockname()[1]
            with pytest.raises(LinkError, match="no vehicle heartbeat"):
                await MavlinkLink.connect(f"udpout://127.0.0.1:{port}", connect_timeout=0.5)
        with pytest.raises(InputError):
            await MavlinkLink.connect("udp://127.0.0.1:19850")

    run(scenario)


def test_a_replayed_signed_command_is_refused():
    firmware = MocapEchoFirmware()

    async def scenario():
        async with FakeMavlinkVehicle(firmware, port=0, signing_key=KEY) as fake:
            host, port = fake.uri.removeprefix("udpout://").split(":")
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                sock.bind(("127.0.0.1", 0))
                codec = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
                codec.signing.secret_key, codec.signing.sign_outgoing = KEY, True
                codec.signing.link_id, codec.signing.timestamp = 9, fake._mav.signing.timestamp
                command = mavlink.MAVLink_command_long_message(
                    1, 1, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, 3.0, 0, 0, 0, 0
                )
                frame = bytes(command.pack(codec))
                sock.sendto(frame, (host, int(port)))
                await wait_until(lambda: len(firmware.commands) == 1, 2.0)
                sock.sendto(frame, (host, int(port)))  # the same bytes again: a replay
                await wait_until(lambda: fake.counters["refused_bad_signature"] == 1, 2.0)
            return fake

    fake = run(scenario)
    assert [command.kind for command in firmware.commands] == ["land"]
    assert fake.refused["COMMAND_LONG"] == 1


def test_the_fake_as_its_own_process_takes_a_signed_upload(bundle_bytes, tmp_path):
    key_file = tmp_path / "vehicle.key"
    key_file.write_bytes(KEY)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    command = [sys.executable, "-m", "sim_bridge.fake_mavlink", "--port", str(port)]
    process = subprocess.Popen(
        [*command, "--signing-key", str(key_file)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )

    async def scenario():
        uri = f"udpout://127.0.0.1:{port}"
        async with open_link(uri, signing_key=KEY, connect_timeout=15.0) as link:
            return await link.upload(bundle_bytes, slot=0)

    try:
        report = run(scenario)
    finally:
        process.terminate()
        process.wait(timeout=5)
    assert report.crc == zlib.crc32(bundle_bytes)


def test_a_signing_link_refuses_an_unsigned_vehicle_with_a_reason():
    async def scenario():
        async with FakeMavlinkVehicle(MocapEchoFirmware(), port=0) as fake:
            with pytest.raises(LinkError, match="unsigned vehicle messages refused"):
                await MavlinkLink.connect(fake.uri, signing_key=KEY, connect_timeout=1.0)
            async with open_link(fake.uri, signing_key=KEY, accept_unsigned=True, **FAST) as link:
                await link.arm()
            return fake

    fake = run(scenario)
    assert fake.armed


def test_the_link_tracks_a_skewed_vehicle_clock(bundle_bytes):
    firmware = MocapEchoFirmware()

    async def scenario():
        async with (
            FakeMavlinkVehicle(firmware, port=0, clock_skew=0.02) as fake,
            open_link(fake.uri, clock_interval=0.2, **FAST) as link,
        ):
            await wait_until(lambda: link.statistics().clock_skew != 0, 5.0)
            await asyncio.sleep(1.0)
            await link.upload(bundle_bytes, slot=0)
            at_time = time.monotonic() + 2.0
            await link.start(0, at_time)
            expected = fake.drone_time() + 2.0 * 1.02  # the vehicle clock runs 2 % fast
            return link.statistics(), expected

    statistics, expected = run(scenario)
    assert statistics.clock_skew == pytest.approx(0.02, abs=0.003)
    [(_, _, start_time)] = firmware.started
    assert start_time == pytest.approx(expected, abs=0.02)


def test_the_flying_slot_refuses_uploads_and_the_other_takes_the_replan(bundle_bytes):
    async def scenario():
        async with (
            FakeMavlinkVehicle(MocapEchoFirmware(), port=0) as fake,
            open_link(fake.uri, **FAST) as link,
        ):
            await link.upload(bundle_bytes, slot=0)
            await link.start(0, time.monotonic())  # flies at once
            with pytest.raises(LinkError, match="REFUSED"):
                await link.upload(bundle_bytes[::-1], slot=0)
            replan = await link.upload(bundle_bytes[:-1] + b"\x00", slot=1)
            await link.stop()  # motors off: slot 0 takes uploads again
            await link.upload(bundle_bytes[::-1], slot=0)
            return replan, fake.verified_crc(1), fake.verified_crc(0)

    replan, crc1, crc0 = run(scenario)
    assert replan.crc == crc1 and crc0 == zlib.crc32(bundle_bytes[::-1])
