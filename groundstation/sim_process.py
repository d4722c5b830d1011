"""``python -m sim_bridge`` as a process on loopback: the simulated hardware the real drivers reach.

:func:`sim_bridge` starts it on free ports and ends it, reading how its world kept real time
from its last line; :func:`sim_link` is the drone URI (cflib or MAVLink) that reaches its fake
drone. The station's ``mission --sim``, the benches and the tests start it this way; this
module never imports ``sim_bridge``, it runs it.
"""

import contextlib
import re
import socket
import subprocess
import sys
from dataclasses import dataclass

from groundstation.errors import HookgraspError


def free_udp_ports(count: int) -> list[int]:
    """``count`` UDP ports on loopback that are free now."""
    sockets = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(count)]
    try:
        for s in sockets:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in sockets]
    finally:
        for s in sockets:
            s.close()


@dataclass
class SimBridge:
    """A running ``sim_bridge`` process: its ports and, once it stopped, how it kept time.

    Unpacks as (drone port, natnet port, news port).
    """

    drone_port: int
    natnet_port: int
    news_port: int
    worst_lag_s: float | None = None
    """How far its world fell behind real time at worst [s]; None until it stopped and said."""
    drone_commands: str | None = None
    """The drone commands its fake firmware received, as it said when it stopped (``none``,
    or e.g. ``arm 1, land 1, takeoff 1``); None until then."""

    def __iter__(self):
        return iter((self.drone_port, self.natnet_port, self.news_port))


WORLD_LAG = re.compile(r"worst lag behind real time ([0-9.]+) s")
"""sim_bridge's last line, see ``sim_bridge.__main__.serve``."""
DRONE_COMMANDS = re.compile(r"drone commands: (.*)$", re.MULTILINE)


@contextlib.contextmanager
def sim_bridge(*arguments: str, link: str = "crazyflie", mavlink_port: int | None = None):
    """``python -m sim_bridge ARGUMENTS`` on free loopback ports, as a process.

    ``link`` is ``crazyflie`` or ``mavlink`` (then on ``mavlink_port``, a free one if None
    or 0). Yields a :class:`SimBridge`; the process is ended on exit, and its world's worst
    lag behind real time and the drone commands it received are read from its last line.
    """
    if link not in ("crazyflie", "mavlink"):
        raise HookgraspError(f"sim_bridge: unknown link {link!r}")
    ports = free_udp_ports(4)
    if link == "mavlink" and mavlink_port:
        ports[3] = mavlink_port
    drone = ports[3] if link == "mavlink" else ports[0]
    command = [
        sys.executable, "-m", "sim_bridge", "--port", str(ports[0]),
        "--natnet-port", str(ports[1]), "--news-port", str(ports[2]),
        "--link", link, "--mavlink-port", str(ports[3]),
        "--log-level", "WARNING", *arguments,
    ]  # fmt: skip
    process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    bridge = SimBridge(drone, ports[1], ports[2])
    try:
        line = process.stdout.readline()
        if not line.startswith("sim_bridge:"):
            raise HookgraspError(f"sim_bridge did not start (it said {line.strip()!r})")
        print(line.strip(), file=sys.stderr)
        yield bridge
    finally:
        process.terminate()
        try:
            said, _ = process.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            said, _ = process.communicate()
        lag = WORLD_LAG.search(said or "")
        bridge.worst_lag_s = float(lag.group(1)) if lag else None
        commands = DRONE_COMMANDS.search(said or "")
        bridge.drone_commands = commands.group(1).strip() if commands else None


def mavlink_port(url: str) -> int:
    """The port of a MAVLink URL (``udpout:host:port`` or ``udpout://host:port``); 0 if none."""
    match = re.fullmatch(r"(?:udpout|udpin|udp|tcp):(?://)?[^:/]*(?::(\d{1,5}))?", url)
    if match is None:
        raise HookgraspError(f"--mavlink {url!r}: expected udpout:HOST:PORT")
    return int(match[1] or 0)


def sim_link(link: str, port: int, signing_key=None) -> tuple[str, dict]:
    """The URI and link options that reach ``sim_bridge``'s fake drone on ``port``."""
    if link == "mavlink":
        options = {"upload_rate": 250.0}
        if signing_key is not None:
            options["signing_key"] = signing_key
        return f"udpout://127.0.0.1:{port}", options
    return f"udp://127.0.0.1:{port}", {}
