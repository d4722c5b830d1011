"""Everything one run of the station is told: :class:`StationOptions`."""

import math
import platform
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from drivers.link import LINKS
from drivers.protocol.natnet import DEFAULT_MULTICAST_GROUP
from groundstation.config.mission_file import Mission, mission_to_toml
from groundstation.config.mocap_axes import BodyNames, UpAxis
from groundstation.errors import ConfigError
from groundstation.estimate.tracks import GraspCriteria, TrackingFilter
from groundstation.mission.guidance import GuidanceSettings
from groundstation.mission.release import ReleaseSettings
from groundstation.mission.safety import SafetyLimits
from groundstation.mission.timing import MissionTiming

__all__ = ["UGV_TRACKING", "StationOptions"]

UGV_TRACKING = TrackingFilter(position_gain=0.5, velocity_gain=0.167, angular_gain=0.5)
"""Critically damped gains of the UGV bodies' trackers (:attr:`StationOptions.ugv_tracking`)."""


@dataclass(frozen=True)
class StationOptions:
    """Everything one run of the station needs.

    Attributes
    ----------
    mission
        The parsed mission file.
    drone_uri
        ``udp://host:port`` (the fake) or ``radio://…`` (a Crazyflie).
    natnet_server, natnet_command_port, natnet_data_port, natnet_local_address
        The NatNet server's address and command port [UDP], the local data port (0: unicast
        to an OS-chosen port), and the local interface.
    natnet_multicast, natnet_multicast_group
        Join the server's multicast group instead of unicast, and which group.
    natnet_stream_port
        The server's port frames come from [UDP], or None: learnt after the handshake
        (:attr:`drivers.natnet.NatNetConfig.stream_port`).
    up_axis
        The mocap's up axis; Y-up poses are turned into the z-up world as they enter the
        station (:mod:`groundstation.config.mocap_axes`).
    bodies
        Rigid-body names (or streaming ids).
    log_path
        The MCAP file to write.
    news_address
        (host, port) of the world's terrain-news server; None without terrain news.
    radio_loss, radio_latency_s, radio_blackout_s, mocap_dropout_s, seed
        Fault knobs of the simulated hardware: the launcher passes them to ``sim_bridge``;
        the station records them in the log and the summary.
    rerun
        Open the finished log in the Rerun viewer.
    timing, safety, tracking, grasp
        The state machine's clocks, the safety limits (None: from the mission's arena),
        the trackers' gains and the grasp test.
    ugv_tracking
        The trackers' gains for the UGV's bodies (car, trailer, payload, dolly), which
        start the twin: faster than the drone's, since their lag costs forecast error (one
        second ahead on rough terrain at 0.85 m/s and 120 Hz: the drone's gains put the
        twin 1.4 cm off in the median, these 1.0 cm, a perfect mocap 0.7 cm, with the
        UGV's steering known).
    pose_rate_hz
        Rate of external poses sent to the drone [Hz].
    drift_threshold_m
        Payload distance from its forecast that asks for a replan [m].
    guidance
        Terminal guidance before the grasp and the missed-grasp test.
    release
        How the payload is set down at the target and the hook backed out.
    landed_height_m
        The drone counts as landed when its hook is below this height and the drone nearly
        still [m, world z] (the hook touches the ground first, on rough terrain up to
        0.12 m above the floor).
    link_options
        Extra options of the drone link's ``connect``.
    compile_functions
        Compile the planner's CasADi functions to C (faster solves, slower start).
    status
        Called with a one-line status about twice a second (the CLI's live status line).
    """

    mission: Mission
    drone_uri: str
    log_path: Path
    natnet_server: str = "127.0.0.1"
    natnet_command_port: int = 1510
    natnet_data_port: int = 0
    natnet_local_address: str = "127.0.0.1"
    natnet_multicast: bool = False
    natnet_multicast_group: str = DEFAULT_MULTICAST_GROUP
    natnet_stream_port: int | None = None
    up_axis: UpAxis = UpAxis.Z
    bodies: BodyNames = field(default_factory=BodyNames)
    news_address: tuple[str, int] | None = None
    radio_loss: float = 0.0
    radio_latency_s: float = 0.0
    radio_blackout_s: float = 0.0
    mocap_dropout_s: float = 0.0
    seed: int = 0
    rerun: bool = False
    timing: MissionTiming = field(default_factory=MissionTiming)
    safety: SafetyLimits | None = None
    tracking: TrackingFilter = field(default_factory=TrackingFilter)
    ugv_tracking: TrackingFilter = field(default_factory=lambda: UGV_TRACKING)
    grasp: GraspCriteria = field(default_factory=GraspCriteria)
    pose_rate_hz: float = 100.0
    drift_threshold_m: float = 0.05
    guidance: GuidanceSettings = field(default_factory=GuidanceSettings)
    release: ReleaseSettings = field(default_factory=ReleaseSettings)
    landed_height_m: float = 0.25
    link_options: Mapping[str, object] = field(default_factory=dict)
    compile_functions: bool = True
    status: Callable[[str], None] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.mission, Mission):
            raise ConfigError(f"mission: expected a Mission, got {type(self.mission).__name__}")
        scheme = self.drone_uri.partition("://")[0]
        if scheme not in LINKS:
            known = ", ".join(f"{name}://…" for name in LINKS)
            raise ConfigError(f"drone_uri: expected one of {known}, got {self.drone_uri!r}")
        for name in ("pose_rate_hz", "drift_threshold_m", "landed_height_m"):
            if not 0 < getattr(self, name) < math.inf:
                raise ConfigError(f"{name}: expected > 0, got {getattr(self, name)!r}")
        object.__setattr__(self, "log_path", Path(self.log_path))

    def faults(self) -> dict[str, float]:
        """The faults asked of the simulated hardware (zero: none)."""
        return {
            "radio_loss": self.radio_loss,
            "radio_latency_s": self.radio_latency_s,
            "radio_blackout_s": self.radio_blackout_s,
            "mocap_dropout_s": self.mocap_dropout_s,
            "seed": float(self.seed),
        }

    def log_metadata(self, version: str) -> dict[str, dict[str, str]]:
        """The flight log's metadata records: mission file, versions, link and faults."""
        return {
            "mission": {"name": self.mission.name, "toml": mission_to_toml(self.mission)},
            "versions": {"hookgrasp": version, "python": platform.python_version()},
            "station": {
                "drone_uri": self.drone_uri,
                "natnet": f"{self.natnet_server}:{self.natnet_command_port}",
                "mocap_up_axis": self.up_axis.value,
                "bodies": repr(self.bodies),
                "faults": repr(self.faults()),
            },
        }

    def safety_limits(self) -> SafetyLimits:
        """The safety limits: given, or from the mission's arena."""
        arena = self.mission.arena
        return self.safety or SafetyLimits.for_arena(arena.min_m, arena.max_m)
