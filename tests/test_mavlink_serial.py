"""A serial MAVLink link (a telemetry radio on ``/dev/tty…``), through the station's real
:class:`~drivers.mavlink.link.MavlinkLink` and pyserial, on a pseudo-terminal.

The terminal's other end is relayed frame by frame to the fake MAVLink vehicle on UDP
loopback (the fake reads whole frames per datagram, a serial line carries a byte stream), so
the link connects, arms and uploads exactly as it would over a radio on a USB port.
"""

import asyncio
import os
import select
import socket
import threading
import time
import tty
import zlib

from link_fixtures import mission_bundle_bytes, run
from pymavlink.dialects.v20 import common as mavlink

from drivers.link import open_link
from sim_bridge.fake_mavlink import FakeMavlinkVehicle
from sim_bridge.firmware_interface import MocapEchoFirmware

FAST = dict(connect_timeout=3.0, command_timeout=0.3, command_attempts=3)


class SerialRelay(threading.Thread):
    """The far end of a pseudo-terminal, its frames to and from a UDP vehicle."""

    def __init__(self, master: int, vehicle: tuple[str, int]) -> None:
        super().__init__(daemon=True)
        self.master, self.vehicle = master, vehicle
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind(("127.0.0.1", 0))
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.frames = {"to vehicle": 0, "to station": 0}
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            ready, _, _ = select.select([self.master, self.socket], [], [], 0.05)
            if self.master in ready:
                for message in self.parser.parse_buffer(os.read(self.master, 4096)) or ():
                    if message.get_type() != "BAD_DATA":
                        self.socket.sendto(message.get_msgbuf(), self.vehicle)
                        self.frames["to vehicle"] += 1
            if self.socket in ready:
                os.write(self.master, self.socket.recv(65536))
                self.frames["to station"] += 1


def test_the_station_arms_and_uploads_over_a_serial_line(tmp_path):
    bundle = mission_bundle_bytes(plan_id=4)
    master, slave = os.openpty()
    tty.setraw(slave)  # a radio's port: bytes as they are, no line discipline
    device = os.ttyname(slave)

    async def scenario():
        async with FakeMavlinkVehicle(MocapEchoFirmware(), port=0) as fake:
            host, port = fake.uri.removeprefix("udpout://").split(":")
            relay = SerialRelay(master, (host, int(port)))
            relay.start()
            try:
                async with open_link(f"serial://{device}:57600", **FAST) as link:
                    await link.arm()
                    report = await link.upload(bundle, slot=0)
                    await link.start(0, at_time=time.monotonic() + 1.0)
                    return report, fake.verified_crc(0), relay.frames
            finally:
                relay.stop.set()
                await asyncio.to_thread(relay.join, 1.0)

    try:
        report, confirmed, frames = run(scenario)
    finally:
        os.close(master)
        os.close(slave)
    print(f"\nserial MAVLink on {device}: {report}; relayed {frames}")
    assert confirmed == report.crc == zlib.crc32(bundle)
    assert frames["to vehicle"] > report.packets and frames["to station"] > 0
