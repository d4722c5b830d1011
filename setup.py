"""The C part of the install: the onboard tracking core (``firmware/``) built for this host.

The project's metadata is in ``pyproject.toml``; this file only adds the build of
``firmware/src`` into ``sim_bridge/_onboard_core``, a plain shared library with no Python
API (setuptools' ``Extension`` names and places it like an extension module, so both the
editable and the regular install put it beside ``sim_bridge``). ``sim_bridge/onboard_core.py``
loads it with ctypes. It needs a C99 compiler, nothing else.
"""

from pathlib import Path

from setuptools import Extension, setup

CORE = "firmware/src"
SOURCES = sorted(str(path) for path in Path(CORE).glob("*.c"))

setup(
    ext_modules=[
        Extension(
            "sim_bridge._onboard_core",
            sources=SOURCES,
            depends=[f"{CORE}/hg_core.h", f"{CORE}/hg_mission.h"],
            include_dirs=[CORE],
            extra_compile_args=["-std=c99", "-pedantic", "-Wall", "-Wextra"],
            libraries=["m"],
        )
    ]
)
