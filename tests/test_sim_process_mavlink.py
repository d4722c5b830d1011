"""``python -m sim_bridge --link mavlink`` as a process, and its mocap-dropout knob.

Hardware-in-the-loop style, started by the launcher as ``groundstation mission --sim
--mavlink …`` starts it: the test talks to the process only through its sockets.
"""

import asyncio
import time
import zlib

import numpy as np
import pytest
from link_fixtures import mission_bundle_bytes

from drivers.errors import LinkError, StartRefusedError
from drivers.link import open_link
from drivers.natnet import NatNetClient, NatNetConfig
from groundstation.cli.launcher import dropout_seconds, sim_arguments
from groundstation.errors import HookgraspError
from groundstation.sim_process import mavlink_port, sim_bridge

KEY = bytes(range(7, 39))


def test_a_bundle_goes_up_signed_through_the_lossy_radio_to_the_mavlink_process(tmp_path):
    keyfile = tmp_path / "mavlink.key"
    keyfile.write_text(KEY.hex())
    bundle = mission_bundle_bytes(plan_id=12)
    arguments = ("flight_3", "--signing-key", str(keyfile), "--radio-loss", "0.2")
    arguments += ("--radio-seed", "1", "--radio-clean-connect")

    async def scenario(port: int):
        uri = f"udpout://127.0.0.1:{port}"
        async with asyncio.timeout(60):
            async with open_link(uri, command_timeout=0.3) as unsigned:
                with pytest.raises(LinkError, match="signs its messages"):
                    await unsigned.upload(bundle, slot=1)  # refused: not signed
            # a START and its ACK each cross the 20 % loss: 3 tries fail together 1 time in 21
            # (CI saw it); 8 tries of 0.3 s, 1 in 3500, all before the 4 s start time
            options = dict(signing_key=keyfile, upload_rate=250.0, command_attempts=8)
            async with open_link(uri, command_timeout=0.3, **options) as link:
                report = await link.upload(bundle, slot=0)
                try:
                    await link.start(0, time.monotonic() + 4.0)
                    verdict = "ACCEPTED"
                except StartRefusedError as error:
                    verdict = error.status.name
                return report, verdict, link.statistics()

    with sim_bridge(*arguments, link="mavlink") as (port, _natnet, _news):
        report, verdict, statistics = asyncio.run(scenario(port))
    print(
        f"\nMAVLink upload to sim_bridge at 20 % loss: {report.size} bytes, "
        f"{report.packets} TUNNEL messages, {report.resent} resent, {report.duration:.3f} s; "
        f"start {verdict}"
    )
    assert report.crc == zlib.crc32(bundle) and report.resent > 0
    assert verdict in ("ACCEPTED", "GEOFENCE")  # the synthetic path may leave flight_3's fence
    assert statistics.connected and statistics.latency > 0


def test_mission_options_become_sim_bridge_options():
    from types import SimpleNamespace

    Args = SimpleNamespace(mocap_dropout=["3:2", (10.0, 0.5)], signing_key="k.key")

    assert sim_arguments(Args) == [
        "--radio-clean-connect", "--mocap-dropout", "3:2", "--mocap-dropout", "10.0:0.5",
        "--signing-key", "k.key",
    ]  # fmt: skip
    assert dropout_seconds(Args) == 2.5
    assert mavlink_port("udpout:127.0.0.1:14560") == 14560
    assert mavlink_port("udpout://127.0.0.1") == 0
    with pytest.raises(HookgraspError):
        mavlink_port("serial:/dev/ttyUSB0")


def test_a_mocap_dropout_silences_natnet_for_its_span():
    async def frames_for(port: int, seconds: float) -> list[float]:
        config = NatNetConfig(
            server_address="127.0.0.1",
            local_address="127.0.0.1",
            command_port=port,
            data_port=0,
            multicast=False,
            required_bodies=("drone",),
            frame_timeout=10.0,
        )
        stamps = []
        async with NatNetClient(config) as client:
            end = time.monotonic() + seconds
            async for frame in client.frames():
                stamps.append(frame.server_time)
                if time.monotonic() > end:
                    break
        return stamps

    arguments = ("flight_3", "--natnet-rate", "120", "--mocap-dropout", "2:1.5")
    with sim_bridge(*arguments) as (_, natnet, _news):
        stamps = np.array(asyncio.run(asyncio.wait_for(frames_for(natnet, 5.0), 30.0)))
    gaps = np.diff(stamps)
    assert stamps[-1] > 3.5 + 0.5, "the stream did not come back after the dropout"
    assert np.count_nonzero(gaps > 0.5) == 1
    [where] = np.flatnonzero(gaps > 0.5)
    assert stamps[where] == pytest.approx(2.0, abs=0.02)
    # the stream resumes with the first frame at or after 3.5 s of world time; a world that
    # lags real time on a loaded machine skips frames, so that one may come a few late
    assert 3.5 - 0.02 <= stamps[where + 1] <= 3.5 + 0.1
