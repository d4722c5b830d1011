"""MAVLink addresses as MAVProxy, QGroundControl, MAVSDK and pymavlink users write them.

Parsing needs no device; the network forms are also opened by pymavlink on loopback, and
``udp:HOST:PORT`` is flown end to end against a vehicle that sends to the station (as PX4
SITL and a telemetry radio's MAVProxy ``--out`` do), which the Crazyflie's ``udp://`` once
took.
"""

import socket
import threading

import pytest
from link_fixtures import run
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from drivers.errors import InputError, LinkError
from drivers.link import LINKS, open_link
from drivers.mavlink.address import (
    DEFAULT_BAUD,
    FORMS,
    MavlinkAddress,
    MavlinkUrlError,
    parse_mavlink_url,
)


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.mark.parametrize(
    ("written", "uri", "device", "options"),
    [
        # MAVProxy's --master / pymavlink's udp: listens
        ("udp:127.0.0.1:14550", "udpin://127.0.0.1:14550", "udpin:127.0.0.1:14550", {}),
        ("udp::14550", "udpin://0.0.0.0:14550", "udpin:0.0.0.0:14550", {}),
        ("udp://:14540", "udpin://0.0.0.0:14540", "udpin:0.0.0.0:14540", {}),  # MAVSDK
        ("udpin:0.0.0.0:14550", "udpin://0.0.0.0:14550", "udpin:0.0.0.0:14550", {}),
        ("udpin://0.0.0.0:14550", "udpin://0.0.0.0:14550", "udpin:0.0.0.0:14550", {}),
        ("udpout:10.0.0.2:14555", "udpout://10.0.0.2:14555", "udpout:10.0.0.2:14555", {}),
        ("udpout://127.0.0.1:14550", "udpout://127.0.0.1:14550", "udpout:127.0.0.1:14550", {}),
        ("tcp:localhost:5760", "tcp://localhost:5760", "tcp:localhost:5760", {}),
        ("tcp://sitl.lab:5760", "tcp://sitl.lab:5760", "tcp:sitl.lab:5760", {}),
        # serial: MAVProxy's DEVICE,BAUD, MAVSDK's serial://DEVICE:BAUD, and without a rate
        ("/dev/ttyACM0,57600", "serial:///dev/ttyACM0:57600", "/dev/ttyACM0", {"baud": 57600}),
        ("serial:/dev/ttyUSB0:921600", "serial:///dev/ttyUSB0:921600", "/dev/ttyUSB0",
         {"baud": 921600}),
        ("serial:///dev/ttyACM0:57600", "serial:///dev/ttyACM0:57600", "/dev/ttyACM0",
         {"baud": 57600}),
        ("/dev/serial/by-id/usb-ArduPilot_fmuv3-if00", "serial:///dev/serial/by-id/"
         "usb-ArduPilot_fmuv3-if00:115200", "/dev/serial/by-id/usb-ArduPilot_fmuv3-if00",
         {"baud": DEFAULT_BAUD}),
    ],
)  # fmt: skip
def test_each_spelling_becomes_the_station_uri_and_pymavlink_arguments(
    written, uri, device, options
):
    address = parse_mavlink_url(written)
    assert address.uri == uri
    assert address.connection() == (device, options)
    assert parse_mavlink_url(address.uri) == address  # the station's URI reads back the same
    assert LINKS[uri.partition("://")[0]].__name__ == "_mavlink"  # routed to MAVLink


@pytest.mark.parametrize(
    ("written", "why"),
    [
        ("udp:127.0.0.1", "no port"),
        ("udpout:127.0.0.1:0", "not 1…65535"),
        ("udpin:0.0.0.0:99999", "not 1…65535"),
        ("udpin:0.0.0.0:port", "not 1…65535"),
        ("udpout::14550", "no host; udpout needs the vehicle's address"),
        ("tcp://:5760", "no host"),
        ("udp:bad_host!:14550", "not a host name"),
        ("udp:a:1:2", "malformed"),
        ("/dev/ttyACM0,fast", "baud rate 'fast'"),
        ("/dev/ttyACM0,0", "baud rate '0'"),
        ("serial:/dev/ttyACM0:", "baud rate ''"),
        ("serial:", "malformed"),
        ("serial:/dev/", "no serial device"),
        ("ttyACM0,57600", "absolute path"),
        ("tcpin:0.0.0.0:5760", "tcpin: is not supported"),
        ("http://example.com", "unknown form"),
        ("", "unknown form"),
    ],
)
def test_malformed_addresses_say_what_is_wrong_and_every_form(written, why):
    with pytest.raises(MavlinkUrlError, match="MAVLink URL") as error:
        parse_mavlink_url(written)
    assert why in str(error.value)
    assert str(error.value).endswith("; expected " + FORMS)  # every accepted form
    assert isinstance(error.value, InputError)


def test_a_non_string_is_refused():
    with pytest.raises(MavlinkUrlError):
        parse_mavlink_url(14550)


def test_the_descriptions_say_which_way_the_link_goes():
    assert parse_mavlink_url("udp::14550").describe() == "listen on UDP 0.0.0.0:14550"
    assert parse_mavlink_url("udpout:10.0.0.2:14555").describe() == "send to UDP 10.0.0.2:14555"
    assert parse_mavlink_url("/dev/ttyACM0,57600").describe() == "serial /dev/ttyACM0 at 57600 baud"


def test_pymavlink_opens_the_network_forms_with_these_arguments():
    listen = free_port()
    device, options = parse_mavlink_url(f"udp:127.0.0.1:{listen}").connection()
    inbound = mavutil.mavlink_connection(device, **options)
    try:
        assert inbound.port.getsockname() == ("127.0.0.1", listen)  # it binds: it listens
    finally:
        inbound.close()
    device, options = parse_mavlink_url("udpout:127.0.0.1:14599").connection()
    outbound = mavutil.mavlink_connection(device, **options)
    try:
        assert outbound.destination_addr == ("127.0.0.1", 14599)
    finally:
        outbound.close()
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(1)
        port = server.getsockname()[1]
        device, options = parse_mavlink_url(f"tcp://127.0.0.1:{port}").connection()
        client = mavutil.mavlink_connection(device, **options)
        try:
            peer, _ = server.accept()
            peer.close()
        finally:
            client.close()


def test_a_serial_device_that_is_not_there_is_a_clear_link_error():
    async def scenario():
        with pytest.raises(LinkError, match=r"/dev/ttyACM9.*cannot open"):
            async with open_link(MavlinkAddress("serial", device="/dev/ttyACM9", baud=57600).uri):
                pass

    run(scenario)


def test_udp_host_port_listens_for_a_vehicle_that_sends_to_the_station():
    """A vehicle sends heartbeats to the station's port (PX4 SITL's 14550); the station
    written as MAVProxy writes it, ``udp:HOST:PORT``, hears it over the MAVLink link."""
    port = free_port()
    stop = threading.Event()

    def vehicle():
        out = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1)
        out.mav = mavlink.MAVLink(out, srcSystem=1, srcComponent=1)
        while not stop.wait(0.2):
            out.mav.heartbeat_send(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                mavlink.MAV_STATE_STANDBY,
            )  # fmt: skip
        out.close()

    sender = threading.Thread(target=vehicle, daemon=True)
    sender.start()

    async def scenario():
        uri = parse_mavlink_url(f"udp:127.0.0.1:{port}").uri
        async with open_link(uri, connect_timeout=5.0) as link:
            assert type(link).__name__ == "MavlinkLink"
            return await link.identify()

    try:
        said = run(scenario)
    finally:
        stop.set()
        sender.join(2.0)
    assert said.startswith("MAVLink heartbeat from system 1 component 1: ")
    assert "MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, MAV_STATE_STANDBY, disarmed" in said
