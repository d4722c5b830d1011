"""The install lock: what is installed is what the tests passed with (``constraints.txt``)."""

import importlib
import importlib.util
import re
import sysconfig
import tomllib
from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version
from test_readme import readme_commands

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "constraints.txt"
# The installer itself and the project: not pinned by the lock (the build backend is pinned in
# pyproject.toml's [build-system]).
UNPINNED = {"pip", "setuptools", "wheel", "hookgrasp"}


def locked() -> dict[str, Version]:
    """Name → version of every ``name==version`` line of the lock."""
    pins = {}
    for number, line in enumerate(LOCK.read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        match = re.fullmatch(r"([A-Za-z0-9._-]+)==([^\s;]+)", line)
        assert match, f"constraints.txt:{number}: not a name==version pin: {line!r}"
        pins[canonicalize_name(match[1])] = Version(match[2])
    return pins


def installed() -> list[metadata.Distribution]:
    """The distributions installed in this environment's site-packages (not what a library
    puts on ``sys.path`` at run time, as Ray does with its bundled third-party packages)."""
    paths = sorted({sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]})
    return list(metadata.distributions(path=paths))


def test_every_installed_distribution_is_the_locked_version():
    if importlib.util.find_spec("ray") is not None:
        importlib.import_module("ray")  # it puts its bundled packages on sys.path: not installs
    pins = locked()
    wrong = []
    for dist in installed():
        name = canonicalize_name(dist.metadata["Name"])
        if name in UNPINNED:
            continue
        if name not in pins:
            wrong.append(f"{name} {dist.version} is installed but not in the lock")
        elif Version(dist.version) != pins[name]:
            wrong.append(f"{name} {dist.version} is installed, the lock has {pins[name]}")
    assert not wrong, "refresh with .ci/refresh-lock or reinstall:\n" + "\n".join(wrong)


def test_the_lock_satisfies_every_requirement_of_the_project():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    requirements = list(project["dependencies"])
    for extra in project["optional-dependencies"].values():
        requirements += extra
    pins = locked()
    unmet = []
    for text in requirements:
        requirement = Requirement(text)
        pin = pins.get(canonicalize_name(requirement.name))
        if pin is None or not requirement.specifier.contains(pin, prereleases=True):
            unmet.append(f"{text}: the lock has {pin}")
    assert not unmet, "pyproject.toml changed; run .ci/refresh-lock:\n" + "\n".join(unmet)


def test_both_readme_commands_install_from_the_lock():
    for command in readme_commands():
        assert "-c constraints.txt" in command, command
