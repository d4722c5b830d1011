"""The onboard core's bundle, tracker and shift (``firmware/src``, in C) driven from Python.

The core is loaded and bound in :mod:`sim_bridge.onboard_core`; here:

- :class:`CoreBundle`: a bundle's bytes decoded by the C decoder (a refusal raises
  :class:`BundleRefusedError` with the core's status), with ξ*(t), u*(t) (drone form, eq. 1 [SI];
  thrust [N], torques [N m]), K(t) (4, 16) and the load mass m_L(t) [kg] evaluated in C at
  plan time t [s] (a bundle that borrows its gains, G = 0, has K(t) once the mission app's
  switch attached those of the plan before it: a slot's :meth:`CoreBundle.view`);
- :class:`CoreTracker`: the firmware's control tick of a flying bundle in C: the flown
  reference (shift [m, world] and its rate [m/s] added, u* read ``feedforward_lead`` ahead,
  the payload's weight taken out when unloaded), K(t), the law; and the load mass flown
  (the hook's alone when unloaded);
- :class:`CoreShift`: the station's reference shift as the firmware applies it, one
  ``hg_shift`` in C: the asked shift clamped, the critically damped filter (with its speed
  limit) stepped every control period, the switch to another plan, the "no payload" flag.

The core computes in float32; results come back as float64 arrays of those values.
"""

import ctypes
from collections.abc import Callable

import numpy as np

from drivers.errors import InputError, ProtocolError
from drivers.protocol.bundle import Bundle, encode_bundle
from groundstation.control.onboard import TrackingSource
from groundstation.errors import ShapeError
from groundstation.model.params import ActuatorLimits
from sim_bridge.onboard_core import (
    BUNDLE_STRUCT,
    EMPTY,
    INPUTS,
    NOT_FINITE,
    OK,
    STATES,
    Shift,
    Tracking,
    core,
    floats,
    limits_mirror,
    opaque,
    raise_for,
    status_name,
)


class BundleRefusedError(ProtocolError):
    """The core's decoder refused the bytes; ``status`` is its hg_status, ``name`` its name."""

    def __init__(self, status: int, name: str) -> None:
        super().__init__(f"bundle refused by the onboard core: {name}")
        self.status = status
        self.name = name


def _buffer(count: int) -> tuple[np.ndarray, int]:
    """A float32 array of ``count`` zeros and its address, for the core to read or write."""
    array = np.zeros(count, dtype=np.float32)
    return array, array.ctypes.data


def _time(t) -> float:
    if isinstance(t, bool) or not isinstance(t, (int, float, np.floating, np.integer)):
        raise InputError(f"t: expected a number of seconds, got {type(t).__name__}")
    return float(t)


class CoreBundle:
    """One bundle as the drone holds it: its bytes and the core's decoded view of them.

    Parameters
    ----------
    data
        Exactly one encoded bundle (``drivers.protocol.bundle`` format 4).

    Raises
    ------
    BundleRefusedError
        If the core's decoder refuses the bytes (a :class:`ProtocolError`).
    """

    def __init__(self, data: bytes) -> None:
        lib = core()
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise ProtocolError(f"bundle: expected bytes, got {type(data).__name__}")
        data = bytes(data)
        self._bytes = (ctypes.c_uint8 * len(data)).from_buffer_copy(data)
        """The bytes the decoded view points into, owned here."""
        self._struct, address = opaque(BUNDLE_STRUCT)
        status = lib.hg_bundle_decode(ctypes.addressof(self._bytes), len(data), address)
        if status != OK:
            raise BundleRefusedError(status, status_name(status))
        self._attach(address, len(data))

    @classmethod
    def view(cls, address: int, owner: object) -> "CoreBundle":
        """The hg_bundle already decoded at ``address``, inside ``owner`` (kept alive here):
        a plan slot of :class:`~sim_bridge.onboard_app.OnboardApp`."""
        bundle = cls.__new__(cls)
        bundle._bytes = owner
        bundle._attach(address, 0)
        return bundle

    def _attach(self, address: int, length: int) -> None:
        self._lib = lib = core()
        self.address = address
        """Address of the decoded hg_bundle (kept alive by this object)."""
        self._length = length
        header = lib.hg_bundle_header(self.address).contents
        self.plan_id: int = header.plan_id
        self.start_time: float = header.start_time
        """Plan time 0 [s, station clock]."""
        self.duration: float = header.duration
        """T [s]."""
        self.switch_time: float = header.switch_time
        """Load mass switch [s, plan time]."""
        self.load_mass_before: float = header.load_mass_before
        self.load_mass_after: float = header.load_mass_after
        self.carried_shift: tuple[float, float, float] = tuple(header.carried_shift)
        """[m, world]."""
        self._xi, self._xi_at = _buffer(STATES)
        self._u, self._u_at = _buffer(INPUTS)
        self._k, self._k_at = _buffer(INPUTS * STATES)
        self._mass = ctypes.c_double()

    @classmethod
    def from_bundle(cls, bundle: Bundle) -> "CoreBundle":
        """The core's decoding of ``bundle``'s bytes (``encode_bundle`` is deterministic)."""
        return cls(encode_bundle(bundle))

    def __len__(self) -> int:
        """Length of the bundle's bytes (0 for a :meth:`view`)."""
        return self._length

    def reference_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """ξ*(t) (16,) and u*(t) (4,) at plan time ``t`` [s], clamped to [0, T]."""
        t = _time(t)
        raise_for(self._lib.hg_reference_at(self.address, t, self._xi_at, self._u_at), t)
        return self._xi.astype(np.float64), self._u.astype(np.float64)

    @property
    def borrows_gains(self) -> bool:
        """The bundle has no gain block (G = 0): it flies the gains of the plan before it."""
        return bool(self._lib.hg_bundle_borrows_gains(self.address))

    @property
    def gain_offset(self) -> float | None:
        """K is read at t + this [s]: 0 for own gains, start − start_prev (summed along a
        chain) for borrowed ones; None while a borrowing bundle has none attached."""
        status = self._lib.hg_bundle_gain_offset(self.address, ctypes.byref(self._mass))
        return self._mass.value if status == OK else None

    def gains_at(self, t: float) -> np.ndarray:
        """K(t) (4, 16) at plan time ``t`` [s], clamped to [0, T] (borrowed: at t +
        :attr:`gain_offset`, clamped to their span; a ProtocolError while none are attached)."""
        t = _time(t)
        status = self._lib.hg_gains_at(self.address, t, self._k_at)
        if status == EMPTY and self.borrows_gains:
            raise ProtocolError(f"plan {self.plan_id}: borrows gains, none attached (no switch)")
        raise_for(status, t)
        return self._k.astype(np.float64).reshape(INPUTS, STATES)

    def load_mass_at(self, t: float) -> float:
        """m_L [kg] at plan time ``t`` [s]: the "after" mass from the switch time on."""
        t = _time(t)
        raise_for(self._lib.hg_load_mass_at(self.address, t, ctypes.byref(self._mass)), t)
        return self._mass.value


Modifiers = Callable[[], tuple[np.ndarray, np.ndarray, bool]]
"""() → (applied shift (3,) [m, world], its rate (3,) [m/s], unloaded)."""


class CoreTracker:
    """The firmware's tracking of one flying bundle, each call one ``hg_track`` in C.

    Parameters
    ----------
    bundle
        The decoded bundle.
    limits
        Thrust and torque bounds.
    feedforward_lead
        u* is read this far ahead of t [s].
    hook_mass
        m_L of the hook alone [kg], what an unloaded drone carries.
    gravity
        [m/s²].
    modifiers
        Read at every call: what the firmware adds to the reference now.
    """

    def __init__(
        self,
        bundle: CoreBundle,
        limits: ActuatorLimits,
        feedforward_lead: float,
        hook_mass: float,
        gravity: float,
        modifiers: Modifiers,
    ) -> None:
        self.bundle = bundle
        self._lib = core()
        self._modifiers = modifiers
        self._limits = limits_mirror(limits)
        self._tracking = Tracking(
            feedforward_lead=feedforward_lead, hook_mass=hook_mass, gravity=gravity
        )
        self._shift = np.ctypeslib.as_array(self._tracking.shift)
        self._rate = np.ctypeslib.as_array(self._tracking.shift_rate)
        self._addresses = (
            bundle.address,
            ctypes.addressof(self._tracking),
            ctypes.addressof(self._limits),
        )
        self._xi, self._xi_at = _buffer(STATES)
        self._xi_ref, self._xi_ref_at = _buffer(STATES)
        self._u, self._u_at = _buffer(INPUTS)
        self._mass = ctypes.c_double()
        self.source = TrackingSource(self.reference, bundle.gains_at)
        """The flown reference and the bundle's gains, as the law reads them."""

    def _apply_modifiers(self) -> None:
        shift, rate, unloaded = self._modifiers()
        self._shift[:] = shift
        self._rate[:] = rate
        self._tracking.unloaded = bool(unloaded)

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The flown ξ*(t) (16,) and u* (4,) at plan time ``t`` [s]."""
        t = _time(t)
        self._apply_modifiers()
        bundle, tracking, _ = self._addresses
        status = self._lib.hg_flown_reference(bundle, tracking, t, self._xi_ref_at, self._u_at)
        raise_for(status, t)
        return self._xi_ref.astype(np.float64), self._u.astype(np.float64)

    def command(self, t: float, xi_estimate) -> np.ndarray:
        """The input (4,) [N, N m] at plan time ``t`` [s] for the estimate ξ̂ (16,)."""
        t = _time(t)
        if np.shape(xi_estimate) != (STATES,):
            raise ShapeError(f"xi: expected ({STATES},), got {np.shape(xi_estimate)}")
        self._apply_modifiers()
        self._xi[:] = xi_estimate
        raise_for(self._lib.hg_track(*self._addresses, t, self._xi_at, self._u_at), t)
        return self._u.astype(np.float64)

    def load_mass(self, t: float) -> float:
        """The load mass m_L [kg] flown at plan time ``t`` [s]: the bundle's m_L(min(t, T)),
        the hook's alone while unloaded."""
        t = _time(t)
        self._apply_modifiers()
        bundle, tracking, _ = self._addresses
        raise_for(self._lib.hg_flown_load_mass(bundle, tracking, t, ctypes.byref(self._mass)), t)
        return self._mass.value


class CoreShift:
    """The station's reference shift as the firmware applies it: one ``hg_shift`` in C.

    The applied shift s [m, world] follows the asked one a through the critically damped
    filter s̈ = ω_s² (a − s) − 2 ω_s ṡ, one semi-implicit Euler step of ``period`` per
    :meth:`step`, the rate's norm capped at ``speed_limit`` (``firmware/src/hg_core.h``,
    ``hg_shift``); float32.

    Parameters
    ----------
    bandwidth
        ω_s [rad/s], > 0.
    speed_limit
        Largest |ṡ| [m/s], > 0.
    limit
        Largest |a| per axis [m], ≥ 0 (larger asks are clamped).
    period
        The control period [s], > 0.

    Raises
    ------
    InputError
        If a parameter is not finite or out of its range.
    """

    def __init__(self, bandwidth: float, speed_limit: float, limit: float, period: float):
        self._lib = core()
        self._filter = Shift()
        self._address = ctypes.addressof(self._filter)
        status = self._lib.hg_shift_init(self._address, bandwidth, speed_limit, limit, period)
        if status != OK:
            raise InputError(
                "shift filter: expected finite bandwidth, speed limit, period > 0 and limit"
                f" >= 0, got {bandwidth}, {speed_limit}, {period}, {limit}"
            )
        self._asked, self._asked_at = _buffer(3)
        self._carried = (ctypes.c_double * 3)()

    @property
    def shift(self) -> np.ndarray:
        """The applied shift s (3,) [m, world]."""
        return np.array(self._filter.shift, dtype=float)

    @property
    def rate(self) -> np.ndarray:
        """Its rate ṡ (3,) [m/s, world]."""
        return np.array(self._filter.rate, dtype=float)

    @property
    def asked(self) -> np.ndarray:
        """The asked shift a (3,) [m, world], clamped."""
        return np.array(self._filter.asked, dtype=float)

    @property
    def unloaded(self) -> bool:
        """The station said "no payload" for the flying plan."""
        return bool(self._filter.unloaded)

    def modifiers(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """(s, ṡ, unloaded): what :class:`CoreTracker` adds to the reference now."""
        return self.shift, self.rate, self.unloaded

    def ask(self, shift, unloaded: bool) -> None:
        """The station asks for ``shift`` (3,) [m, world] (clamped per axis); ``unloaded``:
        no payload on the hook (its latest word). :class:`ShapeError` if not finite."""
        self._asked[:] = floats("shift", shift, (3,))
        status = self._lib.hg_shift_ask(self._address, self._asked_at, bool(unloaded))
        if status == NOT_FINITE:
            raise ShapeError(f"shift: not finite: {np.asarray(shift).tolist()}")
        raise_for(status)

    def switch(self, carried) -> None:
        """A switch to another plan whose reference includes ``carried`` (3,) [m, world]:
        s loses it, a returns to zero, the payload is on the hook again."""
        self._carried[:] = [float(c) for c in np.reshape(carried, 3)]
        raise_for(self._lib.hg_shift_switch(self._address, self._carried))

    def reset(self) -> None:
        """The plan has ended: s, ṡ and a back to zero (the "no payload" flag kept)."""
        raise_for(self._lib.hg_shift_reset(self._address))

    def step(self) -> None:
        """One control period of the filter."""
        raise_for(self._lib.hg_shift_step(self._address))
