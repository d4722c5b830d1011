"""``groundstation bench firmware``: the onboard core's control tick, timed and counted.

The bundle is a real plan's (:func:`groundstation.bench.uplink.plan_bundle` for a mission,
or any bytes given to :func:`bench_firmware`). The tick is the fake firmware's most
expensive one: ``hg_track`` with the feed-forward read ``FirmwareConfig.feedforward_lead``
ahead (a second reference evaluation), a reference shift and its rate applied, and "no
payload" set. The ticks are every 500 Hz tick of the plan, the estimate ξ̂ the reference
plus a fixed offset. Three paths run them, one after another in each pass, so they share
the machine's load:

- **core**: ``hg_track`` timed in C around the bare call (``firmware/test/time_track.c``,
  compiled here with ``cc`` and linked to the built core itself);
- **binding**: :meth:`sim_bridge.onboard_tracking.CoreTracker.command`, as the simulated
  firmware calls it (ctypes, the modifiers read, the arrays converted);
- **python_law**: the same tick in the station's Python (``drivers.protocol.bundle``'s
  evaluation, :func:`groundstation.control.onboard.control_law`), the in-run reference.

Each tick's time is one pair of clock reads around the call, less the median cost of such
a pair measured beside it; ``host_tick_us`` gives min / median / p95 over all ticks of all
passes, the ratios are of the medians, per pass (min / median / max over passes).

``flops_per_tick`` is counted, not measured: :func:`tick_operations` derives each kind of
floating-point operation from the loops of ``firmware/src`` for this bundle's degrees,
segment counts and coded (non-constant) channels. For a spline of degree d with c coded
channels and S segments, one ``evaluate`` does in float32 the basis weights (19 operations
for d = 3 as written, 1 for d = 1) and, per coded channel, d + 1 terms ``w_j (offset +
scale · code)`` summed: 4 (d + 1) c operations, with d + 1 int→float conversions; in double
(software on the Cortex-M4F) the isfinite test of t (2 compares), the clamps of t and of
the local time, the bisection over S + 1 breaks (at most bit_length(S + 1) compares), the
piece's bounds (2 + 2 compares), ``x = (t − b_s) / (b_{s+1} − b_s) · n`` and ``x −
piece`` (3 add/sub, 1 multiply, 1 divide), 5 conversions and one ``floor``. The tick adds
t + lead, the shift and its rate (6 adds), the unloaded weight (t + lead again, the mass
look-up's 4 compares and 1 conversion, 3 operations) and the law: 100 finiteness checks,
16 subtractions, the yaw wrap (3 operations and ``fmodf``), K η (64 multiply-adds), 4
subtractions, 15 compares and negations for the clamps. Constant channels cost no
arithmetic. Compares, conversions and the library calls are reported beside the flops, not
in them.

The STM32F405 budget (168 MHz Cortex-M4F at 500 Hz: 336 000 cycles a tick) is worked out
twice. ``fpu_bound_*``: every float32 flop at one cycle (VADD/VSUB/VMUL.F32, Cortex-M4
Technical Reference Manual, ARM DDI 0439, Table 7-1) and every double operation (flop,
compare or conversion) at :data:`SOFT_DOUBLE_CYCLES`; a floor. ``estimate_*``:
:data:`CYCLES` per counted item, the evaluation's inner loop and the law's products priced
as ``make cortex-m4`` compiles them (see there). Both are estimates from instruction
timings, not measurements on the chip.
"""

import dataclasses
import shutil
import subprocess
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np

from drivers.protocol.bundle import Bundle, decode_bundle, gains_at, load_mass_at, reference_at
from drivers.protocol.spline import Spline
from groundstation.config.mission_file import Mission
from groundstation.errors import HookgraspError
from groundstation.model.params import ActuatorLimits

HARNESS = Path(__file__).resolve().parents[2] / "firmware" / "test" / "time_track.c"
"""The C timing harness (host only)."""
CLOCK_HZ = 168e6
"""STM32F405 core clock [Hz]."""
RATE_HZ = 500.0
"""The onboard controller's rate [Hz]."""
SOFT_DOUBLE_CYCLES = 60
"""Assumed cycles of one double compare, add, subtract, multiply or conversion: the
Cortex-M4F has no double hardware, so each is a call into libgcc's soft-float routines
(``__aeabi_dcmpgt``, ``__aeabi_dadd``, ``__aeabi_dmul``, ``__aeabi_i2d``, ...), whose
normal paths run some tens of instructions; not measured on the chip."""
CYCLES = {
    "coefficient_terms": 44,
    "law_products": 11,
    "other_f32_flops": 1,
    "f32_compares": 2,
    "f32_finite_checks": 10,
    "f64_operations": SOFT_DOUBLE_CYCLES,
    "f64_divisions": 200,
    "libm_calls": 80,
}
"""Cycles per counted item on the Cortex-M4F (ARM DDI 0439: Table 3-1 for integer, load and
branch instructions, a taken branch 1 + P with P = 2; Table 7-1 for the FPU: VADD, VSUB,
VMUL, VCVT, VCMP, VMRS, VABS 1, VMLA 3, VLDM 1 + N). A coefficient term, as ``-Os``
compiles ``evaluate``'s inner loop: the call to ``code_at`` and its load, sign extension
and return (about 17), the int→float conversion, two VMLA, the weight's load and the loop
branch (about 18), the call's set-up (8). A law product: two VLDM, a VMLA, the loop branch.
A finiteness check: VLDM, VABS, VCMP, VMRS, compare and branch. The double division
(``__aeabi_ddiv``, a loop over the quotient's bits) and the library calls (``floor``,
newlib's ``fmodf``) are assumptions of the same kind as :data:`SOFT_DOUBLE_CYCLES`."""


@dataclasses.dataclass(frozen=True)
class TickSetup:
    """What the timed tick flies with (``hg_tracking`` and ``hg_limits``)."""

    lead: float
    """Feed-forward lead [s]."""
    unloaded: bool
    hook_mass: float
    """[kg]"""
    gravity: float
    """[m/s²]"""
    limits: ActuatorLimits
    shift: tuple[float, float, float] = (0.03, -0.02, 0.01)
    """Applied reference shift [m, world]."""
    shift_rate: tuple[float, float, float] = (0.05, 0.0, -0.02)
    """Its rate [m/s]."""

    @classmethod
    def firmware(cls) -> "TickSetup":
        """The fake firmware's lead, model and limits, with a shift and "no payload"."""
        from groundstation.model.dynamics import HookedQuadrotor
        from sim_bridge.firmware import FirmwareConfig

        params = HookedQuadrotor().params
        return cls(FirmwareConfig().feedforward_lead, True, params.hook.hook_mass,
                   params.gravity, params.limits)  # fmt: skip

    def arguments(self) -> list[str]:
        """The harness's numbers after the bundle's path."""
        limits = self.limits
        numbers = (self.lead, float(self.unloaded), self.hook_mass, self.gravity,
                   limits.thrust_min, limits.thrust_max, *limits.torque_max, *self.shift,
                   *self.shift_rate)  # fmt: skip
        return [repr(float(n)) for n in numbers]


def _evaluation(spline: Spline) -> Counter:
    """The operations of one ``evaluate`` of ``spline`` (module docstring), worst case in t."""
    degree = spline.degree
    coded = int(np.count_nonzero(spline.scales))
    terms = (degree + 1) * coded
    return Counter(
        f32_flops=(1 if degree == 1 else 19) + 4 * terms,
        coefficient_terms=terms,
        int_to_f32=terms,
        # isfinite(t), the clamp of t, the bisection, the local clamp, the piece's, u's
        f64_compares=2 + 2 + (spline.segments + 1).bit_length() + 2 + 2 + 2,
        f64_flops=5,
        f64_divisions=1,
        f64_conversions=5,
        libm_calls=1,
    )


LAW = Counter(f32_flops=16 + 3 + 2 * 64 + 4, law_products=64, f32_finite_checks=100,
              f32_compares=15, libm_calls=1)  # fmt: skip
"""hg_control_law: errors, yaw wrap (with fmodf), K η, u* − K η; finiteness and clamps."""


OTHER_OPERATIONS = ("coefficient_terms", "int_to_f32", "f32_compares", "f32_finite_checks",
                    "f64_compares", "f64_conversions", "libm_calls")  # fmt: skip
"""The counted operations that are not flops (a coefficient term holds 4 of the flops)."""


def tick_operations(bundle: Bundle, setup: TickSetup) -> dict[str, Counter]:
    """The operations of one ``hg_track`` on ``bundle`` with ``setup``, by part."""
    flown = Counter(f32_flops=6, f64_compares=1)  # shift and rate; lead != 0
    if setup.lead:
        flown += Counter(f64_flops=1)  # t + lead
    if setup.unloaded:  # t + lead, min with T, m_L(t) (isfinite, switch), (float) m_L, weight
        flown += Counter(f64_flops=1, f64_compares=4, f64_conversions=1, f32_flops=3)
    parts = {"reference": _evaluation(bundle.reference)}
    if setup.lead:
        parts["reference_ahead"] = _evaluation(bundle.reference)
    parts |= {"gains": _evaluation(bundle.gains), "flown": flown, "law": LAW}
    return parts


def stm32f405_budget(operations: Counter) -> dict:
    """Cycles of one tick on the STM32F405 against the 500 Hz period (module docstring)."""
    available = CLOCK_HZ / RATE_HZ
    f64 = operations["f64_flops"] + operations["f64_compares"] + operations["f64_conversions"]
    items = {
        "coefficient_terms": operations["coefficient_terms"],
        "law_products": operations["law_products"],
        "other_f32_flops": operations["f32_flops"]
        - 4 * operations["coefficient_terms"]
        - 2 * operations["law_products"],
        "f32_compares": operations["f32_compares"],
        "f32_finite_checks": operations["f32_finite_checks"],
        "f64_operations": f64 - operations["f64_divisions"],
        "f64_divisions": operations["f64_divisions"],
        "libm_calls": operations["libm_calls"],
    }
    cycles = {name: count * CYCLES[name] for name, count in items.items()}
    estimate = sum(cycles.values())
    floor = operations["f32_flops"] + SOFT_DOUBLE_CYCLES * f64
    flops = operations["f32_flops"] + operations["f64_flops"]
    return {
        "clock_hz": CLOCK_HZ,
        "rate_hz": RATE_HZ,
        "cycles_per_tick_available": available,
        "cycles_per_f32_flop": 1,
        "cycles_per_f64_operation": SOFT_DOUBLE_CYCLES,
        "fpu_bound_cycles": floor,
        "fpu_bound_share_of_tick": floor / available,
        "estimate_cycles": estimate,
        "estimate_share_of_tick": estimate / available,
        "estimate_headroom": available / estimate,
        "estimate_cycles_per_flop": estimate / flops,
        "estimate_cycles_by_item": cycles,
        "assumptions": "ARM DDI 0439 (Cortex-M4 TRM) Tables 3-1 and 7-1, taken branch 1 + P "
        f"with P = 2; soft-float double {SOFT_DOUBLE_CYCLES} cycles, its division "
        f"{CYCLES['f64_divisions']}, floor and fmodf {CYCLES['libm_calls']} (assumed); "
        "instruction timings, not measured on the chip",
    }


def _ticks(bundle: Bundle, count: int | None) -> tuple[np.ndarray, np.ndarray]:
    """Plan times of the 500 Hz ticks (the first ``count``, or all) and the estimates ξ̂:
    the reference there plus a fixed offset (2 cm, 2 cm/s, 0.02 rad)."""
    times = np.arange(int(bundle.duration * RATE_HZ) + 1) / RATE_HZ
    times = times if count is None else times[:count]
    offset = np.random.default_rng(0).normal(size=16) * 0.02
    return times, np.array([reference_at(bundle, t)[0] + offset for t in times])


def _build_harness(library: Path, scratch: Path) -> Path:
    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None or not HARNESS.is_file():
        raise HookgraspError(
            "bench firmware needs a C compiler (cc) and the source tree's firmware/test/"
        )
    harness = scratch / "time_track"
    command = [compiler, "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2",
               f"-I{HARNESS.parents[1] / 'src'}", str(HARNESS), str(library),
               f"-Wl,-rpath,{library.parent}", "-o", str(harness)]  # fmt: skip
    build = subprocess.run(command, capture_output=True, text=True)
    if build.returncode != 0:
        raise HookgraspError(f"bench firmware: the timing harness did not build: {build.stderr}")
    return harness


def _time_core(harness: Path, blob: Path, setup: TickSetup, times, estimates):
    """(tick times [ns], the timer pair's cost [ns], u (N, 4)) of the bare ``hg_track``."""
    records = np.zeros(len(times), dtype=[("t", "<f8"), ("xi", "<f4", 16)])
    records["t"], records["xi"] = times, estimates
    run = subprocess.run([str(harness), str(blob), *setup.arguments()],
                         input=records.tobytes(), capture_output=True, timeout=600)  # fmt: skip
    if run.returncode != 0:
        raise HookgraspError(f"bench firmware: the harness failed: {run.stderr.decode()}")
    cost = int(np.frombuffer(run.stdout[:8], dtype="<i8")[0])
    result = np.frombuffer(run.stdout[8:], dtype=[("ns", "<i8"), ("u", "<f4", 4)])
    return result["ns"] - cost, cost, result["u"].astype(np.float64)


def _timer_cost() -> int:
    clock = time.perf_counter_ns
    pairs = []
    for _ in range(1001):
        start = clock()
        pairs.append(clock() - start)
    return int(np.median(pairs))


def _time_python(tick: Callable, times, estimates) -> tuple[np.ndarray, int, np.ndarray]:
    """(tick times [ns], the timer pair's cost [ns], u (N, 4)) of ``tick(t, ξ̂)``."""
    clock = time.perf_counter_ns
    for t, xi in zip(times[:200], estimates[:200], strict=True):
        tick(t, xi)  # warm-up
    elapsed = np.empty(len(times), dtype=np.int64)
    outputs = np.empty((len(times), 4))
    for index, (t, xi) in enumerate(zip(times.tolist(), estimates, strict=True)):
        start = clock()
        u = tick(t, xi)
        elapsed[index] = clock() - start
        outputs[index] = u
    cost = _timer_cost()
    return elapsed - cost, cost, outputs


def python_tick(bundle: Bundle, setup: TickSetup) -> Callable[[float, np.ndarray], np.ndarray]:
    """``hg_track``'s tick in the station's Python: ξ*(t) shifted, u*(t + lead), the hook's
    weight alone when unloaded, K(t), the law."""
    from groundstation.control.onboard import control_law

    offset = np.zeros(16)
    offset[0:3], offset[3:6] = setup.shift, setup.shift_rate
    weight = np.zeros(4)

    def tick(t: float, xi: np.ndarray) -> np.ndarray:
        xi_ref, u_ref = reference_at(bundle, t)
        if setup.lead:
            u_ref = reference_at(bundle, t + setup.lead)[1]
        if setup.unloaded:
            mass = load_mass_at(bundle, min(t + setup.lead, bundle.duration))
            weight[0] = (mass - setup.hook_mass) * setup.gravity
            u_ref = u_ref - weight
        return control_law(xi, xi_ref + offset, u_ref, gains_at(bundle, t), setup.limits)

    return tick


def _spread_us(values_ns: list[np.ndarray]) -> dict[str, float]:
    values = np.concatenate(values_ns) / 1e3
    return {
        "min": float(values.min()),
        "median": float(np.median(values)),
        "p95": float(np.percentile(values, 95)),
    }


def _ratio(over: list[np.ndarray], under: list[np.ndarray]) -> dict[str, float]:
    ratios = [float(np.median(a) / np.median(b)) for a, b in zip(over, under, strict=True)]
    return {"min": min(ratios), "median": float(np.median(ratios)), "max": max(ratios)}


def _spline_shape(spline: Spline) -> dict:
    return {
        "degree": spline.degree,
        "segments": spline.segments,
        "coded_channels": int(np.count_nonzero(spline.scales)),
        "channels": spline.channels,
    }


def bench_firmware(
    data: bytes,
    *,
    passes: int = 3,
    ticks: int | None = None,
    source: str = "given bytes",
    progress: Callable[[str], None] = print,
) -> dict:
    """Time and count the onboard core's tick on the bundle ``data`` (module docstring).

    ``ticks``: the first that many 500 Hz ticks of the plan (None: all of them).
    """
    from sim_bridge.onboard_core import library_path
    from sim_bridge.onboard_tracking import CoreBundle, CoreTracker

    bundle, setup = decode_bundle(data), TickSetup.firmware()
    times, estimates = _ticks(bundle, ticks)
    modifiers = (np.array(setup.shift), np.array(setup.shift_rate), setup.unloaded)
    core = CoreBundle(data)  # loads the built core, or raises OnboardCoreMissingError
    tracker = CoreTracker(core, setup.limits, setup.lead, setup.hook_mass, setup.gravity,
                          lambda: modifiers)  # fmt: skip
    law = python_tick(bundle, setup)
    measured: dict[str, list] = {"core": [], "binding": [], "python_law": []}
    costs: dict[str, list] = {"core": [], "python": []}
    differences = {"core_vs_binding": 0.0, "python_law_vs_core": 0.0}
    with tempfile.TemporaryDirectory() as scratch:
        harness = _build_harness(library_path(), Path(scratch))
        blob = Path(scratch) / "bundle.bin"
        blob.write_bytes(data)
        for run in range(passes):
            core_ns, core_cost, core_u = _time_core(harness, blob, setup, times, estimates)
            binding_ns, cost, binding_u = _time_python(tracker.command, times, estimates)
            law_ns, _, law_u = _time_python(law, times, estimates)
            for name, values in zip(measured, (core_ns, binding_ns, law_ns), strict=True):
                measured[name].append(values)
            costs["core"].append(core_cost)
            costs["python"].append(cost)
            differences["core_vs_binding"] = max(
                differences["core_vs_binding"], float(np.abs(core_u - binding_u).max())
            )
            differences["python_law_vs_core"] = max(
                differences["python_law_vs_core"], float(np.abs(law_u - core_u).max())
            )
            progress(
                f"pass {run + 1}/{passes}: {len(times)} ticks, median core "
                f"{np.median(core_ns) / 1e3:.3f} µs, binding {np.median(binding_ns) / 1e3:.2f} "
                f"µs, python law {np.median(law_ns) / 1e3:.1f} µs"
            )
    parts = tick_operations(bundle, setup)
    total = sum(parts.values(), Counter())
    flops = {"f32": total["f32_flops"], "f64": total["f64_flops"]}
    return {
        "source": source,
        "bundle_bytes": len(data),
        "duration_s": bundle.duration,
        "reference": _spline_shape(bundle.reference),
        "gains": _spline_shape(bundle.gains),
        "tick": f"hg_track, lead {setup.lead:g} s, shift and rate applied, unloaded",
        "ticks": len(times),
        "passes": passes,
        "host_tick_us": {name: _spread_us(values) for name, values in measured.items()},
        "timer_pair_cost_us": {
            name: float(np.median(values)) / 1e3 for name, values in costs.items()
        },
        "ratio_python_over_core": _ratio(measured["python_law"], measured["core"]),
        "ratio_python_over_binding": _ratio(measured["python_law"], measured["binding"]),
        "ratio_binding_over_core": _ratio(measured["binding"], measured["core"]),
        "max_abs_difference_u": differences,
        "flops_per_tick": {**flops, "total": flops["f32"] + flops["f64"]},
        "flops_by_part": {
            name: counter["f32_flops"] + counter["f64_flops"] for name, counter in parts.items()
        },
        "other_operations_per_tick": {name: total[name] for name in OTHER_OPERATIONS},
        "stm32f405": stm32f405_budget(total),
    }


def run_bench_firmware(
    mission: Mission | None = None, runs: int = 3, progress: Callable[[str], None] = print
) -> dict:
    """``groundstation bench firmware``: plan ``mission`` over 17 s, then
    :func:`bench_firmware` on its bundle with ``runs`` passes."""
    from groundstation.bench.uplink import plan_bundle

    planned = plan_bundle(mission, progress=progress)
    progress(f"timing the tick on the {len(planned.data)}-byte bundle")
    return bench_firmware(planned.data, passes=runs, source=f"plan of mission {planned.mission}",
                          progress=progress)  # fmt: skip
