"""Fuzzing the decoders of outside bytes (issue 14, item 6).

Each decoder gets valid messages with random mutations (bit flips, overwritten, cut and
inserted bytes) and plain random bytes. It must return a value whose numbers are finite or
raise its package's typed error; nothing else. The default run is a short hypothesis
property per decoder; ``-m slow`` runs 10⁵ inputs per decoder and prints a table.
"""

import asyncio
import math
import random
import struct
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from link_fixtures import mission_bundle_bytes
from pymavlink.dialects.v20 import common as mavlink
from test_hostile_logs import small_log

from drivers.crazyflie.commands import (
    ShiftCommand,
    StartRequest,
    TimeReply,
    decode_command,
    encode_command,
)
from drivers.errors import ProtocolError
from drivers.mavlink.protocol import decode_rod_pose, decode_start, encode_rod_pose, encode_start
from drivers.mavlink.signing import SigningCodec
from drivers.protocol import crtp_pose
from drivers.protocol.bundle import decode_bundle
from drivers.protocol.chunking import CRTP_FRAMING, Data, decode_packet, encode_packet
from drivers.protocol.natnet import (
    FrameOfData,
    MarkerSetData,
    ModelDefinitions,
    NatNetVersion,
    RigidBodyData,
    RigidBodyDescription,
    ServerInfo,
    pack_frame,
    pack_model_definitions,
    pack_server_info,
    parse_frame,
    parse_model_definitions,
    parse_server_info,
    split_message,
)
from groundstation.config.mission_file import mission_source, parse_mission
from groundstation.errors import ConfigError
from groundstation.mission.news import NewsError, TerrainNews, decode_news, encode_news
from groundstation.model.dynamics import HookedQuadrotor
from logs import open_log
from logs.errors import LogReadError
from sim_bridge.crtp import CrtpPacket, Port, encode_crtp
from sim_bridge.fake_crazyflie import FakeCrazyflie
from sim_bridge.fake_mavlink import FakeMavlinkVehicle
from sim_bridge.firmware import DroneFirmware
from sim_bridge.firmware_interface import MocapEchoFirmware

V41, V3 = NatNetVersion(4, 1), NatNetVersion(3, 0)


def _finite(value) -> bool:
    """True if every float reachable in ``value`` (dataclasses, tuples, arrays) is finite."""
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, list | tuple):
        return all(_finite(v) for v in value)
    if hasattr(value, "__dataclass_fields__"):
        return all(_finite(getattr(value, name)) for name in value.__dataclass_fields__)
    if hasattr(value, "tolist"):
        return _finite(value.tolist())
    return True


def _payload(datagram: bytes) -> bytes:
    return split_message(datagram)[1]


FRAME = pack_frame(
    FrameOfData(
        42,
        (
            RigidBodyData(1, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0)),
            RigidBodyData(2, (0, 0, 1), (0, 0, 0, 1)),
        ),
        (MarkerSetData("all", ((1.0, 2.0, 3.0),)),),
        timestamp=1.5,
    ),
    V41,
)
MODELS = pack_model_definitions(
    ModelDefinitions((RigidBodyDescription("bb3", 1), RigidBodyDescription("hook3", 2))), V41
)
INFO = pack_server_info(
    ServerInfo("Motive", NatNetVersion(3, 1), V41, 10_000_000, 1511, False, "239.255.42.99")
)
ROD = encode_rod_pose(123, [1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0])
_CODEC = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
MAV = b"".join(
    bytes(m.pack(_CODEC))
    for m in (
        mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3),
    )
)


def _news(data: bytes):
    return decode_news(data)


def _frame(data: bytes):
    return parse_frame(data, V41)


def _frame_v3(data: bytes):
    return parse_frame(data, V3)


def _models(data: bytes):
    return parse_model_definitions(data, V41)


def _start(data: bytes):
    count = len(data) // 4
    floats = [x for (x,) in struct.iter_unpack("<f", data[: count * 4])]
    return decode_start(tuple(floats[:7]) + (0.0,) * (7 - min(7, len(floats))))


def _fake(data: bytes):
    fake = FakeMavlinkVehicle(MocapEchoFirmware(), port=0)
    fake.handle_datagram(data)
    return fake.armed


def _signed_fake(data: bytes):
    fake = FakeMavlinkVehicle(MocapEchoFirmware(), port=0, signing_key=bytes(32))
    fake.handle_datagram(data)
    assert fake.counters["commands"] == 0 and not fake.armed  # nothing unsigned acts
    return None


def _codec(data: bytes):
    station = SigningCodec(None, srcSystem=255, srcComponent=190)
    station.signing.secret_key = bytes(range(32))
    station.robust_parsing = True
    messages = station.parse_buffer(data) or []
    assert all(m.get_type() == "BAD_DATA" for m in messages)  # unsigned: all refused
    return None


def _crtp(port: int, channel: int, payload: bytes) -> bytes:
    return encode_crtp(CrtpPacket(port, channel, payload))


CRTP_PACKETS = (
    _crtp(Port.LINKCTRL, 0, b"ping"),  # echo
    _crtp(Port.LINKCTRL, 1, b""),  # link source
    _crtp(Port.PLATFORM, 0, bytes([1, 1])),  # arm
    _crtp(Port.PLATFORM, 1, bytes([0])),  # protocol version
    _crtp(Port.PLATFORM, 2, encode_command(ShiftCommand(5, 2, (0.01, -0.02, 0.0)))),
    _crtp(Port.LOGGING, 0, bytes([3])),  # TOC info
    _crtp(Port.LOGGING, 1, bytes([6, 1, 7, 0, 0, 7, 1, 0])),  # create a block of x, y
    _crtp(Port.LOGGING, 1, bytes([3, 1, 10])),  # start it
    _crtp(Port.PARAM, 0, bytes([2, 4, 0])),  # TOC item
    _crtp(Port.PARAM, 1, bytes([4, 0])),  # read Lqr2.payload_mass
    _crtp(Port.PARAM, 2, struct.pack("<Hf", 4, 0.05)),  # write it
    _crtp(Port.MEM, 0, bytes([1])),  # memory count
    _crtp(Port.LOCALIZATION, 0, struct.pack("<3f", 0.1, -0.2, 0.3)),  # external position
    _crtp(Port.LOCALIZATION, 1, crtp_pose.encode_external_pose([0.1, -0.2, 0.3], [0, 0, 0, 1])),
    _crtp(Port.APP, 1, crtp_pose.encode_rod_pose([0.1, -0.2, 0.0], [0, 0, 0, 1])),
    _crtp(Port.SETPOINT_HL, 0, struct.pack("<BBff?f", 7, 0, 1.0, 0.5, False, 2.0)),  # take-off
    _crtp(Port.SETPOINT_HL, 0, struct.pack("<BBBfffff", 4, 0, False, 0.5, 0.5, 1.0, 0.2, 1.0)),
    _crtp(Port.SETPOINT_HL, 0, struct.pack("<BBff?f", 8, 0, 0.0, 0.0, True, 3.0)),  # land
    _crtp(Port.SUPERVISOR, 1, bytes([1, 1])),  # arm
    _crtp(Port.COMMANDER, 0, struct.pack("<fffH", 0.0, 0.0, 0.0, 0)),  # a low-level set point
    _crtp(Port.COMMANDER_GENERIC, 0, bytes([0])),  # a generic one (stop)
    _crtp(Port.LOCALIZATION, 1, bytes([3])),  # emergency stop
)
"""The seed of the fake Crazyflie's row: a packet on every port and channel it handles (the
mutations move packets to other ports and channels, cut, join and fill them with NaN)."""
_PRIME = (
    _crtp(Port.LOCALIZATION, 1, crtp_pose.encode_external_pose([0, 0, 0.1], [0, 0, 0, 1])),
    _crtp(Port.SETPOINT_HL, 0, struct.pack("<BBff?f", 7, 0, 1.0, 0.0, True, 1.0)),
)
"""What every fuzzed fake gets first: a drone pose (the estimate starts), a take-off."""
_MODEL = HookedQuadrotor()


def _framed(packets) -> bytes:
    return b"".join(bytes([len(packet)]) + packet for packet in packets)


def _unframed(data: bytes) -> list[bytes]:
    """The datagrams of ``data``: each a length byte and that many bytes (the last cut short)."""
    packets, at = [], 0
    while at < len(data):
        packets.append(data[at + 1 : at + 1 + data[at]])
        at += 1 + data[at]
    return packets


_REACHED = ("pose_drone", "pose_rod", "commands", "app")
"""The fake's counters of what reached the firmware."""


def _crtp_fake(data: bytes):
    """The datagrams of ``data`` to a fake Crazyflie flying a :class:`DroneFirmware`; after
    each one that reached the firmware, its estimator's and supervisor's steps (its tick
    without the hover law, whose gain is an ARE per yaw). Returns what must stay finite: the
    estimate, the last pose's time, the set point."""
    firmware = DroneFirmware(_MODEL)

    def feed(fake: FakeCrazyflie, raw: bytes) -> None:
        reached = sum(fake.counters[name] for name in _REACHED)
        fake.handle_datagram(raw)
        if sum(fake.counters[name] for name in _REACHED) == reached:
            return
        time = fake.drone_time()
        firmware.estimator.predict(time)
        xi = firmware.estimator.state()
        firmware.supervisor.step(time, time - firmware.last_pose, 0.0, xi[0:3], xi[8])

    async def scenario():
        async with FakeCrazyflie(firmware, port=0) as fake:
            for raw in (*_PRIME, *_unframed(data)):
                feed(fake, raw)
        supervisor = firmware.supervisor
        state = firmware.estimator.state()
        return state, firmware.last_pose, supervisor.setpoint, supervisor.yaw

    return asyncio.run(scenario())


def _mission(data: bytes):
    """``data`` as the text of a mission file; bytes that are not UTF-8 become U+FFFD, as
    :func:`~groundstation.config.mission_file.load_mission` refuses them before parsing."""
    return parse_mission(data.decode("utf-8", errors="replace"))


def _log(data: bytes):
    """``data`` as a flight log file, read whole: each message's topic, time and sequence
    number (every message decoded), the metadata and the attachments' names."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "fuzzed.mcap"
        path.write_bytes(data)
        log = open_log(path)
        messages = [(m.topic, m.log_time_ns, m.sequence) for m in log.messages()]
        return messages, log.metadata(), [a.name for a in log.attachments()]


DECODERS = {
    # name: (decoder, seed, typed error)
    "terrain news": (_news, encode_news(TerrainNews(3, 4.2)), NewsError),
    "NatNet frame 4.1": (_frame, _payload(FRAME), ProtocolError),
    "NatNet frame 3.0": (_frame_v3, _payload(pack_frame(FrameOfData(7), V3)), ProtocolError),
    "NatNet MODELDEF": (_models, _payload(MODELS), ProtocolError),
    "NatNet SERVERINFO": (parse_server_info, _payload(INFO), ProtocolError),
    "NatNet datagram": (split_message, FRAME, ProtocolError),
    "MAVLink rod pose": (decode_rod_pose, ROD, ProtocolError),
    "CRTP external pose": (
        crtp_pose.decode_external_pose,
        crtp_pose.encode_external_pose([1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0]),
        ProtocolError,
    ),
    "CRTP rod pose": (
        crtp_pose.decode_rod_pose,
        crtp_pose.encode_rod_pose([1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0]),
        ProtocolError,
    ),
    "MAVLink START params": (
        _start,
        b"".join(struct.pack("<f", v) for v in encode_start(1, 0xDEADBEEF, 5_000_000)),
        ProtocolError,
    ),
    "upload chunk packet": (
        lambda data: decode_packet(data, CRTP_FRAMING),
        encode_packet(Data(1, 7, 3, bytes(range(24))), CRTP_FRAMING),
        ProtocolError,
    ),
    "bundle": (decode_bundle, mission_bundle_bytes(plan_id=2), ProtocolError),
    "app command to drone": (
        lambda data: decode_command(data, from_drone=False),
        encode_command(StartRequest(3, 1, 0xDEADBEEF, 5_000_000)),
        ProtocolError,
    ),
    "app reply from drone": (
        lambda data: decode_command(data, from_drone=True),
        encode_command(TimeReply(4, 123_456_789)),
        ProtocolError,
    ),
    "fake vehicle datagram": (_fake, MAV, ProtocolError),
    "fake vehicle, signed": (_signed_fake, MAV, ProtocolError),
    "signing codec": (_codec, MAV, ProtocolError),
    "fake Crazyflie CRTP": (_crtp_fake, _framed(CRTP_PACKETS), ProtocolError),
    "mission file": (_mission, mission_source().read_bytes(), ConfigError),
    "flight log (MCAP)": (_log, small_log("zstd"), LogReadError),
}


def mutate(seed: bytes, rng: random.Random) -> bytes:
    """One random mutation of ``seed`` (or random bytes)."""
    data = bytearray(seed)
    kind = rng.randrange(6)
    if kind == 0 or not data:
        return rng.randbytes(rng.randrange(0, 2 * len(seed) + 8))
    for _ in range(rng.randrange(1, 4)):
        at = rng.randrange(len(data)) if data else 0
        if kind == 1 and data:
            data[at] ^= 1 << rng.randrange(8)
        elif kind == 2:
            data[at : at + 4] = rng.randbytes(4)
        elif kind == 3:
            del data[at:]
        elif kind == 4:
            data[at:at] = rng.randbytes(rng.randrange(1, 16))
        elif data:  # a NaN, an infinity or a huge number in place
            data[at : at + 4] = rng.choice(
                [b"\x00\x00\xc0\x7f", b"\x00\x00\x80\x7f", b"\xff\xff\x7f\x7f"]
            )
    return bytes(data)


def run_one(name: str, data: bytes) -> str:
    decoder, _, error = DECODERS[name]
    try:
        value = decoder(data)
    except error:
        return "refused"
    assert _finite(value), f"{name}: a non-finite number got through: {value!r:.200}"
    return "accepted"


@pytest.mark.parametrize("name", list(DECODERS))
@settings(max_examples=60)
@given(st.randoms(use_true_random=False))
def test_mutated_input_is_accepted_finite_or_refused_typed(name, rng):
    seed = DECODERS[name][1]
    run_one(name, mutate(seed, rng))


@pytest.mark.parametrize("name", list(DECODERS))
def test_the_seed_itself_is_accepted(name):
    assert run_one(name, DECODERS[name][1]) == "accepted"


@pytest.mark.slow
def test_fuzz_every_decoder_with_a_hundred_thousand_inputs(capsys):
    rows = []
    for name, (_, seed, _) in DECODERS.items():
        rng = random.Random(name)
        counts = {"accepted": 0, "refused": 0}
        for _ in range(100_000):
            counts[run_one(name, mutate(seed, rng))] += 1
        rows.append((name, counts["accepted"], counts["refused"]))
    with capsys.disabled():
        print(f"\n{'decoder':<24}{'inputs':>9}{'accepted':>10}{'refused':>10}  other exceptions")
        for name, accepted, refused in rows:
            print(f"{name:<24}{accepted + refused:>9}{accepted:>10}{refused:>10}  0")
    assert all(accepted + refused == 100_000 for _, accepted, refused in rows)
