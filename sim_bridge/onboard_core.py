"""The onboard tracking core (``firmware/src``, C99) loaded through ctypes, and its binding.

The install compiles the core into ``sim_bridge/_onboard_core<suffix>`` (``setup.py``), a
plain shared library without a Python API; :func:`core` loads it and declares its functions,
or raises :class:`OnboardCoreMissingError` saying how to build it. Besides the loading:

- the hand-written mirrors of the core's small structs (:class:`Header`, :class:`Limits`,
  :class:`Tracking`, :class:`Shift`): ctypes reads no C header, and :func:`declare` checks
  every mirror's size against the library's ``hg_sizeof``;
- the helpers the bindings share: :func:`opaque` storage for a structure the core sizes,
  float32 arguments (:func:`floats`), the limits' mirror (:func:`limits_mirror`), the
  error of a failed call (:func:`raise_for`), :func:`status_name` and :func:`crc32`;
- :func:`control_law`: u = sat(u* − K (ξ̂ − ξ*)), yaw error wrapped, in C;
- :class:`CoreMixer`: the rotor thrusts of an input with the mixer's saturation priorities
  (``hg_mix``: the yaw torque given up first, then roll and pitch).

The core computes in float32; results come back as float64 arrays of those values. The
bundle, the tracker and the shift are driven from :mod:`sim_bridge.onboard_tracking`, the
mission app and the supervisor from :mod:`sim_bridge.onboard_app`, both bound the same way.
"""

import ctypes
import functools
from importlib.machinery import EXTENSION_SUFFIXES
from pathlib import Path

import numpy as np

from drivers.errors import InputError, ProtocolError
from groundstation.errors import ShapeError
from groundstation.model.params import ActuatorLimits

LIBRARY = "_onboard_core"
"""Module name under which setup.py builds the core, beside this file."""
STATES, INPUTS, ROTORS = 16, 4, 4
OK, EMPTY, TIME, NOT_FINITE = 0, 13, 23, 24
"""hg_status values the bindings act on (``firmware/src/hg_core.h``)."""
_STATUS_NAMES = {OK: b"ok", EMPTY: b"zero channels or segments", TIME: b"plan time not finite",
                 NOT_FINITE: b"input not finite"}  # fmt: skip

_float_p = ctypes.c_void_p  # the address of a float32 array (numpy buffers go by address)


class OnboardCoreMissingError(ImportError):
    """The compiled core is not beside this module, cannot be loaded, or does not match it."""


class Header(ctypes.Structure):
    """hg_header: a bundle header's fields."""

    _fields_ = (
        ("plan_id", ctypes.c_uint32),
        ("start_time", ctypes.c_double),
        ("duration", ctypes.c_double),
        ("switch_time", ctypes.c_double),
        ("load_mass_before", ctypes.c_double),
        ("load_mass_after", ctypes.c_double),
        ("carried_shift", ctypes.c_double * 3),
    )


class Limits(ctypes.Structure):
    """hg_limits: the actuator bounds (:class:`ActuatorLimits`)."""

    _fields_ = (
        ("thrust_min", ctypes.c_float),
        ("thrust_max", ctypes.c_float),
        ("torque_max", ctypes.c_float * 3),
    )


class Tracking(ctypes.Structure):
    """hg_tracking: what the firmware adds to the bundle's reference while it flies it."""

    _fields_ = (
        ("feedforward_lead", ctypes.c_double),
        ("shift", ctypes.c_float * 3),
        ("shift_rate", ctypes.c_float * 3),
        ("hook_mass", ctypes.c_float),
        ("gravity", ctypes.c_float),
        ("unloaded", ctypes.c_int32),
    )


class Shift(ctypes.Structure):
    """hg_shift: the station's reference shift and its filter."""

    _fields_ = (
        ("bandwidth", ctypes.c_float),
        ("speed_limit", ctypes.c_float),
        ("limit", ctypes.c_float),
        ("period", ctypes.c_float),
        ("asked", ctypes.c_float * 3),
        ("shift", ctypes.c_float * 3),
        ("rate", ctypes.c_float * 3),
        ("unloaded", ctypes.c_int32),
    )


BUNDLE_STRUCT = 0
"""hg_struct of hg_bundle, held as opaque bytes."""
_MIRRORS = {1: Header, 2: Limits, 3: Tracking, 12: Shift}
"""hg_struct → its mirror here."""

_SIGNATURES = {
    "hg_crc32": (ctypes.c_uint32, (ctypes.c_void_p, ctypes.c_size_t)),
    "hg_bundle_decode": (ctypes.c_int, (ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p)),
    "hg_bundle_header": (ctypes.POINTER(Header), (ctypes.c_void_p,)),
    "hg_bundle_borrows_gains": (ctypes.c_int, (ctypes.c_void_p,)),
    "hg_bundle_gain_offset": (ctypes.c_int, (ctypes.c_void_p, ctypes.POINTER(ctypes.c_double))),
    "hg_reference_at": (ctypes.c_int, (ctypes.c_void_p, ctypes.c_double, _float_p, _float_p)),
    "hg_gains_at": (ctypes.c_int, (ctypes.c_void_p, ctypes.c_double, _float_p)),
    "hg_load_mass_at": (
        ctypes.c_int,
        (ctypes.c_void_p, ctypes.c_double, ctypes.POINTER(ctypes.c_double)),
    ),
    "hg_wrap_angle": (ctypes.c_float, (ctypes.c_float,)),
    "hg_control_law": (ctypes.c_int, (_float_p,) * 4 + (ctypes.c_void_p, _float_p)),
    "hg_mix": (ctypes.c_int, (_float_p, _float_p, ctypes.c_float, _float_p)),
    "hg_flown_reference": (
        ctypes.c_int,
        (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double, _float_p, _float_p),
    ),
    "hg_track": (
        ctypes.c_int,
        (ctypes.c_void_p,) * 3 + (ctypes.c_double, _float_p, _float_p),
    ),
    "hg_shift_init": (ctypes.c_int, (ctypes.c_void_p,) + (ctypes.c_float,) * 4),
    "hg_shift_ask": (ctypes.c_int, (ctypes.c_void_p, _float_p, ctypes.c_int32)),
    "hg_shift_switch": (ctypes.c_int, (ctypes.c_void_p, ctypes.POINTER(ctypes.c_double))),
    "hg_shift_reset": (ctypes.c_int, (ctypes.c_void_p,)),
    "hg_shift_step": (ctypes.c_int, (ctypes.c_void_p,)),
    "hg_flown_load_mass": (
        ctypes.c_int,
        (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double, ctypes.POINTER(ctypes.c_double)),
    ),
    "hg_status_name": (ctypes.c_char_p, (ctypes.c_int,)),
    "hg_sizeof": (ctypes.c_size_t, (ctypes.c_int,)),
}


def library_path() -> Path | None:
    """The built core beside this module, or None."""
    here = Path(__file__).resolve().parent
    return next(
        (here / (LIBRARY + s) for s in EXTENSION_SUFFIXES if (here / (LIBRARY + s)).is_file()),
        None,
    )


_REBUILD = "reinstall the package (pip install -c constraints.txt -e .) to compile firmware/"


@functools.cache
def core() -> ctypes.CDLL:
    """The loaded core, its functions declared; :class:`OnboardCoreMissingError` if unusable."""
    path = library_path()
    if path is None:
        raise OnboardCoreMissingError(
            f"the onboard core is not built: no {LIBRARY}{EXTENSION_SUFFIXES[0]} in "
            f"{Path(__file__).resolve().parent}; {_REBUILD} (needs a C compiler)"
        )
    try:
        lib = ctypes.CDLL(str(path))
    except OSError as error:
        raise OnboardCoreMissingError(
            f"the onboard core {path} is unusable ({error}); {_REBUILD}"
        ) from None
    declare(lib, _SIGNATURES, _MIRRORS, "sim_bridge/onboard_core.py")
    differing = [f"status {s}" for s, n in _STATUS_NAMES.items() if lib.hg_status_name(s) != n]
    if differing:
        raise OnboardCoreMissingError(
            f"the onboard core {path} does not match sim_bridge/onboard_core.py "
            f"({', '.join(differing)}); {_REBUILD}"
        )
    return lib


def declare(lib: ctypes.CDLL, signatures: dict, mirrors: dict, binding: str) -> ctypes.CDLL:
    """Declare ``signatures`` (name → (result, arguments)) on the core and check that every
    mirror (hg_struct → ctypes.Structure) has the core's size; ``binding`` names the module
    that mirrors them. :class:`OnboardCoreMissingError` if the library does not match."""
    try:
        for name, (result, arguments) in signatures.items():
            function = getattr(lib, name)
            function.restype, function.argtypes = result, arguments
    except AttributeError as error:
        message = f"the onboard core {lib._name} is unusable ({error}); {_REBUILD}"
        raise OnboardCoreMissingError(message) from None
    sizeof = lib.hg_sizeof
    sizeof.restype, sizeof.argtypes = ctypes.c_size_t, (ctypes.c_int,)
    differing = [m.__name__ for k, m in mirrors.items() if sizeof(k) != ctypes.sizeof(m)]
    if differing:
        raise OnboardCoreMissingError(
            f"the onboard core {lib._name} does not match {binding} ({', '.join(differing)}); "
            f"{_REBUILD}"
        )
    return lib


def status_name(status: int) -> str:
    """The core's name of an hg_status (at most 27 bytes)."""
    return core().hg_status_name(status).decode()


def crc32(data: bytes) -> int:
    """The core's CRC-32 of ``data`` (zlib's)."""
    return int(core().hg_crc32(bytes(data), len(data)))


def opaque(which: int) -> tuple[ctypes.Array, int]:
    """Zeroed, 8-byte aligned storage for the core's structure ``which`` and its address."""
    storage = (ctypes.c_uint64 * -(-core().hg_sizeof(which) // 8))()
    return storage, ctypes.addressof(storage)


@functools.lru_cache(maxsize=16)
def limits_mirror(limits: ActuatorLimits) -> Limits:
    """The :class:`Limits` of ``limits`` (cached: the core reads it by address)."""
    return Limits(limits.thrust_min, limits.thrust_max, (ctypes.c_float * 3)(*limits.torque_max))


def raise_for(status: int, t: float | None = None) -> None:
    """The error of a failed evaluation: a non-finite time or input, else the status."""
    if status == TIME:
        raise InputError(f"t: not finite: {t}")
    if status == NOT_FINITE:
        raise ShapeError("control law: an input contains NaN or infinity")
    if status != OK:
        raise ProtocolError(f"onboard core: {status_name(status)}")


def floats(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a contiguous float32 array of ``shape``, else a :class:`ShapeError`."""
    array = np.ascontiguousarray(value, dtype=np.float32)
    if array.shape != shape:
        raise ShapeError(f"{name}: expected {shape}, got {array.shape}")
    return array


def control_law(xi, xi_ref, u_ref, gain, limits: ActuatorLimits) -> np.ndarray:
    """The core's u = sat(u* − K (ξ − ξ*)): the arguments of
    :func:`groundstation.control.onboard.control_law`, in float32.

    Returns
    -------
    The input (4,) [N, N m, body frame].
    """
    arrays = (
        floats("xi", xi, (STATES,)),
        floats("xi_ref", xi_ref, (STATES,)),
        floats("u_ref", u_ref, (INPUTS,)),
        floats("gain", gain, (INPUTS, STATES)),
    )
    u = np.zeros(INPUTS, dtype=np.float32)
    bounds = ctypes.addressof(limits_mirror(limits))
    raise_for(core().hg_control_law(*(a.ctypes.data for a in arrays), bounds, u.ctypes.data))
    return u.astype(np.float64)


class CoreMixer:
    """The core's mixer (``hg_mix``) of one frame: the rotor thrusts nearest an input that
    the rotors can produce, each in [0, ``rotor_max``], the yaw torque given up first, then
    roll and pitch, the total thrust clamped to [0, 4 ``rotor_max``] (the rule in
    ``firmware/src/hg_core.h``), in float32.

    Parameters
    ----------
    inverse
        A⁻¹ (4, 4), the inverse of the allocation matrix A (u = A f, rotors in mixer order).
    rotor_max
        The largest thrust of one rotor [N], > 0.

    Raises
    ------
    ShapeError
        If ``inverse`` is not (4, 4).
    InputError
        If ``inverse`` is not finite or ``rotor_max`` not a finite number > 0.
    """

    def __init__(self, inverse, rotor_max: float) -> None:
        self._lib = core()
        self._inverse = floats("inverse", inverse, (ROTORS, INPUTS))
        if not np.all(np.isfinite(self._inverse)):
            raise InputError("inverse: not finite")
        if not (np.isfinite(rotor_max) and rotor_max > 0):
            raise InputError(f"rotor_max: expected a finite number > 0, got {rotor_max}")
        self.rotor_max = float(rotor_max)
        self._u = np.zeros(INPUTS, dtype=np.float32)
        self._thrusts = np.zeros(ROTORS, dtype=np.float32)
        self._addresses = (self._u.ctypes.data, self._inverse.ctypes.data)

    def __call__(self, u) -> np.ndarray:
        """The rotor thrusts f (4,) [N], mixer order, for the input ``u`` (4,) [N, N m]."""
        if np.shape(u) != (INPUTS,):
            raise ShapeError(f"u: expected ({INPUTS},), got {np.shape(u)}")
        self._u[:] = u
        status = self._lib.hg_mix(*self._addresses, self.rotor_max, self._thrusts.ctypes.data)
        if status == NOT_FINITE:
            raise ShapeError(f"mixer: the input is not finite: {list(np.asarray(u))}")
        raise_for(status)
        return self._thrusts.astype(np.float64)
