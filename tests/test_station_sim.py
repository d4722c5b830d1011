"""End to end: ``python -m sim_bridge`` as a process on loopback, the station through the real
drivers (unmodified cflib over the fake radio, the NatNet client, terrain news).

Slow: the cold plan alone takes tens of seconds on a shared machine, then the mission flies
for real time. Run with ``-m slow -s`` to see the summary.
"""

import asyncio

import pytest

from groundstation.launcher import sim_bridge
from groundstation.mission.report import StationOptions
from groundstation.mission.state_machine import MissionTiming
from groundstation.mission_file import default_mission, load_mission, shipped_missions
from groundstation.station import run_mission
from logs import Topic, open_log


def fly_sim(tmp_path, *arguments: str, mission: str | None = None, timing=None):
    """Fly ``mission`` (a shipped name; default: the default mission) against sim_bridge."""
    extra = () if mission is None else ("--mission", mission)
    with sim_bridge(*arguments, *extra) as (crazyflie, natnet, news):
        options = StationOptions(
            mission=default_mission()
            if mission is None
            else load_mission(shipped_missions()[mission]),
            drone_uri=f"udp://127.0.0.1:{crazyflie}",
            log_path=tmp_path / "flight.mcap",
            natnet_command_port=natnet,
            news_address=("127.0.0.1", news),
            link_options={"cache_dir": tmp_path, "upload_rate": 450.0},
            timing=timing
            or MissionTiming(first_plan_lead_s=90.0, replan_lead_s=6.0, refresh_lead_s=20.0),
            status=lambda line: print(line, flush=True),
        )

        async def bounded():
            async with asyncio.timeout(600):
                return await run_mission(options)

        return asyncio.run(bounded())


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="on the revealed rough terrain the station's forecast is 0.5-1.5 m off; the hook "
    "misses and the safety monitor lands on tracking error (see the note of issue 3)",
)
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


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="flight 1's payload faces backwards (135°): eq. (9)'s side branch brings the hook "
    "in along the payload's y axis, and the twin's loop can only be threaded along x",
)
def test_a_flat_floor_mission_flies_end_to_end(tmp_path):
    summary = fly_sim(tmp_path, "--natnet-rate", "120", mission="flight_1")
    print("\n" + summary.report())
    assert summary.timings["plan"].count >= 1
    assert summary.grasped, summary.outcome
