"""Where a listening MAVLink end sends: only the peer's frames move it, never a forger's.

The station listens on ``udpin://`` and a forger on another port sends garbage, an unsigned
``HEARTBEAT`` posing as the vehicle, a wrongly signed one or (without a key) one of another
system: the station's commands must still reach the vehicle, and nothing reach the forger.
First against the fake vehicle through the real link, then at the :class:`Port` with plain
sockets as vehicle and forger, then at the fake vehicle's end. All over loopback sockets.
"""

import contextlib
import logging
import socket
import time

import pytest
from link_fixtures import run, wait_until
from pymavlink.dialects.v20 import common as mavlink

from drivers.link import open_link
from drivers.mavlink.port import Port
from drivers.mavlink.protocol import signing_timestamp
from sim_bridge.fake_mavlink import FakeMavlinkVehicle
from sim_bridge.firmware_interface import MocapEchoFirmware

KEY = bytes(range(50, 82))
VEHICLE = 1
"""The vehicle's system id (the fake's default)."""
GARBAGE = bytes(range(40))
"""No MAVLink start byte in it: one ``BAD_DATA``."""
STATION, NEW_STATION, FORGER = ("127.0.0.1", 40_000), ("127.0.0.1", 40_002), ("127.0.0.1", 40_001)
REFUSED = ("malformed", "unsigned_refused", "bad_signature", "other_system")
"""The station link's counters of messages it did not take."""


def codec(key: bytes | None = None, system: int = VEHICLE, link_id: int = 0) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=mavlink.MAV_COMP_ID_AUTOPILOT1)
    if key is not None:
        mav.signing.secret_key, mav.signing.sign_outgoing = key, True
        mav.signing.link_id, mav.signing.timestamp = link_id, signing_timestamp(time.time())
    return mav


def heartbeat(mav: mavlink.MAVLink, kind: int = mavlink.MAV_TYPE_QUADROTOR) -> bytes:
    beat = mavlink.MAVLink_heartbeat_message(kind, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 4, 3)
    return bytes(beat.pack(mav))


FORGED = {
    "garbage": lambda: GARBAGE,
    "unsigned HEARTBEAT": lambda: heartbeat(codec()),
    "wrongly signed HEARTBEAT": lambda: heartbeat(codec(bytes(32), link_id=3)),
    "HEARTBEAT of another system": lambda: heartbeat(codec(system=42)),
}
"""Datagrams a forger sends posing as (or beside) the vehicle."""


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def udp_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    return sock


def drain(sock: socket.socket) -> int:
    """How many datagrams are waiting on ``sock``; it is left empty."""
    count = 0
    with contextlib.suppress(BlockingIOError):
        while True:
            sock.recv(65535)
            count += 1
    return count


# -- the real link on udpin:// against the fake vehicle --------------------------------------


@pytest.mark.parametrize(
    ("signed", "forged"),
    [
        (True, "garbage"),
        (True, "unsigned HEARTBEAT"),
        (True, "wrongly signed HEARTBEAT"),
        (False, "garbage"),
        (False, "HEARTBEAT of another system"),
    ],
)
def test_forged_datagrams_do_not_draw_a_listening_station_away_from_its_vehicle(
    signed, forged, caplog
):
    key = KEY if signed else None
    firmware = MocapEchoFirmware()
    port = free_udp_port()
    station = ("127.0.0.1", port)
    options = dict(signing_key=key, heartbeat_period=0.1, command_timeout=0.3)

    async def scenario():
        async with (
            FakeMavlinkVehicle(
                firmware, port=0, signing_key=key, heartbeat_rate=10.0, station=station
            ) as fake,
            open_link(f"udpin://127.0.0.1:{port}", connect_timeout=3.0, **options) as link,
        ):
            with udp_socket() as forger:
                refused = sum(link.counters[name] for name in REFUSED)
                for _ in range(3):
                    forger.sendto(FORGED[forged](), station)
                await wait_until(lambda: sum(link.counters[k] for k in REFUSED) == refused + 3, 2)
                await link.arm()  # sent, and its ACK taken, after the forger's datagrams
                heard = fake.counters["gcs_heartbeats"]
                await wait_until(lambda: fake.counters["gcs_heartbeats"] > heard + 2, 2.0)
                return fake.armed, drain(forger), link._port

    with caplog.at_level(logging.WARNING, logger="drivers.mavlink.peer"):
        armed, to_forger, station_port = run(scenario)
    assert armed and [command.kind for command in firmware.commands] == ["arm"]
    assert to_forger == 0
    assert station_port.peer.ignored == 3
    warnings = [r for r in caplog.records if r.name == "drivers.mavlink.peer"]
    assert len(warnings) == 1 and "127.0.0.1" in warnings[0].getMessage()


# -- the station's Port with sockets as vehicle and forger -----------------------------------


@contextlib.contextmanager
def listening_port(key: bytes | None, accept_unsigned: bool = False):
    """A started station :class:`Port` on ``udpin:127.0.0.1:0``, its address and the list of
    the messages it delivers."""
    delivered: list = []
    port = Port(
        "udpin:127.0.0.1:0",
        system=255,
        component=mavlink.MAV_COMP_ID_MISSIONPLANNER,
        deliver=lambda batch, received: delivered.extend(batch),
        on_dead=lambda why: None,
        signing_key=key,
        accept_unsigned=accept_unsigned,
    )
    port.start()
    try:
        yield port, port.connection.port.getsockname(), delivered
    finally:
        port.close()
        port.join(2.0)


def settle(condition) -> None:
    """Wait for ``condition()``, which the port's own thread makes true; no wall-clock bound
    here (a hang is ended by the suite's per-test timeout)."""
    while not condition():
        time.sleep(0.005)


def parsed(port: Port, count: int) -> None:
    """Wait until ``port`` has parsed ``count`` messages since it opened (``BAD_DATA`` too),
    and no more."""
    settle(lambda: port.mav.total_packets_received >= count)
    assert port.mav.total_packets_received == count


GCS_BEAT = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, 8, 0, 0, 4, 3)


def sent_to(port: Port, *sockets: socket.socket) -> list[int]:
    """How many datagrams each of ``sockets`` gets when ``port`` sends one message."""
    for sock in sockets:
        drain(sock)
    before = port.sent
    port.send(GCS_BEAT)
    settle(lambda: port.sent > before)
    time.sleep(0.05)  # loopback delivers at once; this is ample
    return [drain(sock) for sock in sockets]


def test_a_signed_listening_port_moves_only_with_the_vehicles_signed_frames():
    vehicle_codec = codec(KEY, link_id=1)
    with (
        listening_port(KEY) as (port, address, _),
        udp_socket() as vehicle,
        udp_socket() as forger,
        udp_socket() as moved,
    ):
        assert sent_to(port, vehicle) == [0]  # nobody proven yet: nothing goes out
        vehicle.sendto(heartbeat(vehicle_codec), address)
        parsed(port, 1)
        assert sent_to(port, vehicle, forger) == [1, 0]
        for name in ("garbage", "unsigned HEARTBEAT", "wrongly signed HEARTBEAT"):
            forger.sendto(FORGED[name](), address)
        forger.sendto(heartbeat(codec(KEY, system=42, link_id=2)), address)  # signed, not it
        parsed(port, 5)
        assert sent_to(port, vehicle, forger) == [1, 0]
        moved.sendto(heartbeat(vehicle_codec), address)  # the vehicle, now on another port
        parsed(port, 6)
        assert sent_to(port, moved, vehicle, forger) == [1, 0, 0]
        assert port.peer.ignored == 4


def test_with_accept_unsigned_an_unsigned_vehicle_is_answered_but_not_moved_by_forgers():
    with (
        listening_port(KEY, accept_unsigned=True) as (port, address, _),
        udp_socket() as vehicle,
        udp_socket() as forger,
        udp_socket() as signed,
    ):
        vehicle.sendto(heartbeat(codec()), address)  # unsigned: it may set the first address
        parsed(port, 1)
        assert sent_to(port, vehicle, forger) == [1, 0]
        forger.sendto(heartbeat(codec()), address)  # unsigned again: it moves nothing now
        forger.sendto(GARBAGE, address)
        parsed(port, 3)
        assert sent_to(port, vehicle, forger) == [1, 0]
        signed.sendto(heartbeat(codec(KEY, link_id=4)), address)  # a signed one does
        parsed(port, 4)
        assert sent_to(port, signed, vehicle, forger) == [1, 0, 0]


def test_without_a_key_the_port_follows_only_frames_of_the_vehicles_system():
    with (
        listening_port(None) as (port, address, _),
        udp_socket() as vehicle,
        udp_socket() as forger,
        udp_socket() as moved,
    ):
        forger.sendto(GARBAGE, address)
        forger.sendto(heartbeat(codec(system=42), mavlink.MAV_TYPE_GCS), address)  # a GCS
        parsed(port, 2)
        assert sent_to(port, forger) == [0]
        vehicle.sendto(heartbeat(codec()), address)
        parsed(port, 3)
        assert sent_to(port, vehicle, forger) == [1, 0]
        forger.sendto(GARBAGE, address)
        forger.sendto(heartbeat(codec(system=42)), address)
        parsed(port, 5)
        assert sent_to(port, vehicle, forger) == [1, 0]
        position = mavlink.MAVLink_local_position_ned_message(0, 0, 0, 0, 0, 0, 0)
        moved.sendto(bytes(position.pack(codec())), address)  # any frame of the vehicle's
        parsed(port, 6)
        assert sent_to(port, moved, vehicle, forger) == [1, 0, 0]
        assert port.peer.ignored == 2


def test_a_partial_frame_is_not_joined_to_the_next_datagram():
    """A forger's truncated frame must not swallow the vehicle's next datagram."""
    with (
        listening_port(None) as (port, address, delivered),
        udp_socket() as vehicle,
        udp_socket() as forger,
    ):
        beat = heartbeat(codec())
        forger.sendto(beat[:6], address)
        vehicle.sendto(beat, address)
        settle(lambda: [m.get_type() for m in delivered] == ["HEARTBEAT"])
        assert sent_to(port, vehicle, forger) == [1, 0]


# -- the fake vehicle's end ------------------------------------------------------------------


class Wire:
    """A datagram transport that delivers nothing."""

    def sendto(self, data: bytes, addr: tuple) -> None:
        pass

    def is_closing(self) -> bool:
        return False


def station_command() -> bytes:
    command = mavlink.MAVLink_command_long_message(
        VEHICLE, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
    )
    return bytes(command.pack(codec(system=255)))


def test_without_a_key_the_fake_follows_only_frames_of_the_stations_system():
    fake = FakeMavlinkVehicle(MocapEchoFirmware(), port=0)
    fake.connection_made(Wire())
    fake.datagram_received(station_command(), STATION)
    assert fake.peer == STATION and fake.armed
    fake.datagram_received(GARBAGE, FORGER)
    fake.datagram_received(heartbeat(codec(system=42), mavlink.MAV_TYPE_GCS), FORGER)
    assert fake.peer == STATION
    fake.datagram_received(station_command(), NEW_STATION)  # the station on another port
    assert fake.peer == NEW_STATION


def test_a_fake_given_its_station_does_not_answer_a_first_forger_instead():
    fake = FakeMavlinkVehicle(MocapEchoFirmware(), port=0, signing_key=KEY, station=STATION)
    fake.connection_made(Wire())
    assert fake.peer == STATION
    fake.datagram_received(GARBAGE, FORGER)
    fake.datagram_received(heartbeat(codec(), mavlink.MAV_TYPE_GCS), FORGER)  # unsigned
    assert fake.peer == STATION and fake.refused["HEARTBEAT"] == 1
