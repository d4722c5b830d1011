"""``groundstation mission --hardware PROFILE --dry-run`` against ``python -m sim_bridge``.

Hardware in the loop: sim_bridge runs as its own process (started as the launcher starts it),
set up as a lab's Motive would be (Y up, bodies renamed), and the dry run reaches it only
through its sockets, the CLI in this process. A dry run must never take off: sim_bridge says
at its end which drone commands its fake firmware received, and it must be none.
"""

import re

import numpy as np
import pytest

from groundstation.cli import main
from groundstation.config.mission_file import default_mission
from groundstation.sim_process import free_udp_ports, sim_bridge

START = np.array(default_mission().drone_start.position_m)


def profile(tmp_path, name: str, link: str, natnet_port: int, extra: str = "") -> str:
    path = tmp_path / f"{name}.toml"
    path.write_text(
        f'format_version = 1\nname = "{name}"\n\n[link]\n{link}\n\n'
        f'[natnet]\nserver = "127.0.0.1"\ncommand_port = {natnet_port}\n{extra}'
    )
    return str(path)


def dry_run(path: str, capsys) -> tuple[int, str]:
    status = main(["mission", "--hardware", path, "--dry-run", "-q"])
    return status, capsys.readouterr().out


def row(out: str, role: str) -> tuple[str, np.ndarray | None]:
    """The ``tracked`` cell and the position of ``role``'s row of the table."""
    line = next(line for line in out.splitlines() if line.startswith(f"{role} "))
    numbers = re.search(r"\(([-+0-9., ]+)\)\s*$", line)
    position = None if numbers is None else np.array([float(v) for v in numbers[1].split(",")])
    return line, position


def test_a_y_up_lab_with_its_own_names_is_ready_and_a_wrong_profile_says_why(tmp_path, capsys):
    arguments = ("--natnet-rate", "120", "--natnet-up-axis", "y", "--natnet-names",
                 "drone=cf1,ugv=car")  # fmt: skip
    with sim_bridge(*arguments) as bridge:
        drone, natnet, _ = bridge
        right = profile(
            tmp_path, "lab", f'crazyflie = "udp://127.0.0.1:{drone}"', natnet,
            'up_axis = "y"\n\n[bodies]\ndrone = "cf1"\nrod = 2\nugv = "car"\n',
        )  # fmt: skip
        status, out = dry_run(right, capsys)
        print(f"\n{out}")
        (nowhere,) = free_udp_ports(1)
        wrong = profile(
            tmp_path, "wrong", f'crazyflie = "udp://127.0.0.1:{nowhere}"', natnet,
            'up_axis = "z"\n\n[bodies]\ndrone = "cf1"\nrod = 7\n',
        )  # fmt: skip
        wrong_status, wrong_out = dry_run(wrong, capsys)
        print(wrong_out)
    assert status == 0, out
    assert "result    ready" in out
    assert "hookgrasp app: commands v1, upload protocol v2, bundle format 4, 2 slots" in out
    assert "Y up" in out and "plan      plan 1: grasp at" in out
    line, position = row(out, "drone")
    assert "'cf1' (id 1)" in line and " yes " in line
    assert position == pytest.approx(START, abs=0.05)  # Y up streamed, z up read
    line, _ = row(out, "rod")
    assert "id 2 → 'rod'" in line
    for role in ("ugv", "trailer", "payload"):
        _, position = row(out, role)
        assert 0.0 < position[2] < 0.3, role  # on the ground
    assert wrong_status == 1
    for reason in (
        f"link: udp://127.0.0.1:{nowhere}: could not connect",
        "ugv: Motive defines no rigid body 'ugv'",
        "rod: Motive defines no rigid body id 7",
        "drone: 'cf1' is at z = -1.00 m, below the floor (this run reads the mocap Z up; "
        "is Motive's up axis right?)",
    ):
        assert reason in wrong_out, reason
    assert bridge.drone_commands == "none"  # never armed, took off, landed or stopped


def test_a_mavlink_vehicle_is_checked_by_its_heartbeat(tmp_path, capsys):
    with sim_bridge("--natnet-rate", "120", link="mavlink") as bridge:
        vehicle, natnet, _ = bridge
        path = profile(
            tmp_path, "mavlink", f'mavlink = "udpout:127.0.0.1:{vehicle}"', natnet,
            'up_axis = "z"\n',
        )  # fmt: skip
        status, out = dry_run(path, capsys)
        print(f"\n{out}")
    assert status == 0, out
    assert "link      MAVLink heartbeat from system 1" in out and "disarmed" in out
    assert bridge.drone_commands == "none"


def test_what_a_body_shows_is_judged_without_hardware():
    from groundstation.cli.dry_run import BodyCheck, DryRunReport
    from groundstation.config.mocap_axes import UpAxis

    arena, up = default_mission().arena, UpAxis.Z

    def check(role, position, name="b", tracked=10):
        return BodyCheck(role, "b", name, 1, tracked, 10, position).problem(arena, up)

    assert check("drone", (1.0, 1.0, 1.1)) is None
    assert check("payload", (0.0, 0.0, 0.12)) is None
    assert "Motive defines no rigid body 'b'" in check("drone", None, name=None, tracked=0)
    assert "defined but was not tracked" in check("drone", None, tracked=0)
    assert "below the floor" in check("drone", (1.0, 1.1, -1.0))
    assert "not on the ground" in check("trailer", (0.0, 0.0, 0.8))
    assert "outside the arena" in check("ugv", (9.0, 0.0, 0.05))
    report = DryRunReport((), "link", "mocap", "plan", ("drone: …",))
    assert not report.ok and '"ok": false' in report.to_json()
    assert "NOT ready, 1 problem(s)" in report.table()
