"""The Crazyflie DroneLink against the fake drone through the radio model.

Every scenario runs under ``asyncio.timeout``, so a hang fails the test instead of blocking.
The link connects on a clean radio (cflib's udp driver does not resend its set-up requests),
then the radio is impaired. Run with ``-s`` to see the upload figures.
"""

import asyncio
import math
import socket
import subprocess
import sys
import time
import zlib

import numpy as np
import pytest
from link_fixtures import mission_bundle_bytes, run, wait_until

from drivers.crazyflie.commands import (
    VersionReply,
    VersionRequest,
    decode_command,
    encode_command,
)
from drivers.errors import InputError, LinkError
from drivers.link import open_link
from drivers.protocol.bundle import decode_bundle
from drivers.protocol.chunking import Status
from sim_bridge.fake_crazyflie import FakeCrazyflie
from sim_bridge.firmware_interface import MocapEchoFirmware
from sim_bridge.onboard_app import AppAnswer, AppEvent
from sim_bridge.radio import RadioConfig, RadioModel


@pytest.fixture(scope="module")
def bundle_bytes() -> bytes:
    """A 17 s mission bundle (plan 7)."""
    return mission_bundle_bytes(plan_id=7)


def connect(fake: FakeCrazyflie, tmp_path, **options):
    return open_link(fake.uri, cache_dir=tmp_path, **options)


def test_an_unknown_scheme_is_a_clear_error():
    async def scenario():
        for uri in ("mavlink://127.0.0.1:14550", "127.0.0.1:19850"):
            with pytest.raises(InputError, match=r"radio://, udp://"):
                async with open_link(uri):
                    pass

    run(scenario)


def test_a_17_s_bundle_survives_10_percent_bursty_loss_and_starts(bundle_bytes, tmp_path):
    firmware = MocapEchoFirmware()
    radio = RadioModel.create(seed=11)
    lossy = RadioConfig().with_bursty_loss(0.10, mean_burst=4.0)

    async def scenario():
        async with (
            FakeCrazyflie(firmware, radio, port=0) as fake,
            connect(fake, tmp_path) as link,
        ):
            radio.configure(lossy)
            report = await link.upload(bundle_bytes, slot=0)
            at_time = time.monotonic() + 0.5
            await link.start(0, at_time)
            offset = link.statistics().clock_offset
            return report, fake.verified_crc(0), at_time + offset

    report, verified, drone_start = run(scenario)
    print(
        f"\nupload of {report.size} bytes at 10 % bursty loss: {report.duration:.3f} s, "
        f"{report.packets} packets, {report.resent} resent; radio lost "
        f"{radio.uplink.counters.lost} up / {radio.downlink.counters.lost} down"
    )
    assert report.crc == zlib.crc32(bundle_bytes) == verified
    assert radio.uplink.counters.lost > 0 and report.resent > 0
    ((slot, started, start_time),) = firmware.started
    assert slot == 0 and started == decode_bundle(bundle_bytes)
    assert start_time == pytest.approx(drone_start, abs=0.2)


def test_a_bundle_verifies_through_bit_errors_that_pass_the_radio_check(bundle_bytes, tmp_path):
    """Every packet hit by a bit error (10⁻³ per bit) is delivered corrupted: each chunk's
    own check drops it, it is resent, and the bundle verifies and starts."""
    firmware = MocapEchoFirmware()
    radio = RadioModel.create(seed=12)
    noisy = RadioConfig(bit_error_rate=1e-3, undetected_errors=1.0)

    async def scenario():
        async with (
            FakeCrazyflie(firmware, radio, port=0) as fake,
            connect(fake, tmp_path) as link,
        ):
            radio.uplink.configure(noisy)
            report = await link.upload(bundle_bytes, slot=0)
            await link.start(0, time.monotonic() + 0.3)
            return report, fake.verified_crc(0), fake.counters["corrupted"]

    report, verified, corrupted = run(scenario)
    print(f"\nupload through 1e-3 bit errors: {report.duration:.3f} s, {corrupted} corrupted")
    assert report.crc == zlib.crc32(bundle_bytes) == verified
    assert corrupted > 0 and report.resent > 0
    ((slot, started, _),) = firmware.started
    assert slot == 0 and started == decode_bundle(bundle_bytes)


def test_an_incomplete_upload_is_refused_at_start(bundle_bytes, tmp_path):
    radio = RadioModel.create(seed=2)

    async def scenario():
        async with (
            FakeCrazyflie(MocapEchoFirmware(), radio, port=0) as fake,
            connect(fake, tmp_path, upload_timeout=0.6) as link,
        ):
            loop = asyncio.get_running_loop()
            radio.blackout(loop.time() + 0.1, 1.0)  # cuts the upload short
            with pytest.raises(LinkError, match="not verified"):
                await link.upload(bundle_bytes, slot=1)
            partial = fake.firmware.app.upload_status(1)
            await wait_until(lambda: not link.statistics().lost, 3.0)
            with pytest.raises(LinkError, match="NOT_VERIFIED"):
                await link.start(1, time.monotonic())
            with pytest.raises(LinkError, match="nothing was uploaded"):
                await link.start(0, time.monotonic())
            return partial

    assert run(scenario) is Status.RECEIVING


def test_verified_bytes_that_are_no_bundle_are_refused_at_start(tmp_path):
    firmware = MocapEchoFirmware()
    garbage = bytes(np.random.default_rng(3).integers(0, 256, 3000, dtype=np.uint8))

    async def scenario():
        async with FakeCrazyflie(firmware, port=0) as fake, connect(fake, tmp_path) as link:
            report = await link.upload(garbage, slot=1)
            with pytest.raises(LinkError, match="INVALID_BUNDLE"):
                await link.start(1, time.monotonic())
            return report, fake.verified_crc(1)

    report, verified = run(scenario)
    assert report.crc == verified == zlib.crc32(garbage)
    assert firmware.started == []


def test_a_one_second_radio_blackout_is_reported_and_nothing_hangs(tmp_path):
    radio = RadioModel.create(seed=4)

    async def scenario():
        async with (
            FakeCrazyflie(MocapEchoFirmware(), radio, port=0) as fake,
            connect(fake, tmp_path, command_timeout=0.4) as link,
        ):
            await link.upload(b"not a bundle", slot=0)
            before = link.statistics()
            radio.blackout(asyncio.get_running_loop().time(), 1.0)
            with pytest.raises(LinkError, match="no answer"):
                await link.start(0, time.monotonic())
            await wait_until(lambda: link.statistics().lost, 2.0)
            during = link.statistics()
            await wait_until(lambda: not link.statistics().lost, 3.0)
            samples = link.telemetry()
            async with asyncio.timeout(2.0):
                sample = await anext(samples)
            await samples.aclose()
            return before, during, link.statistics(), sample

    before, during, after, sample = run(scenario)
    assert not before.lost and before.losses == 0
    assert during.lost and during.silence > 0.5 and during.connected
    assert not after.lost and after.losses == 1
    assert np.all(np.isfinite(sample.position))


def test_streamed_poses_reach_the_fake_newest_first(tmp_path):
    firmware = MocapEchoFirmware()
    sent = 200

    async def scenario():
        async with FakeCrazyflie(firmware, port=0) as fake, connect(fake, tmp_path) as link:
            for i in range(sent):  # the exposure time is accepted; CRTP does not carry it
                exposure = time.monotonic() - 0.03
                link.send_pose("drone", [0.01 * i, 1.0, 2.0], [0.0, 0.0, 0.0, 1.0], exposure)
                link.send_pose("rod", [0.01 * i, 1.0, 1.5], [np.sin(0.1), 0.0, 0.0, np.cos(0.1)])
            newest = 0.01 * (sent - 1)
            await wait_until(lambda: firmware.position[0] == pytest.approx(newest), 2.0)
            await wait_until(
                lambda: (
                    link.statistics().poses_sent + link.statistics().poses_superseded == 2 * sent
                ),
                2.0,
            )
            samples = link.telemetry()
            async with asyncio.timeout(2.0):
                while True:  # the pose and the hook angles come in separate log blocks
                    sample = await anext(samples)
                    if sample.position[0] == pytest.approx(newest) and sample.hook_angles[0]:
                        break
            await samples.aclose()
            with pytest.raises(InputError):
                link.send_pose("payload", [0, 0, 0], [0, 0, 0, 1])
            for bad in (math.nan, math.inf):
                with pytest.raises(InputError, match="exposure time"):
                    link.send_pose("drone", [0, 0, 0], [0, 0, 0, 1], exposure_time=bad)
            return link.statistics(), sample

    stats, sample = run(scenario)
    assert stats.poses_sent + stats.poses_superseded == 2 * sent
    assert firmware.poses["drone"] >= 1 and firmware.poses["rod"] >= 1
    assert sample.position == pytest.approx([0.01 * (sent - 1), 1.0, 2.0])
    # the rod turned 0.2 rad about world x: α = 0.2 with q = [−cos α sin β, sin α, −cos α cos β]
    assert sample.hook_angles == pytest.approx([0.2, 0.0], abs=1e-6)


def test_arm_takeoff_land_and_stop_reach_the_firmware(tmp_path):
    firmware = MocapEchoFirmware()

    async def scenario():
        async with FakeCrazyflie(firmware, port=0) as fake, connect(fake, tmp_path) as link:
            await link.arm()
            await wait_until(lambda: firmware.state == 1, 2.0)
            await link.takeoff(1.0, duration=2.0)
            await wait_until(lambda: firmware.state == 2, 2.0)
            await link.land()
            await wait_until(lambda: firmware.state == 4, 2.0)
            await link.stop()
            await wait_until(lambda: firmware.state == 5, 2.0)
            samples = link.telemetry()
            async with asyncio.timeout(2.0):
                while (await anext(samples)).mission_state != 5:
                    pass
            await samples.aclose()
            return fake.counters

    counters = run(scenario)
    kinds = {command.kind for command in firmware.commands}
    assert kinds == {"arm", "takeoff", "land", "stop"} and counters["unhandled"] == 0
    takeoff = next(command for command in firmware.commands if command.kind == "takeoff")
    assert (takeoff.height, takeoff.duration, takeoff.yaw) == (1.0, 2.0, None)
    assert {kind: counters[f"command {kind}"] for kind in kinds} == dict.fromkeys(kinds, 3)


def test_the_mission_app_says_its_versions_and_other_versions_are_refused(tmp_path):
    request, reply = VersionRequest(9), VersionReply(9, 1, 2, 3, 2)
    assert decode_command(encode_command(request), from_drone=False) == request
    assert decode_command(encode_command(reply), from_drone=True) == reply

    class OlderApp(MocapEchoFirmware):
        """Once ``older`` is set, an app that says it decodes bundle format 2."""

        older = False

        def on_app(self, packet, time):
            answer = super().on_app(packet, time)
            if self.older and answer.event is AppEvent.VERSION:
                return AppAnswer(answer.event, answer.reply[:4] + b"\x02" + answer.reply[5:])
            return answer

    firmware = OlderApp()

    async def scenario():
        async with (
            FakeCrazyflie(firmware, port=0) as fake,
            connect(fake, tmp_path) as link,
        ):
            said = await link.identify()
            firmware.older = True
            with pytest.raises(LinkError, match="bundle format 2, 2 slots; this station needs"):
                await link.identify()
            return said, fake.counters["command arm"]

    said, armed = run(scenario)
    assert said == "hookgrasp app: commands v1, upload protocol v2, bundle format 4, 2 slots"
    assert armed == 0


def test_the_flying_slot_refuses_uploads_and_the_other_takes_the_replan(bundle_bytes, tmp_path):
    firmware = MocapEchoFirmware()

    async def scenario():
        async with (
            FakeCrazyflie(firmware, port=0) as fake,
            connect(fake, tmp_path) as link,
        ):
            await link.upload(bundle_bytes, slot=0)
            await link.start(0, time.monotonic())  # flies at once
            with pytest.raises(LinkError, match="REFUSED"):
                await link.upload(bundle_bytes[::-1], slot=0)
            replan = await link.upload(bundle_bytes, slot=1)
            await link.start(1, time.monotonic() + 2.0)
            return replan, fake.verified_crc(0), fake.verified_crc(1)

    replan, first, second = run(scenario)
    assert first == second == replan.crc == zlib.crc32(bundle_bytes)
    assert [slot for slot, _, _ in firmware.started] == [0, 1]


def test_an_upload_into_a_slot_waiting_for_its_start_cancels_that_start(bundle_bytes, tmp_path):
    firmware = MocapEchoFirmware()

    async def scenario():
        async with (
            FakeCrazyflie(firmware, port=0) as fake,
            connect(fake, tmp_path) as link,
        ):
            await link.upload(bundle_bytes, slot=0)
            await link.start(0, time.monotonic())
            await link.upload(bundle_bytes, slot=1)
            await link.start(1, time.monotonic() + 30.0)  # waits for its start
            replacement = await link.upload(bundle_bytes[::-1], slot=1)
            return replacement, fake.verified_crc(1), fake.drone_time()

    replacement, crc, now = run(scenario)
    assert crc == replacement.crc == zlib.crc32(bundle_bytes[::-1])
    assert firmware.flying_slot(now + 60.0) == 0  # slot 1's start was cancelled


def test_connecting_to_nothing_fails_with_a_link_error(tmp_path):
    async def scenario():
        async with FakeCrazyflie(MocapEchoFirmware(), port=0) as fake:
            uri = fake.uri  # a port that was just freed
        with pytest.raises(LinkError, match="could not connect after 2 attempts"):
            async with open_link(uri, cache_dir=tmp_path, attempts=2, connect_timeout=0.5):
                pass

    run(scenario)


def test_when_the_drone_goes_away_the_link_says_so_and_streams_end(tmp_path):
    async def scenario():
        fake = FakeCrazyflie(MocapEchoFirmware(), port=0)
        async with fake, connect(fake, tmp_path) as link:
            samples = link.telemetry()
            await anext(samples)
            fake.close()
            async for _ in samples:  # ends once cflib reports the link dead
                pass
            with pytest.raises(LinkError, match="closed"):
                await link.upload(b"late", slot=0)
            return link.statistics()

    assert not run(scenario).connected


def test_the_fake_as_its_own_process_takes_an_upload(bundle_bytes, tmp_path):
    """``python -m sim_bridge.fake_crazyflie`` with a slow radio, reached over loopback.

    No loss from the start: cflib's udp driver would not resend its connection set-up.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    command = [sys.executable, "-m", "sim_bridge.fake_crazyflie", "--port", str(port)]
    command += ["--radio-latency", "0.01", "--radio-rate", "300"]
    process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
    try:
        assert "fake crazyflie on" in process.stderr.readline()

        async def scenario():
            async with open_link(f"udp://127.0.0.1:{port}", cache_dir=tmp_path) as link:
                return await link.upload(bundle_bytes, slot=0)

        assert run(scenario).crc == zlib.crc32(bundle_bytes)
    finally:
        process.terminate()
        process.wait(timeout=5)


def test_the_link_tracks_a_skewed_drone_clock_and_starts_on_it(bundle_bytes, tmp_path):
    """The drone clock runs 1.18 % fast (the firmware's old ``usecTimestamp`` error)."""
    skew, firmware = 0.0118, MocapEchoFirmware()

    async def scenario():
        async with (
            FakeCrazyflie(firmware, port=0, clock_skew=skew) as fake,
            connect(fake, tmp_path, clock_interval=0.1) as link,
        ):
            await link.upload(bundle_bytes, slot=0)
            await wait_until(lambda: link.statistics().clock_skew != 0, 5.0)
            await asyncio.sleep(0.5)  # a longer baseline for the fit
            now, drone_now = time.monotonic(), fake.drone_time()
            await link.start(0, now + 1.0)
            return link.statistics(), drone_now + 1.0 * (1 + skew)

    stats, truth = run(scenario)
    ((_, _, start_time),) = firmware.started
    print(f"\nskew {stats.clock_skew:.5f} (true {skew}), start {start_time - truth:+.4f} s off")
    assert stats.clock_skew == pytest.approx(skew, abs=3e-3)
    assert start_time == pytest.approx(truth, abs=0.05)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_log_values_are_dropped_and_every_sample_stays_finite(bad, tmp_path):
    """The firmware logs a NaN or infinite hook angle (state block) and x (pose block): the
    angle keeps its last finite value, a pose block holding one makes no sample, and each
    dropped value is counted; once x is finite again the samples carry it."""
    firmware = MocapEchoFirmware()
    firmware.hook_angles = (0.25, -0.5)
    firmware.position = np.array([0.5, -0.25, 1.0])

    async def scenario():
        async with FakeCrazyflie(firmware, port=0) as fake, connect(fake, tmp_path) as link:
            samples = link.telemetry()
            while (await anext(samples)).hook_angles[0] != 0.25:
                pass
            firmware.hook_angles = (bad, -0.5)
            firmware.position = np.array([bad, -0.25, 1.0])
            await wait_until(lambda: min(link.refused["pose"], link.refused["state"]) >= 3, 2.0)
            firmware.position = np.array([0.75, -0.25, 1.0])
            received = [await anext(samples)]
            while received[-1].position[0] != 0.75:
                received.append(await anext(samples))
            await samples.aclose()
            return received

    received = run(scenario)
    for sample in received:
        assert np.all(np.isfinite(sample.position)) and np.all(np.isfinite(sample.hook_angles))
    assert received[-1].hook_angles.tolist() == [0.25, -0.5]
