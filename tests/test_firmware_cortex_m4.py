"""The onboard core cross-compiled for the STM32F405 (Cortex-M4F), with its flash and RAM.

``make cortex-m4`` (``firmware/Makefile``: ``arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb
-mfpu=fpv4-sp-d16 -mfloat-abi=hard -Os`` with ``-std=c99 -pedantic -Wall -Wextra -Werror
-Wdouble-promotion``) runs on a copy of ``firmware/``, so the source tree gets no build
output. Reported (``pytest -m slow -s``): the objects' sizes, the same objects linked with
what they pull from libgcc and newlib's libm (soft-float double, ``floor``, ``fmodf``), the
size of a decoded ``hg_bundle`` there, and the static stack frames of the tick's deepest
call chain.
"""

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ARM = "arm-none-eabi-"
TOOLS = ("gcc", "size", "objdump")
FLAGS = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-Os"]
API = ("hg_bundle_decode", "hg_bundle_header", "hg_reference_at", "hg_gains_at",
       "hg_load_mass_at", "hg_control_law", "hg_flown_reference", "hg_track", "hg_mix", "hg_crc32",
       "hg_status_name", "hg_sizeof", "hg_app_init", "hg_app_handle", "hg_mission_flying",
       "hg_mission_finish", "hg_supervisor_init", "hg_supervise", "hg_supervisor_takeoff",
       "hg_supervisor_goto", "hg_supervisor_land", "hg_supervisor_stop",
       "hg_supervisor_hold")  # fmt: skip
SOURCES = sorted(path.stem for path in (ROOT / "firmware" / "src").glob("*.c"))
TICK_CHAIN = ("hg_track", "hg_flown_reference", "hg_reference_at", "evaluate", "code_at")
"""hg_track's deepest chain of calls inside the core (hg_law.c, hg_bundle.c)."""

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def build(tmp_path_factory) -> Path:
    """``make cortex-m4`` on a copy of firmware/; skips without the toolchain or make."""
    missing = [ARM + tool for tool in TOOLS if shutil.which(ARM + tool) is None]
    missing += [] if shutil.which("make") else ["make"]
    if missing:
        pytest.skip(
            f"no {', '.join(missing)}: the Cortex-M4F build is not checked "
            "(Debian: apt-get install gcc-arm-none-eabi make)"
        )
    firmware = tmp_path_factory.mktemp("cortex-m4") / "firmware"
    shutil.copytree(ROOT / "firmware", firmware, ignore=shutil.ignore_patterns("build"))
    made = subprocess.run(["make", "-C", str(firmware), "cortex-m4"], capture_output=True,
                          text=True)  # fmt: skip
    assert made.returncode == 0, made.stdout + made.stderr
    print(f"\n{made.stdout.strip()}")
    return firmware


def sizes(*paths: Path) -> dict[str, tuple[int, int, int]]:
    """``arm-none-eabi-size`` (Berkeley format) of each file: name → (text, data, bss)."""
    out = subprocess.run([ARM + "size", *map(str, paths)], capture_output=True, text=True,
                         check=True).stdout  # fmt: skip
    rows = [line.split() for line in out.splitlines()[1:]]
    return {Path(row[5]).name: (int(row[0]), int(row[1]), int(row[2])) for row in rows}


def test_the_objects_have_code_only(build):
    objects = sorted((build / "build" / "cortex-m4").glob("*.o"))
    assert [o.stem for o in objects] == SOURCES
    table = sizes(*objects)
    flash = sum(text + data for text, data, _ in table.values())
    ram = sum(data + bss for _, data, bss in table.values())
    print(f"objects: {flash} B flash, {ram} B static RAM")
    assert flash > 0 and ram == 0  # no .data, no .bss: constant tables only


def test_linked_with_libgcc_and_libm(build, tmp_path):
    """The objects linked alone (no start-up code; every API function kept): what a
    firmware's image gains, the soft-float and libm routines the core calls included."""
    image = tmp_path / "core.elf"
    keep = [f"-Wl,--undefined={name}" for name in API]
    objects = sorted(map(str, (build / "build" / "cortex-m4").glob("*.o")))
    subprocess.run(
        [ARM + "gcc", *FLAGS, "-nostartfiles", "-Wl,--gc-sections", "-Wl,-e,hg_track", *keep,
         *objects, "-lm", "-o", str(image)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    text, data, bss = sizes(image)[image.name]
    print(
        f"linked: {text + data} B flash, {data + bss} B RAM (text {text}, data {data}, bss {bss})"
    )
    assert text > 0


def test_the_bundle_view_and_the_tick_stack(build, tmp_path):
    """sizeof(hg_bundle) on the Cortex-M4 (one per plan slot), of the app and the supervisor
    the drone holds statically (its RAM for plans), and the static frames of the tick's
    deepest chain (-fstack-usage; libgcc's and libm's own frames not included)."""
    probe = tmp_path / "probe.c"
    probe.write_text(
        '#include "hg_mission.h"\nconst unsigned long hg_bundle_bytes[3] = {sizeof(hg_bundle), '
        "sizeof(hg_app), sizeof(hg_supervisor)};\n"
    )
    src = build / "src"
    subprocess.run([ARM + "gcc", *FLAGS, f"-I{src}", "-c", str(probe), "-o",
                    str(tmp_path / "probe.o")], check=True)  # fmt: skip
    dump = subprocess.run([ARM + "objdump", "-s", "-j", ".rodata", str(tmp_path / "probe.o")],
                          capture_output=True, text=True, check=True).stdout  # fmt: skip
    words = next(line.split()[1:4] for line in dump.splitlines() if line.startswith(" 0000"))
    bundle_bytes, app_bytes, supervisor_bytes = (
        int.from_bytes(bytes.fromhex(word), "little") for word in words
    )
    frames: dict[str, int] = {}
    for source in sorted(src.glob("*.c")):
        subprocess.run([ARM + "gcc", *FLAGS, "-fstack-usage", "-c", str(source), "-o",
                        str(tmp_path / f"{source.stem}.o")], check=True)  # fmt: skip
        for line in (tmp_path / f"{source.stem}.su").read_text().splitlines():
            where, size, _ = line.split("\t")
            frames[where.rsplit(":", 1)[-1].split(".")[0]] = int(size)
    stack = sum(frames[name] for name in TICK_CHAIN)
    print(
        f"hg_bundle {bundle_bytes} B, hg_app {app_bytes} B (two slots), hg_supervisor "
        f"{supervisor_bytes} B; hg_track's chain {stack} B of stack ({frames})"
    )
    assert 0 < bundle_bytes < 4096 and 0 < stack < 2048
    assert 2 * 16384 < app_bytes < 48 * 1024 and supervisor_bytes < 4096
