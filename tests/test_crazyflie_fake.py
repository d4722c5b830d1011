"""Unmodified cflib against the fake Crazyflie over udp://: scan, connect, TOCs, params, logs.

The fake runs on this test's event loop; cflib's blocking calls run in worker threads, its
callbacks on its own threads, as they would against a real drone.
"""

import asyncio
import contextlib
import struct
import threading
import zlib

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
from drivers.protocol.start import StartStatus
from sim_bridge.crtp_log_param import LOG_TOC, PARAM_TOC
from sim_bridge.fake_crazyflie import FakeCrazyflie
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
