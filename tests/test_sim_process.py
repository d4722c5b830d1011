"""``python -m sim_bridge`` as a process: unmodified cflib, NatNet client, terrain news, SIGTERM.

Hardware-in-the-loop style: the test talks to the process only through its sockets, as the
station does. Every wait has a timeout, and the process is killed if anything hangs.
"""

import asyncio
import json
import os
import re
import selectors
import signal
import socket
import subprocess
import sys
import threading
import time

import cflib.crtp
import numpy as np
import pytest
from cflib.crazyflie import Crazyflie
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.natnet import NatNetClient, NatNetConfig
from groundstation.config.mission_file import load_mission, shipped_missions
from groundstation.twin.terrain import Terrain
from sim_bridge.terrain_news import TerrainNewsServer, nodes_to_array

STARTUP_TIMEOUT = 60.0


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture
def sim_process():
    ports = {"--port": free_udp_port(), "--natnet-port": free_udp_port()}
    ports["--news-port"] = free_udp_port()
    command = [sys.executable, "-m", "sim_bridge", "flight_3"]
    for option, port in ports.items():
        command += [option, str(port)]
    process = subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=os.environ | {"PYTHONUNBUFFERED": "1"},
    )
    try:
        selector = selectors.DefaultSelector()
        selector.register(process.stdout, selectors.EVENT_READ)
        assert selector.select(STARTUP_TIMEOUT), "sim_bridge printed nothing"
        banner = process.stdout.readline()
        assert f"udp://127.0.0.1:{ports['--port']}" in banner, banner
        yield process, ports, banner
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(5)


def test_the_process_serves_cflib_and_natnet_and_stops_cleanly_on_sigterm(sim_process, tmp_path):
    process, ports, banner = sim_process
    assert f"natnet 127.0.0.1:{ports['--natnet-port']}" in banner
    assert f"terrain news 127.0.0.1:{ports['--news-port']}" in banner

    cflib.crtp.init_drivers()
    cf = Crazyflie(rw_cache=str(tmp_path))
    done, failure = threading.Event(), []
    cf.fully_connected.add_callback(lambda uri: done.set())
    cf.connection_failed.add_callback(lambda uri, why: (failure.append(why), done.set()))
    cf.open_link(f"udp://127.0.0.1:{ports['--port']}")
    try:
        assert done.wait(15.0), "cflib did not finish connecting"
        assert not failure, failure
        assert cf.param.get_value("mission.slots") == "2"
        assert "stateEstimate" in cf.log.toc.toc
    finally:
        cf.close_link()

    async def read_poses():
        config = NatNetConfig(
            server_address="127.0.0.1",
            local_address="127.0.0.1",
            command_port=ports["--natnet-port"],
            data_port=0,
            multicast=False,
            required_bodies=("drone", "rod", "payload"),
            frame_timeout=5.0,
        )
        frames = []
        async with NatNetClient(config) as client:
            async for frame in client.frames():
                frames.append(frame)
                if len(frames) >= 50:
                    break
        return frames

    frames = asyncio.run(asyncio.wait_for(read_poses(), 20.0))
    start = load_mission(shipped_missions()["flight_3"]).drone_start.position_m
    drone = np.array([f.bodies["drone"].position for f in frames])
    rod = np.array([f.bodies["rod"].position for f in frames])
    assert np.allclose(drone, start, atol=1e-3)  # on its stand, motors off
    assert np.allclose(rod, drone, atol=1e-6)  # the rod's joint is at the drone's CoM
    payload = np.array([f.bodies["payload"].position for f in frames])
    assert np.linalg.norm(payload[-1] - payload[0]) > 0.01  # the UGV is driving

    process.send_signal(signal.SIGTERM)
    assert process.wait(15.0) == 0
    # its last word, which the launcher reads: how far the world fell behind real time
    assert re.search(
        r"stopped at world time [0-9.]+ s; worst lag behind real time [0-9.]+ s",
        process.stdout.read(),
    )


def test_a_station_streaming_poses_takes_off_and_the_pose_loss_failsafe_lands(
    sim_process, tmp_path
):
    """The station's loop in miniature: NatNet poses in, external poses out over cflib."""
    process, ports, _ = sim_process
    cflib.crtp.init_drivers()
    cf = Crazyflie(rw_cache=str(tmp_path))
    done = threading.Event()
    cf.fully_connected.add_callback(lambda uri: done.set())
    cf.open_link(f"udp://127.0.0.1:{ports['--port']}")
    config = NatNetConfig(
        server_address="127.0.0.1",
        local_address="127.0.0.1",
        command_port=ports["--natnet-port"],
        data_port=0,
        multicast=False,
        required_bodies=("drone", "rod"),
        frame_timeout=5.0,
    )

    async def station() -> list[tuple[float, float, np.ndarray]]:
        track = []
        async with NatNetClient(config) as client:
            started = time.monotonic()
            sent, took_off = 0.0, False
            async for frame in client.frames():
                now = time.monotonic() - started
                pose = frame.bodies["drone"]
                track.append((now, np.array(pose.position)))
                if now < 2.5 and now - sent >= 0.02:  # 50 Hz, then the stream stops
                    cf.extpos.send_extpose(*pose.position, *pose.quaternion_xyzw)
                    sent = now
                if now >= 0.3 and not took_off:  # poses have reached the drone
                    cf.high_level_commander.takeoff(pose.position[2], 0.5)
                    took_off = True
                if now > 7.5:
                    return track
        return track

    try:
        assert done.wait(15.0), "cflib did not finish connecting"
        track = asyncio.run(asyncio.wait_for(station(), 30.0))
    finally:
        cf.close_link()
    start = np.array(load_mission(shipped_missions()["flight_3"]).drone_start.position_m)
    hover = np.array([p for t, p in track if 1.5 < t < 2.5])
    late = np.array([p for t, p in track if t > 7.0])
    print(
        f"\nhover error {np.abs(hover - start).max() * 1e3:.1f} mm; 4.5 s after the stream "
        f"stopped the drone is at z = {late[:, 2].mean():.3f} m"
    )
    assert np.abs(hover - start).max() < 0.05  # it took off and holds its pose
    assert np.abs(hover - start).max() > 1e-4  # … off its stand
    assert late[:, 2].mean() < start[2] - 0.3  # no poses: hover 1 s, then land
    process.send_signal(signal.SIGTERM)
    assert process.wait(15.0) == 0


def test_terrain_news_replays_revealed_parts_and_pushes_new_ones():
    terrain = Terrain(seed=4)
    terrain.reveal(2)

    async def scenario():
        async with TerrainNewsServer(terrain, port=0) as news:
            loop = asyncio.get_running_loop()
            received: asyncio.Queue = asyncio.Queue()

            class Client(asyncio.DatagramProtocol):
                def datagram_received(self, data, addr):
                    received.put_nowait(json.loads(data))

            transport, _ = await loop.create_datagram_endpoint(Client, local_addr=("127.0.0.1", 0))
            try:
                transport.sendto(b"not json", news.address)
                transport.sendto(json.dumps({"type": "subscribe"}).encode(), news.address)
                first = await asyncio.wait_for(received.get(), 5.0)
                terrain.reveal(4)
                news.reveal(4, 3.5)
                second = await asyncio.wait_for(received.get(), 5.0)
            finally:
                transport.close()
            return news.malformed, first, second

    malformed, first, second = asyncio.run(scenario())
    assert malformed == 1
    assert (first["part"], second["part"], second["time"]) == (2, 4, 3.5)
    truth = terrain.node_heights(revealed_only=False)
    for message in (first, second):
        grid = nodes_to_array(message, truth.shape)
        known = ~np.isnan(grid)
        assert known.any()
        np.testing.assert_allclose(grid[known], truth[known], atol=1e-5)
        assert message["spacing"] == terrain.spec.spacing


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200) | st.text(max_size=60).map(str.encode))
def test_any_datagram_to_the_news_server_is_served_or_counted_never_a_crash(data):
    news = TerrainNewsServer(Terrain(seed=None), port=0)
    news.datagram_received(data, ("127.0.0.1", 9))
    assert news.malformed + len(news.clients) <= 1


def test_the_world_never_runs_ahead_of_real_time_times_speed():
    from sim_bridge.firmware import DroneFirmware
    from sim_bridge.world_runner import WorldRunner, scenario_with_drone

    runner = WorldRunner(
        scenario_with_drone(load_mission(shipped_missions()["flight_3"])), DroneFirmware()
    )

    async def scenario():
        stop = asyncio.Event()
        task = asyncio.create_task(runner.run(speed=2.0, stop=stop))
        started = time.monotonic()
        await asyncio.sleep(1.0)
        stop.set()
        await asyncio.wait_for(task, 5.0)
        return time.monotonic() - started

    wall = asyncio.run(scenario())
    print(f"\nworld time {runner.time:.3f} s in {wall:.3f} s wall at speed 2")
    assert 0 < runner.time <= 2.0 * wall + runner.period
