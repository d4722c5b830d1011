"""Hostile MAVLink input: non-finite numbers, forged signatures, unknown ids (issue 14).

The fake vehicle is fed datagrams through ``datagram_received`` with a transport that only
records what it sends (or straight into ``handle_datagram``); the station's codec and
telemetry are fed frames and messages directly. Two tests run the real link against the
fake on loopback: forged frames move none of the station's link state, and non-finite
telemetry from the vehicle spoils none of the station's later samples.
"""

import asyncio
import math
import socket

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from link_fixtures import run, wait_until
from pymavlink.dialects.v20 import common as mavlink
from test_mavlink_link import FAST

from drivers.link import open_link
from drivers.mavlink.protocol import HOOK_ALPHA, MISSION_STATE, START_PLAN
from drivers.mavlink.signing import SigningCodec
from drivers.mavlink.telemetry import TelemetryAssembler
from drivers.protocol.start import StartStatus
from sim_bridge.fake_mavlink import FakeMavlinkVehicle
from sim_bridge.firmware_interface import MocapEchoFirmware

KEY = bytes(range(32))
NOW = 300_000_000_000  # a signing timestamp [10 µs] of 2024
FAR_FUTURE = 2**48 - 1  # the largest signing timestamp
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
BAD = [math.nan, math.inf, -math.inf]
STATION, FORGER = ("127.0.0.1", 40_000), ("127.0.0.1", 40_001)
VEHICLE = (1, mavlink.MAV_COMP_ID_AUTOPILOT1, 0)
"""The fake vehicle's system, component and signing link id."""
GROUND = (255, 190, 1)
"""The test station's system, component and signing link id."""


def codec(
    key: bytes | None = None, timestamp: int = NOW, stream: tuple[int, int, int] = GROUND
) -> mavlink.MAVLink:
    system, component, link_id = stream
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = timestamp
    return mav


def command(mav, number: int, *params: float) -> bytes:
    params = (*params, *[0.0] * (7 - len(params)))
    message = mavlink.MAVLink_command_long_message(1, 1, number, 0, *params)
    return bytes(message.pack(mav))


def unknown_frame(
    message_id: int = 0xABCDE, stream: tuple[int, int, int] = GROUND, stamp: int | None = None
) -> bytes:
    """A MAVLink 2 frame of an id no dialect knows; with ``stamp``, a forged signature."""
    system, component, link_id = stream
    payload = b"\x01\x02\x03"
    flags = mavlink.MAVLINK_IFLAG_SIGNED if stamp is not None else 0
    header = bytes([0xFD, len(payload), flags, 0, 7, system, component])
    frame = header + message_id.to_bytes(3, "little") + payload + b"\x00\x00"
    if stamp is None:
        return frame
    return frame + bytes([link_id]) + stamp.to_bytes(6, "little") + bytes(6)


def forged_frames(stream: tuple[int, int, int]) -> dict[str, bytes]:
    """Frames posing as ``stream`` that no holder of the key sent."""
    unsigned, forger = codec(stream=stream), codec(bytes(32), FAR_FUTURE, stream)
    heartbeat = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, 0, 0, 0, 4, 3)
    radio = mavlink.MAVLink_radio_status_message(0, 0, 0, 0, 0, 0, 0)
    return {
        "unsigned HEARTBEAT": bytes(heartbeat.pack(unsigned)),
        "wrongly signed HEARTBEAT": bytes(heartbeat.pack(forger)),
        "MAVLink 1 HEARTBEAT": bytes(heartbeat.pack(unsigned, force_mavlink1=True)),
        "unsigned RADIO_STATUS": bytes(radio.pack(unsigned)),
        "unsigned unknown id": unknown_frame(stream=stream),
        "wrongly signed unknown id": unknown_frame(stream=stream, stamp=FAR_FUTURE),
    }


class Wire:
    """A datagram transport that records what is sent and where, and delivers nothing."""

    def __init__(self) -> None:
        self.sent: list[tuple[bytes, tuple]] = []

    def sendto(self, data: bytes, addr: tuple) -> None:
        self.sent.append((bytes(data), addr))

    def is_closing(self) -> bool:
        return False

    def close(self) -> None:
        pass


def on_wire(fake: FakeMavlinkVehicle) -> Wire:
    wire = Wire()
    fake.connection_made(wire)
    return wire


def acks(wire: Wire) -> list[tuple[int, int]]:
    """(command, result) of each COMMAND_ACK sent, in order."""
    messages = mavlink.MAVLink(None).parse_buffer(b"".join(data for data, _ in wire.sent))
    return [(m.command, m.result) for m in messages or () if m.get_type() == "COMMAND_ACK"]


def signed_fake() -> FakeMavlinkVehicle:
    fake = FakeMavlinkVehicle(MocapEchoFirmware(), port=0, signing_key=KEY)
    fake._mav.signing.timestamp = NOW
    return fake


@pytest.mark.parametrize("bad", BAD)
@pytest.mark.parametrize("where", [0, 1])
def test_a_non_finite_arm_parameter_is_refused_and_the_next_arm_in_the_datagram_runs(bad, where):
    fake = FakeMavlinkVehicle(MocapEchoFirmware(), port=0)
    mav = codec()
    params = [1.0, 0.0]
    params[where] = bad
    fake.handle_datagram(command(mav, ARM, *params) + command(mav, ARM, 1.0))
    assert fake.counters["commands"] == 2
    assert fake.armed


@pytest.mark.parametrize("bad", BAD)
def test_an_unreadable_start_is_denied_and_the_arm_after_it_runs(bad):
    fake = FakeMavlinkVehicle(MocapEchoFirmware(), port=0)
    wire = on_wire(fake)
    mav = codec()
    fake.datagram_received(command(mav, START_PLAN, bad) + command(mav, ARM, 1.0), STATION)
    assert acks(wire) == [
        (START_PLAN, mavlink.MAV_RESULT_DENIED),
        (ARM, mavlink.MAV_RESULT_ACCEPTED),
    ]
    messages = mavlink.MAVLink(None).parse_buffer(b"".join(data for data, _ in wire.sent))
    (denied,) = [m for m in messages if m.get_type() == "COMMAND_ACK" and m.command == START_PLAN]
    assert denied.result_param2 not in StartStatus._value2member_map_  # not read as ACCEPTED
    assert fake.armed


COMMANDS = [ARM, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LAND, START_PLAN]


@settings(max_examples=60)
@given(st.lists(st.floats(width=32), min_size=7, max_size=7), st.sampled_from(COMMANDS))
def test_any_command_parameters_are_answered_and_never_raise(params, number):
    fake = FakeMavlinkVehicle(MocapEchoFirmware(), port=0)
    wire = on_wire(fake)
    mav = codec()
    fake.datagram_received(command(mav, number, *params) + command(mav, ARM, 1.0), STATION)
    assert [answered for answered, _ in acks(wire)] == [number, ARM]
    assert fake.armed


def test_a_forged_future_timestamp_does_not_lock_out_the_real_station():
    fake = signed_fake()
    forger = codec(bytes(32), timestamp=2**48 - 1)  # wrong key, far-future stamp
    fake.handle_datagram(command(forger, ARM, 1.0))
    assert not fake.armed
    assert fake.counters["refused_bad_signature"] == 1
    fake.handle_datagram(command(codec(KEY), ARM, 1.0))
    assert fake.armed


@pytest.mark.parametrize("name", forged_frames(GROUND))
def test_no_refused_frame_moves_the_fakes_link_state(name):
    fake = signed_fake()
    on_wire(fake)
    fake.datagram_received(command(codec(KEY), ARM, 1.0), STATION)
    signing = fake._mav.signing

    def link_state():
        received = fake.counters["received"]
        return received, fake.last_packet, dict(signing.stream_timestamps), signing.timestamp

    before = link_state()
    fake.datagram_received(forged_frames(GROUND)[name], FORGER)
    assert link_state() == before
    assert fake.peer == STATION  # its telemetry and answers still go to the station
    assert sum(fake.refused.values()) == 1
    fake.datagram_received(command(codec(KEY, NOW + 10), ARM, 0.0), STATION)
    assert not fake.armed  # the station's next signed frame is taken


class Clock:
    """A vehicle clock that moves only when told (``fake.drone_time = clock``)."""

    def __init__(self) -> None:
        self.now = 1.0

    def __call__(self) -> float:
        return self.now


def own_heartbeat(fake: FakeMavlinkVehicle, wire: Wire) -> bytes:
    """A HEARTBEAT the vehicle sent, correctly signed with its key, as a reflector returns it."""
    fake._send_heartbeat()
    return wire.sent[-1][0]


def test_the_vehicles_own_heartbeat_echoed_back_does_not_feed_its_link_watchdog():
    fake = signed_fake()
    wire = on_wire(fake)
    fake.drone_time = clock = Clock()
    fake.datagram_received(command(codec(KEY), ARM, 1.0), STATION)
    assert fake.last_packet == 1.0 and fake.counters["received"] == 1
    clock.now = 2.0
    fake.datagram_received(own_heartbeat(fake, wire), FORGER)
    assert fake.last_packet == 1.0 and fake.counters["received"] == 1
    assert fake.counters["not_station"] == 1 and fake.peer == STATION
    clock.now = 3.0
    fake.datagram_received(command(codec(KEY, NOW + 10), ARM, 0.0), STATION)
    assert fake.last_packet == 3.0 and fake.counters["received"] == 2


def test_an_echo_before_the_station_introduces_nobody():
    """The vehicle streams to a listening station first; its echo arrives before the
    station has sent anything: it makes no station of the vehicle's own system."""
    fake = FakeMavlinkVehicle(MocapEchoFirmware(), port=0, signing_key=KEY, station=STATION)
    fake._mav.signing.timestamp = NOW
    wire = on_wire(fake)
    fake.drone_time = clock = Clock()
    fake.datagram_received(own_heartbeat(fake, wire), FORGER)
    assert fake.last_packet == -math.inf and fake.peer == STATION
    clock.now = 2.0
    fake.datagram_received(command(codec(KEY), ARM, 1.0), STATION)
    assert fake.armed and fake.last_packet == 2.0 and fake.peer == STATION


def test_before_any_accepted_frame_the_fake_answers_the_first_sender():
    fake = signed_fake()
    wire = on_wire(fake)
    fake.datagram_received(unknown_frame(), FORGER)  # a station with a wrong key, say
    assert fake.peer == FORGER and {addr for _, addr in wire.sent} == {FORGER}
    fake.datagram_received(command(codec(KEY), ARM, 1.0), STATION)
    assert fake.peer == STATION and fake.armed


def test_no_refused_frame_moves_the_stations_link_state():
    """Forged frames posing as the vehicle reach the station while the vehicle is silent."""
    forged = forged_frames(VEHICLE)

    async def scenario():
        async with (
            FakeMavlinkVehicle(MocapEchoFirmware(), port=0, signing_key=KEY) as fake,
            open_link(fake.uri, signing_key=KEY, **FAST) as link,
        ):
            fake.blackout(0.4)
            await asyncio.sleep(0.1)  # what the vehicle sent before has arrived
            received = link.statistics().packets_received
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as forger:
                for frame in forged.values():
                    forger.sendto(frame, fake.peer)
            refused = ("bad_signature", "unsigned_refused")
            await wait_until(lambda: sum(link.counters[k] for k in refused) == len(forged), 1.0)
            assert link.statistics().packets_received == received
            await wait_until(lambda: not fake.blacked_out, 1.0)
            await link.arm()  # the vehicle's signed frames are still taken
            return fake.armed

    assert run(scenario)


def test_the_codec_refuses_unknown_ids_unless_signed_with_the_key():
    station = SigningCodec(None, srcSystem=255, srcComponent=190)
    station.signing.secret_key = KEY
    station.signing.timestamp = NOW
    with pytest.raises(mavlink.MAVError, match="signature"):
        station.decode(bytearray(unknown_frame()))
    assert station.signing.stream_timestamps == {}
    plain = SigningCodec(None)  # without a key, unknown ids are messages as before
    assert plain.decode(bytearray(unknown_frame())).get_type().startswith("UNKNOWN")


def test_a_wrongly_signed_frame_moves_no_stream_timestamp():
    station = SigningCodec(None, srcSystem=255, srcComponent=190)
    station.signing.secret_key = KEY
    station.signing.timestamp = NOW
    forged = command(codec(bytes(32), timestamp=2**48 - 1), ARM, 1.0)
    with pytest.raises(mavlink.MAVError, match="signature"):
        station.decode(bytearray(forged))
    assert station.signing.stream_timestamps == {}
    assert station.signing.timestamp == NOW
    good = command(codec(KEY, NOW + 5), ARM, 1.0)
    assert station.decode(bytearray(good)).get_type() == "COMMAND_LONG"
    with pytest.raises(mavlink.MAVError, match="signature"):  # a replay is old
        station.decode(bytearray(good))


def position(x: float = 1.0) -> mavlink.MAVLink_local_position_ned_message:
    return mavlink.MAVLink_local_position_ned_message(1000, x, 2.0, -3.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_non_finite_named_value_does_not_spoil_later_samples(bad):
    telemetry = TelemetryAssembler()
    telemetry.take(mavlink.MAVLink_named_value_float_message(1, HOOK_ALPHA.encode(), 0.25), 0)
    for name in (HOOK_ALPHA, MISSION_STATE):
        telemetry.take(mavlink.MAVLink_named_value_float_message(1, name.encode(), bad), 0)
    sample = telemetry.take(position(), 1.0)
    assert sample.hook_angles[0] == 0.25
    assert sample.mission_state == -1
    assert telemetry.refused["NAMED_VALUE_FLOAT"] == 2


def test_a_non_finite_position_makes_no_sample_and_the_next_one_does():
    telemetry = TelemetryAssembler()
    assert telemetry.take(position(math.nan), 1.0) is None
    assert telemetry.take(mavlink.MAVLink_attitude_message(1, math.inf, 0, 0, 0, 0, 0), 1) is None
    sample = telemetry.take(position(4.0), 2.0)
    assert sample.position.tolist() == [4.0, -2.0, 3.0]
    assert math.isnan(sample.attitude[0])


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_hook_angles_from_the_vehicle_leave_the_stations_samples_finite(bad):
    """Over loopback: the fake vehicle's firmware reports a hook angle of NaN or inf, sent
    as ``NAMED_VALUE_FLOAT`` before every ``LOCAL_POSITION_NED``; every sample the station
    makes from then on keeps the last finite angle."""
    firmware = MocapEchoFirmware()
    firmware.hook_angles = (0.25, -0.5)

    async def scenario():
        async with (
            FakeMavlinkVehicle(firmware, port=0) as fake,
            open_link(fake.uri, **FAST) as link,
        ):
            samples = link.telemetry()
            while (await anext(samples)).hook_angles[0] != 0.25:
                pass
            firmware.hook_angles = (bad, -0.5)
            since = fake.drone_time() + 0.002  # after the millisecond stamps round
            later = []
            while len(later) < 20:
                sample = await anext(samples)
                if sample.drone_time > since:
                    later.append(sample)
            await samples.aclose()
            return later

    for sample in run(scenario):
        assert sample.hook_angles.tolist() == [0.25, -0.5]


class UnreadableFirmware(MocapEchoFirmware):
    """An echo firmware whose battery and mission state read as not finite once told."""

    unreadable = False

    def log_values(self, time):
        values = dict(super().log_values(time))
        if self.unreadable:
            values |= {"pm.vbat": math.nan, "mission.state": math.inf}
        return values


def test_an_unreadable_battery_or_state_keeps_the_vehicles_telemetry_going():
    """Over loopback: once the firmware's battery and mission state are not finite, the fake
    vehicle still streams its telemetry, the battery as unknown (``SYS_STATUS``'s 0xFFFF)
    and without the state it cannot send."""
    firmware = UnreadableFirmware()

    async def scenario():
        async with (
            FakeMavlinkVehicle(firmware, port=0, telemetry_rate=50.0) as fake,
            open_link(fake.uri, **FAST) as link,
        ):
            samples = link.telemetry()
            while not (await anext(samples)).battery > 0:
                pass
            firmware.unreadable = True
            since = fake.drone_time() + 0.05
            later = []
            while len(later) < 60:
                sample = await anext(samples)
                if sample.drone_time > since:
                    later.append(sample)
            await samples.aclose()
            return later

    later = run(scenario)
    assert math.isnan(later[-1].battery)
