"""The onboard core's sources, the host's C compiler and the core's strict flags, for the
tests that compile C themselves (the sanitizer harnesses, the Crazyflie app)."""

import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORE_SOURCES = sorted((ROOT / "firmware" / "src").glob("*.c"))
"""The core's C files."""
COMPILER = shutil.which("cc") or shutil.which("gcc")
"""The host's C compiler (None without one)."""
STRICT = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror"]
"""The flags the core must compile clean with (C99, no extensions, no warnings)."""
