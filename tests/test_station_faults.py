"""The station against the fakes on loopback: real drivers, real cflib, a scripted world.

The drone is :class:`~sim_bridge.firmware_interface.MocapEchoFirmware` behind the fake radio;
the motion capture is the fake NatNet server playing a scripted scene: the drone hovering at
the mission's start pose with the rod hanging, the UGV, trailer and payload standing where
the mission starts them. The scene reacts to the firmware: it descends once a land command
arrived, and it injects the fault under test relative to the take-off command. The pipeline
runs for real in its worker process (it is still planning when the faults strike). The
pre-flight battery check is tried on a station of its own, with a link that is up.
"""

import asyncio
import math
from types import SimpleNamespace

import numpy as np
import pytest

from drivers.link import Telemetry
from groundstation import __version__
from groundstation.config.mission_file import default_mission
from groundstation.mission.logbook import StationLog
from groundstation.mission.options import StationOptions
from groundstation.mission.state_machine import Phase
from groundstation.mission.timing import MissionTiming
from groundstation.scenario import Scenario
from groundstation.station import Station, run_mission
from groundstation.twin.predictor import measure
from logs import Topic, open_log
from sim_bridge.fake_crazyflie import FakeCrazyflie
from sim_bridge.firmware_interface import MocapEchoFirmware
from sim_bridge.natnet_server import FakeNatNetConfig, FakeNatNetServer
from sim_bridge.radio import RadioModel

BODIES = ("drone", "rod", "ugv", "trailer", "payload")
FAULT_AFTER_TAKEOFF = 1.5
"""Seconds from the take-off command to the fault."""


def _xyzw(body) -> tuple:
    w, x, y, z = body.quaternion
    return tuple(body.position), (x, y, z, w)


class ScriptedScene:
    """The mocap's scene, reacting to what the fake firmware received."""

    def __init__(self, firmware: MocapEchoFirmware, start, fault) -> None:
        self.firmware = firmware
        self.start = np.asarray(start, dtype=float)
        self.fault = fault
        ugv = measure(Scenario.from_mission(default_mission()).world)
        self.ground = {"ugv": _xyzw(ugv.car), "trailer": _xyzw(ugv.trailer),
                       "payload": _xyzw(ugv.payload)}  # fmt: skip
        self.takeoff_at: float | None = None
        self.land_at: float | None = None
        self.faulted = False

    def poses(self, t: float) -> dict:
        kinds = [c.kind for c in self.firmware.commands]
        if self.takeoff_at is None and "takeoff" in kinds:
            self.takeoff_at = t
        if self.land_at is None and "land" in kinds:
            self.land_at = t
        drone = self.start.copy()
        if self.land_at is not None:
            drone[2] = max(0.05, drone[2] - 0.6 * (t - self.land_at))
        poses = dict(self.ground)
        poses["drone"] = (tuple(drone), (0.0, 0.0, 0.0, 1.0))
        poses["rod"] = (tuple(drone - [0, 0, 0.3]), (0.0, 0.0, 0.0, 1.0))
        if self.takeoff_at is not None and t >= self.takeoff_at + FAULT_AFTER_TAKEOFF:
            return self.fault(self, t - self.takeoff_at - FAULT_AFTER_TAKEOFF, poses)
        return poses


def mocap_dropout(scene, since: float, poses: dict) -> dict:
    """No drone or rod for 1 s."""
    if since < 1.0:
        poses = {k: v for k, v in poses.items() if k not in ("drone", "rod")}
    return poses


def radio_cut(radio: RadioModel):
    def fault(scene, since: float, poses: dict) -> dict:
        if not scene.faulted:
            scene.faulted = True
            radio.blackout(asyncio.get_running_loop().time(), 60.0)
        return poses

    return fault


async def fly(tmp_path, make_fault, timing: MissionTiming, mission=None, interrupt_s=None):
    """Fly against the fakes; with ``interrupt_s``, cancel the run (Ctrl-C) that long after
    the take-off command and return no summary."""
    firmware = MocapEchoFirmware()
    radio = RadioModel.create()
    mission = mission or default_mission()
    scene = ScriptedScene(firmware, mission.drone_start.position_m, make_fault(radio))
    async with FakeCrazyflie(firmware, radio, port=0) as fake:
        config = FakeNatNetConfig(bodies=BODIES, command_port=0, rate=240.0)
        async with FakeNatNetServer(config, scene.poses) as server:
            options = StationOptions(
                mission=mission,
                drone_uri=fake.uri,
                log_path=tmp_path / "flight.mcap",
                natnet_command_port=server.command_address[1],
                link_options={"cache_dir": tmp_path},
                timing=timing,
            )
            async with asyncio.timeout(90):
                if interrupt_s is None:
                    summary = await run_mission(options)
                else:
                    run = asyncio.create_task(run_mission(options))
                    while scene.takeoff_at is None:
                        await asyncio.sleep(0.05)
                    await asyncio.sleep(interrupt_s)
                    run.cancel()
                    with pytest.raises(asyncio.CancelledError):
                        await run
                    summary = None
    return summary, firmware


def phases(summary) -> list[Phase]:
    return [t.to_phase for t in summary.transitions if t.to_phase != t.from_phase]


def event_reasons(path) -> list[str]:
    log = open_log(path)
    return [m.message.reason for m in log.messages([Topic.EVENTS])]


def test_a_mocap_dropout_holds_then_lands_with_a_complete_log(tmp_path):
    summary, firmware = asyncio.run(
        fly(tmp_path, lambda radio: mocap_dropout, MissionTiming(land_timeout_s=6.0))
    )
    print("\n" + summary.report())
    assert "safety: mocap lost" in summary.outcome
    assert phases(summary)[:3] == [Phase.PREFLIGHT, Phase.TAKEOFF, Phase.PLAN]
    assert phases(summary)[-3:] == [Phase.HOLD, Phase.LAND, Phase.DONE]
    assert "landing not confirmed" not in summary.outcome  # seen landed in the mocap
    kinds = [c.kind for c in firmware.commands]
    assert kinds.index("arm") < kinds.index("takeoff") < kinds.index("land")
    assert firmware.poses["drone"] > 50 and firmware.poses["rod"] > 20
    log = open_log(summary.log_path)
    topics = set(log.topics())
    for topic in (Topic.EVENTS, Topic.POSE_DRONE, Topic.POSE_HOOK, Topic.POSE_PAYLOAD,
                  Topic.ROD_ANGLES, Topic.LINK):  # fmt: skip
        assert topic in topics, topic
    reasons = event_reasons(summary.log_path)
    assert any("mocap dropout" in r for r in reasons)
    assert any("mocap lost" in r for r in reasons)
    assert "toml" in log.metadata()["mission"]
    assert not summary.grasped and summary.log_dropped == 0


def test_a_radio_cut_lands_and_reports_it_without_a_traceback(tmp_path):
    summary, firmware = asyncio.run(fly(tmp_path, radio_cut, MissionTiming(land_timeout_s=2.0)))
    print("\n" + summary.report())
    assert "safety: link lost" in summary.outcome
    assert phases(summary)[-2:] == [Phase.LAND, Phase.DONE]
    assert "land" not in [c.kind for c in firmware.commands]  # the radio is dead
    assert any("link lost" in r for r in event_reasons(summary.log_path))


@pytest.mark.parametrize("uri", ["ftp://127.0.0.1:1", "127.0.0.1"])
def test_bad_options_are_refused(tmp_path, uri):
    from groundstation.errors import ConfigError

    with pytest.raises(ConfigError, match="drone_uri"):
        StationOptions(default_mission(), uri, tmp_path / "x.mcap")


def test_an_infeasible_mission_is_refused_before_take_off_with_its_reason(tmp_path):
    """A grasp window 0.3–0.5 s after the start: no drone reaches the payload that soon."""
    from dataclasses import replace

    mission = default_mission()
    mission = replace(mission, grasp=replace(mission.grasp, window_s=(0.3, 0.5)))
    summary, firmware = asyncio.run(
        fly(tmp_path, lambda radio: lambda scene, since, poses: poses, MissionTiming(), mission)
    )
    print("\n" + summary.report())
    assert "before take-off" in summary.outcome and "infeasible" in summary.outcome
    assert "takeoff" not in [c.kind for c in firmware.commands]
    assert phases(summary)[-1] is Phase.DONE
    assert any("infeasible" in r for r in event_reasons(summary.log_path))


def test_ctrl_c_lands_the_drone_and_closes_the_log(tmp_path):
    _, firmware = asyncio.run(
        fly(tmp_path, lambda radio: lambda scene, since, poses: poses, MissionTiming(),
            interrupt_s=1.0)
    )  # fmt: skip
    kinds = [c.kind for c in firmware.commands]
    assert kinds.index("takeoff") < kinds.index("land")
    log = open_log(tmp_path / "flight.mcap")
    assert not log.recovered  # closed properly: summary and footer written
    assert any("landing" in r for r in event_reasons(log.path))


class LinkUp:
    """What the pre-flight check asks of a link that is up."""

    def statistics(self) -> SimpleNamespace:
        return SimpleNamespace(connected=True, lost=False)


@pytest.mark.parametrize(
    "battery, problem",
    [
        (None, None),  # no telemetry yet
        (math.nan, None),  # no reading (MAVLink's "unknown" too)
        (math.inf, None),
        (-math.inf, None),
        (3.9, None),
        (3.2, "battery at 3.20 V"),
    ],
)
def test_a_non_finite_battery_reading_is_unknown_like_a_missing_one(tmp_path, battery, problem):
    options = StationOptions(
        mission=default_mission(), drone_uri="udp://127.0.0.1:1", log_path=tmp_path / "f.mcap"
    )

    async def problems() -> tuple[str, ...]:
        log = StationLog.open(options.log_path, options.log_metadata(__version__))
        try:
            station = Station(options, log)
            station.link = LinkUp()
            if battery is not None:
                zeros = np.zeros(3)
                station.telemetry = Telemetry(
                    0.0, 0.0, zeros, zeros, zeros, zeros[:2], battery, 0, 0
                )
            return station.preflight_problems()
        finally:
            log.close()

    found = [p for p in asyncio.run(problems()) if p.startswith("battery")]
    assert found == ([problem] if problem else [])
