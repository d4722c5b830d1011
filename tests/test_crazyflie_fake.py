"""Unmodified cflib against the fake Crazyflie over udp://: scan, connect, TOCs, params, logs.

The fake runs on this test's event loop; cflib's blocking calls run in worker threads, its
callbacks on its own threads, as they would against a real drone.
"""

import asyncio
import contextlib
import logging
import struct
import threading
import zlib
from collections import Counter

import cflib.crtp
import numpy as np
import pytest
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig

from drivers.crazyflie.commands import (
    StartReply,
    StartRequest,
    TimeReply,
    TimeRequest,
    decode_command,
    encode_command,
    is_command,
)
from drivers.protocol.chunk_sender import ChunkSender
from drivers.protocol.chunking import (
    CRTP_FRAMING,
    Query,
    Status,
    decode_packet,
    encode_packet,
)
from drivers.protocol.crtp_pose import encode_external_pose
from drivers.protocol.start import StartStatus
from groundstation.model.dynamics import HookedQuadrotor
from sim_bridge.crtp import CrtpPacket, Port, encode_crtp
from sim_bridge.crtp_log_param import LOG_TOC, PARAM_TOC
from sim_bridge.fake_crazyflie import FakeCrazyflie
from sim_bridge.firmware import DroneFirmware, Mode
from sim_bridge.firmware_interface import MocapEchoFirmware
from sim_bridge.radio import RadioConfig, RadioModel

TIMEOUT = 10.0


def run(coroutine):
    return asyncio.run(asyncio.wait_for(coroutine, TIMEOUT))


@contextlib.asynccontextmanager
async def connected_cflib(fake: FakeCrazyflie, tmp_path):
    """A cflib Crazyflie, fully connected (all parameter values read) to ``fake``."""
    if not cflib.crtp.CLASSES:
        cflib.crtp.init_drivers()
    cf = Crazyflie(rw_cache=str(tmp_path))
    done, failure = threading.Event(), []
    cf.fully_connected.add_callback(lambda uri: done.set())
    cf.connection_failed.add_callback(lambda uri, why: (failure.append(why), done.set()))
    await asyncio.to_thread(cf.open_link, fake.uri)
    try:
        assert await asyncio.to_thread(done.wait, 5.0), "cflib did not finish connecting"
        assert not failure, failure
        yield cf
    finally:
        await asyncio.to_thread(cf.close_link)


def test_cflib_scan_finds_the_fake_on_the_scanned_ports():
    async def scenario():
        for port in range(19859, 19849, -1):  # high end first: others default to 19850
            with contextlib.suppress(OSError):
                async with FakeCrazyflie(MocapEchoFirmware(), port=port) as fake:
                    if not cflib.crtp.CLASSES:
                        cflib.crtp.init_drivers()
                    found = await asyncio.to_thread(cflib.crtp.scan_interfaces)
                    return fake.uri, [uri for uri, _ in found]
        pytest.skip("every port 19850–19859 is taken")

    uri, found = run(scenario())
    assert uri in found


def test_cflib_connects_and_downloads_both_tocs(tmp_path):
    async def scenario():
        async with (
            FakeCrazyflie(MocapEchoFirmware(), port=0) as fake,
            connected_cflib(fake, tmp_path) as cf,
        ):
            log_names = {
                f"{group}.{name}" for group, names in cf.log.toc.toc.items() for name in names
            }
            return log_names, cf.param.values, cf.platform.get_protocol_version()

    log_names, values, version = run(scenario())
    assert log_names == {entry.full_name for entry in LOG_TOC}
    for entry in PARAM_TOC:
        assert float(values[entry.group][entry.name]) == pytest.approx(entry.value)
    assert version >= 4


def test_a_parameter_is_written_read_back_and_reaches_the_firmware(tmp_path):
    firmware = MocapEchoFirmware()

    async def scenario():
        async with FakeCrazyflie(firmware, port=0) as fake, connected_cflib(fake, tmp_path) as cf:
            updated = threading.Event()
            cf.param.add_update_callback(
                group="Lqr2", name="payload_mass", cb=lambda name, value: updated.set()
            )
            await asyncio.to_thread(cf.param.set_value, "Lqr2.payload_mass", 0.096)
            assert await asyncio.to_thread(updated.wait, 5.0)
            with pytest.raises(AttributeError):
                cf.param.set_value("mission.slots", 3)  # read-only
            return cf.param.values["Lqr2"]["payload_mass"], fake.params

    value, params = run(scenario())
    assert float(value) == pytest.approx(0.096)
    assert firmware.params["Lqr2.payload_mass"] == pytest.approx(0.096)
    assert params["mission.slots"] == 2


def test_a_log_block_streams_the_external_pose_it_received(tmp_path):
    firmware = MocapEchoFirmware()
    position, quaternion = (0.5, -1.25, 1.5), (0.0, 0.0, np.sin(0.25), np.cos(0.25))

    async def scenario():
        async with FakeCrazyflie(firmware, port=0) as fake, connected_cflib(fake, tmp_path) as cf:
            samples, enough = [], threading.Event()

            def on_data(stamp, data, config):
                samples.append((stamp, data))
                if len(samples) >= 10:
                    enough.set()

            config = LogConfig("pose", 10)
            for name in ("stateEstimate.x", "stateEstimate.y", "stateEstimate.yaw"):
                config.add_variable(name)
            config.add_variable("mission.state")
            cf.log.add_config(config)
            config.data_received_cb.add_callback(on_data)
            cf.extpos.send_extpose(*position, *quaternion)
            await asyncio.sleep(0.1)
            await asyncio.to_thread(config.start)
            assert await asyncio.to_thread(enough.wait, 5.0)
            await asyncio.to_thread(config.stop)
            return samples

    samples = run(scenario())
    stamps = [stamp for stamp, _ in samples]
    assert stamps == sorted(stamps) and stamps[-1] > stamps[0]
    _, last = samples[-1]
    assert last["stateEstimate.x"] == pytest.approx(0.5)
    assert last["stateEstimate.y"] == pytest.approx(-1.25)
    assert last["stateEstimate.yaw"] == pytest.approx(0.5, abs=1e-6)
    assert firmware.poses["drone"] == 1


def test_app_channel_goes_both_ways_and_a_corrupted_chunk_is_dropped_until_resent(tmp_path):
    """A chunk with one byte flipped in transit fails its check: START is refused until the
    chunk comes again intact."""
    blob = bytes(np.random.default_rng(5).integers(0, 256, 600, dtype=np.uint8))

    async def scenario():
        async with (
            FakeCrazyflie(MocapEchoFirmware(), port=0) as fake,
            connected_cflib(fake, tmp_path) as cf,
        ):
            replies: asyncio.Queue[bytes] = asyncio.Queue()
            loop = asyncio.get_running_loop()
            cf.appchannel.packet_received.add_callback(
                lambda data: loop.call_soon_threadsafe(replies.put_nowait, bytes(data))
            )

            async def ask(data: bytes):
                """Send ``data``; the next reply of its layer (an ACK or a command reply)."""
                cf.appchannel.send_packet(data)
                while True:
                    reply = await replies.get()
                    if is_command(reply) == is_command(data):
                        if is_command(data):
                            return decode_command(reply, from_drone=True)
                        return decode_packet(reply, CRTP_FRAMING)

            clock = await ask(encode_command(TimeRequest(7)))
            sender = ChunkSender(blob, slot=1, tag=3, framing=CRTP_FRAMING)
            await ask(sender.poll(0.0)[0])  # BEGIN, acknowledged
            corrupted = bytearray(sender.data_packet(5))
            corrupted[10] ^= 0x40
            for seq in range(sender.chunk_count):
                cf.appchannel.send_packet(bytes(corrupted) if seq == 5 else sender.data_packet(seq))
                await asyncio.sleep(0.003)
            await asyncio.sleep(0.1)
            while not replies.empty():
                replies.get_nowait()
            gap = await ask(encode_packet(Query(1, 3), CRTP_FRAMING))
            refused = await ask(encode_command(StartRequest(8, 1, zlib.crc32(blob), 0)))
            healed = await ask(sender.data_packet(5))
            return clock, gap, refused, healed, fake.counters["corrupted"], fake.verified_crc(1)

    clock, gap, refused, healed, corrupted, verified = run(scenario())
    assert clock == TimeReply(7, clock.drone_time_us) and clock.drone_time_us > 0
    assert (gap.status, gap.next_missing, corrupted) == (Status.RECEIVING, 5, 1)
    assert refused == StartReply(8, StartStatus.NOT_VERIFIED, "upload not verified")
    assert healed.status is Status.VERIFIED and verified == zlib.crc32(blob)


def test_echo_gives_cflib_its_latency_and_null_packets_are_answered(tmp_path):
    async def scenario():
        async with FakeCrazyflie(MocapEchoFirmware(), port=0) as fake:
            async with connected_cflib(fake, tmp_path) as cf:
                latencies, got = [], threading.Event()
                cf.link_statistics.latency_updated.add_callback(
                    lambda value: (latencies.append(value), got.set())
                )
                assert await asyncio.to_thread(got.wait, 3.0)
            loop = asyncio.get_running_loop()
            answer = loop.create_future()

            class Probe(asyncio.DatagramProtocol):
                def datagram_received(self, data, addr):
                    answer.set_result(data)

            transport, _ = await loop.create_datagram_endpoint(Probe, remote_addr=fake.address)
            transport.sendto(b"\xff")
            try:
                return latencies, await asyncio.wait_for(answer, 2.0), fake.counters
            finally:
                transport.close()

    latencies, null_answer, counters = run(scenario())
    assert all(0 < value < 1000 for value in latencies)
    assert null_answer == b"\xff"
    assert counters["malformed"] == 0


def test_the_rod_pose_arrives_on_the_app_port_and_is_rate_gated(tmp_path):
    firmware = MocapEchoFirmware()

    async def scenario():
        async with FakeCrazyflie(firmware, port=0) as fake, connected_cflib(fake, tmp_path) as cf:
            from cflib.crtp.crtpstack import CRTPPacket

            packet = CRTPPacket()
            packet.set_header(1, 1)
            packet.data = struct.pack("<7f", 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
            for _ in range(2):  # back to back: the second falls inside the 16 ms gate
                cf.send_packet(packet)
            await asyncio.sleep(0.1)
            cf.send_packet(packet)
            await asyncio.sleep(0.1)
            return fake.counters

    counters = run(scenario())
    assert firmware.poses["rod"] == counters["pose_rod"] == 2
    assert counters["rod_gated"] == 1
    assert firmware.hook_angles == pytest.approx((0.0, 0.0))


def test_garbage_datagrams_are_counted_and_the_fake_keeps_serving(tmp_path):
    """Seeded random datagrams on every port: no exception escapes; cflib still connects."""
    rng = np.random.default_rng(21)
    errors = []

    async def scenario():
        loop = asyncio.get_running_loop()
        loop.set_exception_handler(lambda loop, context: errors.append(context))
        wide_open = RadioModel.create(RadioConfig(rate=1e6, latency=0.0, queue_limit=10**6))
        async with FakeCrazyflie(MocapEchoFirmware(), wide_open, port=0) as fake:
            transport, _ = await loop.create_datagram_endpoint(
                asyncio.DatagramProtocol, remote_addr=fake.address
            )
            for _ in range(3000):
                size = int(rng.integers(0, 40))
                transport.sendto(rng.integers(0, 256, size, dtype=np.uint8).tobytes())
                await asyncio.sleep(0)
            await asyncio.sleep(0.2)
            transport.close()
            async with connected_cflib(fake, tmp_path) as cf:
                return fake.counters, len(cf.log.toc.toc)

    counters, groups = run(scenario())
    assert errors == []
    # all got through the radio; upload packets with a bad check count as corrupted
    assert counters["received"] + counters["malformed"] + counters["corrupted"] >= 3000
    assert counters["malformed"] > 0 and counters["unhandled"] > 0
    assert groups == len({entry.group for entry in LOG_TOC})


# -- numbers from outside that are not finite (or absurd) never reach the firmware -----------

NAN, INF = float("nan"), float("inf")
MODEL = HookedQuadrotor()


def crtp(port: int, channel: int, payload: bytes) -> bytes:
    return encode_crtp(CrtpPacket(port, channel, payload))


def external_position(x: float, y: float, z: float) -> bytes:
    """The legacy 12-byte external position (LOCALIZATION channel 0)."""
    return crtp(Port.LOCALIZATION, 0, struct.pack("<3f", x, y, z))


def external_pose(position, quaternion=(0.0, 0.0, 0.0, 1.0)) -> bytes:
    return crtp(Port.LOCALIZATION, 1, encode_external_pose(position, quaternion))


def takeoff(height: float, yaw: float, duration: float, current_yaw: bool = False) -> bytes:
    return crtp(
        Port.SETPOINT_HL, 0, struct.pack("<BBff?f", 7, 0, height, yaw, current_yaw, duration)
    )


def land(height: float, yaw: float, duration: float) -> bytes:
    return crtp(Port.SETPOINT_HL, 0, struct.pack("<BBff?f", 8, 0, height, yaw, True, duration))


def goto(x: float, y: float, z: float, yaw: float, duration: float) -> bytes:
    return crtp(Port.SETPOINT_HL, 0, struct.pack("<BBBfffff", 4, 0, False, x, y, z, yaw, duration))


def finite(*values) -> bool:
    return all(np.all(np.isfinite(np.asarray(value, dtype=float))) for value in values)


@pytest.mark.parametrize("bad", [NAN, INF, -INF, 1e30])
def test_a_legacy_position_not_finite_or_absurd_is_dropped_and_the_next_good_one_works(bad, caplog):
    """The 12-byte external position went to the estimator unchecked: a NaN poisoned the
    estimate and refreshed the pose watchdog's last pose."""
    firmware = DroneFirmware(MODEL)

    async def scenario():
        async with FakeCrazyflie(firmware, port=0) as fake:
            fake.handle_datagram(external_pose((0.5, -0.25, 1.0)))
            firmware.tick(fake.drone_time())
            seen = firmware.last_pose
            await asyncio.sleep(0.005)
            for packet in (external_position(0.5, bad, 1.0), external_position(bad, 0.0, 0.0)):
                fake.handle_datagram(packet)
            firmware.tick(fake.drone_time())
            dropped = firmware.estimator.state(), firmware.last_pose, Counter(fake.counters)
            fake.handle_datagram(external_position(0.5, -0.25, 1.0))
            return seen, dropped, firmware.last_pose, fake.counters

    with caplog.at_level(logging.WARNING, logger="sim_bridge.fake_crazyflie"):
        seen, (state, last_pose, counters), healed, after = run(scenario())
    assert finite(state) and state[0:3] == pytest.approx([0.5, -0.25, 1.0], abs=0.01)
    assert last_pose == seen  # the watchdog did not see a pose
    assert (counters["malformed"], counters["pose_drone"]) == (2, 1)
    assert len([r for r in caplog.records if "malformed" in r.getMessage()]) == 1  # once
    assert healed > seen and after["pose_drone"] == 2 and finite(firmware.estimator.state())


def test_an_external_or_rod_pose_beyond_any_arena_is_dropped_and_the_next_good_one_works():
    """Both poses' decoders refuse numbers that are not finite; a finite one far beyond any
    arena is refused by the fake (and a dropped rod pose does not use up the 16 ms gate)."""
    firmware = MocapEchoFirmware()
    rod = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)

    async def scenario():
        async with FakeCrazyflie(firmware, port=0) as fake:
            fake.handle_datagram(external_pose((1e30, 0.0, 1.0)))
            fake.handle_datagram(crtp(Port.APP, 1, struct.pack("<7f", 0.0, -5e3, *rod[2:])))
            dropped = Counter(fake.counters), firmware.position.copy()
            fake.handle_datagram(external_pose((0.5, -0.25, 1.0)))
            fake.handle_datagram(crtp(Port.APP, 1, struct.pack("<7f", *rod)))
            return dropped, fake.counters

    (counters, position), after = run(scenario())
    assert counters["malformed"] == 2 and counters["pose_drone"] == counters["pose_rod"] == 0
    assert position == pytest.approx([0.0, 0.0, 0.0])
    assert firmware.position == pytest.approx([0.5, -0.25, 1.0])
    assert firmware.poses == {"drone": 1, "rod": 1} and after["rod_gated"] == 0


def test_a_take_off_go_to_or_land_not_finite_is_dropped_and_the_next_good_one_works():
    """High-level commands reached the firmware unchecked: a NaN take-off height or yaw
    went into the supervisor's set point."""
    firmware = DroneFirmware(MODEL)
    bad_takeoffs = [
        takeoff(NAN, 0.0, 1.0),
        takeoff(1.0, NAN, 1.0),
        takeoff(1.0, 0.0, NAN),
        takeoff(INF, 0.0, 1.0),
        takeoff(1.0, -INF, 1.0),
        takeoff(1.0, 0.0, INF),
        takeoff(1.0, 0.0, 0.0),
        takeoff(1.0, 0.0, -1.0),
        takeoff(1e30, 0.0, 1.0),
        takeoff(1.0, NAN, 1.0, current_yaw=True),  # a yaw not used is still a bad number
    ]
    bad_gotos = [
        goto(NAN, 0.0, 1.0, 0.3, 1.0),
        goto(0.5, 0.0, INF, 0.3, 1.0),
        goto(0.5, 0.0, 1.0, NAN, 1.0),
        goto(0.5, 0.0, 1.0, 0.3, NAN),
        goto(0.5, 0.0, 1.0, 0.3, 0.0),
        goto(-1e30, 0.0, 1.0, 0.3, 1.0),
    ]
    bad_lands = [land(NAN, 0.0, 3.0), land(0.0, INF, 3.0), land(0.0, 0.0, NAN), land(0.0, 0, 0)]

    async def scenario():
        async with FakeCrazyflie(firmware, port=0) as fake:
            steps = []

            def step(packets):
                for packet in packets:
                    fake.handle_datagram(packet)
                firmware.tick(fake.drone_time())
                supervisor = firmware.supervisor
                steps.append(
                    (
                        firmware.mode,
                        fake.counters["commands"],
                        fake.counters["malformed"],
                        finite(supervisor.setpoint, supervisor.yaw, firmware.input),
                    )
                )

            fake.handle_datagram(external_pose((0.0, 0.0, 0.1)))
            firmware.tick(fake.drone_time())
            step(bad_takeoffs)
            step([takeoff(1.0, 0.0, 1.0)])
            step(bad_gotos)
            step([goto(0.5, 0.0, 1.0, 0.3, 1.0)])
            yaw = firmware.supervisor.yaw
            step(bad_lands)
            step([land(0.0, 0.0, 3.0)])
            return steps, yaw, fake.counters

    steps, yaw, counters = run(scenario())
    n_takeoffs, n_gotos, n_lands = len(bad_takeoffs), len(bad_gotos), len(bad_lands)
    assert steps == [
        (Mode.OFF, 0, n_takeoffs, True),
        (Mode.HOVER, 1, n_takeoffs, True),
        (Mode.HOVER, 1, n_takeoffs + n_gotos, True),
        (Mode.HOVER, 2, n_takeoffs + n_gotos, True),
        (Mode.HOVER, 2, n_takeoffs + n_gotos + n_lands, True),
        (Mode.LANDED, 3, n_takeoffs + n_gotos + n_lands, True),  # the estimate is low: cut
    ]
    assert yaw == pytest.approx(0.3)  # the good go-to's
    assert counters["unhandled"] == 0


def test_a_float_parameter_written_not_finite_keeps_its_value_and_the_reply_says_so():
    firmware = MocapEchoFirmware()
    ident = next(i for i, e in enumerate(PARAM_TOC) if e.full_name == "Lqr2.payload_mass")

    async def scenario():
        loop = asyncio.get_running_loop()
        replies: asyncio.Queue[bytes] = asyncio.Queue()

        class Station(asyncio.DatagramProtocol):
            def datagram_received(self, data, addr):
                replies.put_nowait(data)

        async with FakeCrazyflie(firmware, port=0) as fake:
            transport, _ = await loop.create_datagram_endpoint(Station, local_addr=("127.0.0.1", 0))
            station = transport.get_extra_info("sockname")
            answers = []
            try:
                for value in (NAN, INF, 0.096):
                    write = crtp(Port.PARAM, 2, struct.pack("<Hf", ident, value))
                    fake.handle_datagram(write, station)
                    answers.append(await asyncio.wait_for(replies.get(), 2.0))
            finally:
                transport.close()
            return answers, dict(fake.params), fake.counters

    answers, params, counters = run(scenario())
    kept, healed = crtp(Port.PARAM, 2, struct.pack("<Hf", ident, 0.02)), struct.pack("<f", 0.096)
    assert answers[:2] == [kept, kept] and answers[2][-4:] == healed
    assert counters["malformed"] == 2
    assert params["Lqr2.payload_mass"] == pytest.approx(0.096)
    assert list(firmware.params) == ["Lqr2.payload_mass"]  # only the good write reached it
