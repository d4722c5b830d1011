"""End to end: ``python -m sim_bridge`` as a process on loopback, the station through the real
drivers (unmodified cflib over the fake radio, the NatNet client, terrain news).

Slow: the cold plan alone takes tens of seconds on a shared machine, then the mission flies
for real time. Run with ``-m slow -s`` to see the summary.
"""

import asyncio

import pytest

from groundstation.config.mission_file import default_mission, load_mission, shipped_missions
from groundstation.mission.options import StationOptions
from groundstation.mission.timing import MissionTiming
from groundstation.sim_process import sim_bridge, sim_link
from groundstation.station import run_mission
from logs import Topic, open_log


def fly_sim(
    tmp_path, *arguments: str, mission: str | None = None, timing=None, link: str = "crazyflie"
):
    """Fly ``mission`` (a shipped name; default: the default mission) against sim_bridge,
    through cflib (``link="crazyflie"``) or pymavlink (``link="mavlink"``)."""
    extra = () if mission is None else (mission,)
    with sim_bridge(*arguments, *extra, link=link) as (drone, natnet, news):
        uri, link_options = sim_link(link, drone)
        if link == "crazyflie":
            link_options["cache_dir"] = tmp_path
        options = StationOptions(
            mission=default_mission()
            if mission is None
            else load_mission(shipped_missions()[mission]),
            drone_uri=uri,
            log_path=tmp_path / "flight.mcap",
            natnet_command_port=natnet,
            news_address=("127.0.0.1", news),
            link_options=link_options,
            timing=timing or MissionTiming(),
            status=lambda line: print(line, flush=True),
        )

        async def bounded():
            async with asyncio.timeout(600):
                return await run_mission(options)

        return asyncio.run(bounded())


@pytest.mark.slow
def test_the_rough_terrain_mission_flies_end_to_end(tmp_path):
    summary = fly_sim(tmp_path, "--natnet-rate", "120")
    print("\n" + summary.report())
    log = open_log(summary.log_path)
    topics = set(log.topics())
    for topic in (Topic.PLAN, Topic.GAINS, Topic.FORECAST, Topic.BUNDLE, Topic.TIMING):
        assert topic in topics, topic
    assert any(a.name.startswith("bundle_") for a in log.attachments())
    assert summary.timings["plan"].count >= 1
    assert summary.grasped, summary.outcome
    assert summary.delivered, summary.delivery_error_m


@pytest.mark.slow
def test_the_rough_terrain_mission_flies_end_to_end_over_mavlink(tmp_path):
    summary = fly_sim(tmp_path, "--natnet-rate", "120", link="mavlink")
    print("\n" + summary.report())
    assert any(a.name.startswith("bundle_") for a in open_log(summary.log_path).attachments())
    assert summary.grasped, summary.outcome
    assert summary.delivered, summary.delivery_error_m


@pytest.mark.slow
def test_the_rough_terrain_mission_flies_through_5_percent_loss_and_20_ms(tmp_path):
    summary = fly_sim(
        tmp_path, "--natnet-rate", "120", "--radio-loss", "0.05", "--radio-latency", "0.02",
        "--radio-seed", "3", "--radio-clean-connect",
    )  # fmt: skip
    print("\n" + summary.report())
    assert summary.grasped, summary.outcome
    assert summary.delivered, summary.delivery_error_m


@pytest.mark.slow
def test_a_flat_floor_mission_flies_end_to_end(tmp_path):
    """Flight 1 (payload facing backwards, grasped along the loop's axis). Measured in two
    runs: grasped at 6.53 s, delivered 0.5 / 0.9 cm from the target. Its landing is not
    confirmed: the payload stands on the floor under the hook and props the drone up."""
    summary = fly_sim(tmp_path, "--natnet-rate", "120", mission="flight_1")
    print("\n" + summary.report())
    assert summary.timings["plan"].count >= 1
    assert summary.grasped, summary.outcome
    assert summary.delivered, summary.delivery_error_m
