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
    reason="fails two ways in two runs while the twin's terrain handling is being reworked: "
    "(1) the station's forecast on the revealed rough terrain is 0.2-0.75 m off (75 cm at "
    "the plan's start, 50 cm near the grasp, too close to replan); the hook, within 1.2 cm "
    "of its plan from 3 s to 11 s into it, misses (51 cm at the planned grasp) and the "
    "safety monitor lands on tracking error 0.5 m; (2) while waiting for the plan's start "
    "the drone is found at (2.51, 1.26, 0.26) m, 1 cm outside the geofence, and lands "
    "(see the note of issue 3)",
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
def test_a_flat_floor_mission_flies_end_to_end(tmp_path):
    """Flight 1 (payload facing backwards, grasped along the loop's axis). Measured in two
    runs: plan 2 (refreshed before the start) grasped, seen at 10.44 / 10.43 s, hook 1.1 /
    0.6 cm from its plan at the planned grasp, delivered 0.6 / 1.6 cm from the target."""
    summary = fly_sim(tmp_path, "--natnet-rate", "120", mission="flight_1")
    print("\n" + summary.report())
    assert summary.timings["plan"].count >= 1
    assert summary.grasped, summary.outcome
