"""Hardware profiles: read like mission files, and the command line's flags over them.

No hardware is touched: a profile becomes the station's options (and its NatNet client's
configuration), which are checked here field by field.
"""

import dataclasses
import re
from pathlib import Path

import pytest

from groundstation.cli.launcher import mission_options
from groundstation.cli.parser import build_parser
from groundstation.config.hardware_options import choose_hardware
from groundstation.config.hardware_profile import (
    BodiesSpec,
    HardwareProfile,
    HardwareProfileError,
    LinkSpec,
    NatNetSpec,
    UpAxis,
    load_profile,
    parse_profile,
    profile_source,
    shipped_profiles,
)
from groundstation.config.mission_checks import MissionError
from groundstation.config.mission_file import default_mission
from groundstation.config.mocap_axes import BodyNames
from groundstation.errors import ConfigError
from groundstation.station import natnet_config

DOCS = Path(__file__).resolve().parents[1] / "docs" / "hardware.md"
MINIMAL = """\
format_version = 1
name = "lab"

[natnet]
up_axis = "y"
"""


def args_of(*argv: str):
    return build_parser().parse_args(["mission", *argv])


def test_the_shipped_profiles_are_valid_and_the_example_uses_every_table():
    profiles = {name: load_profile(source) for name, source in shipped_profiles().items()}
    assert set(profiles) >= {"example", "sim_bridge"}
    example = profiles["example"]
    assert example.natnet.up_axis is UpAxis.Y and example.natnet.multicast
    assert example.bodies.payload == 5 and example.link.crazyflie.startswith("radio://")
    sim = profiles["sim_bridge"]
    assert (sim.link.crazyflie, sim.natnet.server) == ("udp://127.0.0.1:19850", "127.0.0.1")


def test_every_key_is_documented_in_the_hardware_page():
    text = DOCS.read_text()
    section = text[text.index("## Flying real hardware") :]
    for cls in (HardwareProfile, LinkSpec, NatNetSpec, BodiesSpec):
        for name in (f.name for f in dataclasses.fields(cls)):
            key = f"`[{name}]`" if name in ("link", "natnet", "bodies") else f"`{name}`"
            assert key in section, f"{cls.__name__}.{name} is not in docs/hardware.md"


def test_a_minimal_profile_takes_the_defaults():
    profile = parse_profile(MINIMAL)
    assert profile.link == LinkSpec() and profile.bodies == BodiesSpec()
    assert profile.natnet.server is None and profile.natnet.command_port == 1510


def test_every_fault_is_listed_with_its_line_and_key():
    text = """\
format_version = 1
name = "x"
server = "192.0.2.1"

[link]
crazyflie = "http://x"
mavlink = "udp:host"
signing = 3

[natnet]
up_axis = "Y-up"
multicast = "yes"
local = "host"

[bodies]
ugv = 3.5
payload = -1
"""
    with pytest.raises(HardwareProfileError) as error:
        parse_profile(text, "lab.toml")
    lines = str(error.value).splitlines()
    expected = [
        ("3", "server", "unknown key; server belongs in [natnet]"),
        ("6", "link.crazyflie", "unknown form 'http://x'; expected radio://"),
        ("7", "link.mavlink", "malformed: MAVLink URL 'udp:host': no port"),
        ("8", "link.signing", "did you mean 'signing_key'?"),
        ("11", "natnet.up_axis", 'unknown value \'Y-up\'; valid values: "z", "y"'),
        ("12", "natnet.multicast", "wrong type: expected true or false, got string 'yes'"),
        ("13", "natnet.local", "malformed: 'host' is not a dotted IPv4 address"),
        ("16", "bodies.ugv", "wrong type: expected a rigid body's streaming name"),
        ("17", "bodies.payload", "out of range: -1 is outside [0, 2147483647]"),
    ]
    assert len(lines) == len(expected), lines
    for line, (number, path, message) in zip(lines, expected, strict=True):
        assert line.startswith(f"lab.toml: line {number}: {path}: "), line
        assert message in line, line
    assert isinstance(error.value, MissionError) and isinstance(error.value, ConfigError)


@pytest.mark.parametrize(
    ("text", "fault"),
    [
        ('format_version = 1\nname = "a"\n', "natnet: missing required table [natnet]"),
        (
            'format_version = 1\nname = "a"\n[natnet]\nserver = "h"\n',
            "line 3: natnet.up_axis: missing required field",
        ),
        (MINIMAL.replace("= 1", "= 7"), "unsupported format_version 7"),
        (MINIMAL.replace('name = "lab"', "name = "), "TOML syntax error"),
        (
            MINIMAL + '[link]\ncrazyflie = "radio://0/80/2M"\nmavlink = "udpin::14550"\n',
            "link.mavlink: give crazyflie or mavlink, not both",
        ),
        (MINIMAL + '[link]\nsigning_key = "k"\n', "link.signing_key: only used with mavlink"),
        (
            MINIMAL + "multicast = true\ndata_port = 0\n",
            "natnet.data_port: out of range: multicast needs Motive's data port",
        ),
        (MINIMAL + 'multicast_group = "10.0.0.1"\n', "is not a multicast address"),
        (MINIMAL + "command_port = 70000\n", "natnet.command_port: out of range"),
        (MINIMAL + "stream_port = 0\n", "natnet.stream_port: out of range"),
        (
            MINIMAL + '[bodies]\ndrone = "cf"\nrod = "cf"\n',
            "bodies.rod: the same body as bodies.drone ('cf')",
        ),
        (MINIMAL + '[bodies]\ndrone = ""\n', "bodies.drone: out of range: a rigid-body name"),
    ],
)
def test_each_kind_of_fault_is_refused(text, fault):
    with pytest.raises(HardwareProfileError, match=re.escape(fault)):
        parse_profile(text, "lab.toml")


def test_a_mavlink_url_is_kept_as_the_station_uri_and_its_key_beside_the_profile(tmp_path):
    path = tmp_path / "lab" / "profile.toml"
    path.parent.mkdir()
    path.write_text(MINIMAL + '[link]\nmavlink = "udp::14550"\nsigning_key = "keys/m.key"\n')
    profile = load_profile(path)
    assert profile.link.mavlink == "udpin://0.0.0.0:14550"
    assert profile.link.signing_key == str(tmp_path / "lab" / "keys" / "m.key")


def test_a_missing_profile_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="hardware profile not found"):
        load_profile(tmp_path / "none.toml")
    with pytest.raises(ConfigError, match=r"nor a shipped one .*example"):
        mission_options(args_of("--hardware", "no_such_profile"), default_mission(), None)


def write(tmp_path, text: str) -> str:
    path = tmp_path / "profile.toml"
    path.write_text(text)
    return str(path)


def test_the_example_profile_becomes_the_station_options():
    options = mission_options(args_of("--hardware", "example"), default_mission(), None)
    assert options.drone_uri == "radio://0/80/2M/E7E7E7E7E7"
    assert (options.natnet_server, options.natnet_local_address) == ("192.168.1.10", "192.168.1.20")
    assert options.natnet_multicast and options.natnet_data_port == 1511
    assert options.up_axis is UpAxis.Y
    assert options.bodies == BodyNames("cf7", "cf7_rod", "car", "trailer", 5)
    config = natnet_config(options)  # a multicast client needs the data port (was 0)
    assert (config.multicast, config.data_port, config.required_bodies[-1]) == (True, 1511, 5)
    assert config.stream_port == 1511  # frames from the server's other ports are dropped


PROFILE = """\
format_version = 1
name = "lab"

[link]
mavlink = "udpout:10.0.0.9:14550"

[natnet]
server = "192.0.2.1"
multicast = true
up_axis = "y"
"""


def test_flags_override_the_profiles_fields(tmp_path):
    path = write(tmp_path, PROFILE)
    profile = load_profile(path)
    argv = ["--hardware", path, "--crazyflie", "radio://0/90/2M", "--natnet", "192.0.2.7"]
    argv += ["--natnet-local", "192.0.2.8", "--no-natnet-multicast", "--natnet-up-axis", "z"]
    choice = choose_hardware(args_of(*argv), profile)
    assert choice.drone_uri == "radio://0/90/2M"
    natnet = choice.natnet
    assert (natnet.server, natnet.local, natnet.multicast, natnet.data_port) == (
        "192.0.2.7", "192.0.2.8", False, 0,
    )  # fmt: skip
    assert natnet.up_axis is UpAxis.Z and "Z up (--natnet-up-axis)" in choice.summary
    over = choose_hardware(args_of("--hardware", path, "--mavlink", "udp::14551"), profile)
    assert over.drone_uri == "udpin://0.0.0.0:14551" and over.natnet.multicast
    kept = choose_hardware(args_of("--hardware", path), profile)
    assert kept.drone_uri == "udpout://10.0.0.9:14550" and kept.natnet.data_port == 1511
    assert "Y up (profile lab)" in kept.summary


def test_flags_alone_still_fly_and_say_that_z_up_is_assumed():
    choice = choose_hardware(
        args_of("--crazyflie", "radio://0/80/2M", "--natnet", "192.0.2.10"), None
    )
    assert choice.natnet.up_axis is UpAxis.Z and choice.bodies == BodyNames()
    assert "Z up (assumed: no profile, no flag)" in choice.summary
    assert choice.natnet.local == "0.0.0.0" and not choice.natnet.multicast


def test_terrain_news_on_hardware_is_asked_for_and_said():
    base = ("--crazyflie", "udp://127.0.0.1:19850", "--natnet", "127.0.0.1")
    options = mission_options(args_of(*base, "--news", "127.0.0.1:19870"), default_mission(), None)
    assert options.news_address == ("127.0.0.1", 19870)
    choice = choose_hardware(args_of(*base, "--news", "[::1]:19870"), None)
    assert choice.news == ("::1", 19870) and "terrain news ::1:19870" in choice.summary
    quiet = choose_hardware(args_of(*base), None)
    assert quiet.news is None and "no terrain news" in quiet.summary
    for bad in ("19870", "host:", "host:0", "host:99999", "host:port", "[]:80", "fe80::1",
                "host:١٢"):  # fmt: skip
        with pytest.raises(ConfigError, match=r"--news .*expected HOST:PORT"):
            choose_hardware(args_of(*base, "--news", bad), None)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--crazyflie", "radio://0/80/2M"], "give the mocap: --natnet HOST"),
        (["--natnet", "192.0.2.1"], "--crazyflie URI or --mavlink URL"),
        (["--crazyflie", "radio://0", "--mavlink", "udp::1", "--natnet", "h"], "not both"),
        (["--crazyflie", "tcp://h:1", "--natnet", "h"], "expected radio://"),
        (["--mavlink", "udp:h", "--natnet", "h"], "--mavlink: MAVLink URL 'udp:h': no port"),
        (["--crazyflie", "radio://0", "--signing-key", "k", "--natnet", "h"], "is for MAVLink"),
    ],
)
def test_what_hardware_cannot_fly_without_is_a_clear_error(argv, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        mission_options(args_of(*argv), default_mission(), None)


def test_a_profile_without_a_server_needs_the_flag(tmp_path):
    profile = write(tmp_path, MINIMAL + '[link]\ncrazyflie = "radio://0/80/2M"\n')
    with pytest.raises(ConfigError, match="or a hardware profile whose \\[natnet\\] names"):
        mission_options(args_of("--hardware", profile), default_mission(), None)
    options = mission_options(
        args_of("--hardware", profile, "--natnet", "127.0.0.1"), default_mission(), None
    )
    assert options.natnet_local_address == "127.0.0.1" and options.up_axis is UpAxis.Y


def test_a_shipped_profiles_name_wins_over_a_directory_of_that_name(tmp_path, monkeypatch):
    """In the repository's root ``sim_bridge`` is a directory too; the recipe's
    ``--hardware sim_bridge`` means the shipped profile there, as a mission name would."""
    (tmp_path / "sim_bridge").mkdir()
    monkeypatch.chdir(tmp_path)
    assert load_profile(profile_source("sim_bridge")).natnet.server == "127.0.0.1"
    own = write(tmp_path, MINIMAL)
    assert load_profile(profile_source(str(own))).name == "lab"
