"""The bytes that go up: a plan's reference and gains as bundles, whole or in two parts.

:func:`bundle_stage` encodes a plan time window ``[begin, end]`` of a reference ξ*(t), u*(t)
and its gain schedule K(t) as one :class:`~drivers.protocol.bundle.Bundle`, its plan time 0
at ``begin``. A plan with its own gains goes up whole. A replan whose head can fly the gains
of the plan it replaces (:func:`borrowed_gains`: the replan starts from that plan's state
and stays within centimetres of it, so the LTV-LQR gains along the two differ little) goes
up in two parts (:func:`split_time`): a *head* without gains (a bundle that borrows them,
:class:`~drivers.protocol.bundle.Bundle`: the drone keeps the gains flying, at the same
instants of its clock), about a third of the whole plan's bytes, and the *tail*, the rest
of the plan with its own gains, made while the head uploads (the Riccati sweep runs
backwards from the plan's end, so even the head's gains would need the whole horizon) and
sent into the other slot shortly before the head ends, unless a newer replan took the slot
first. The drone switches from head to tail as between any two plans (atomic, at the agreed
time); both carry the same plan id, so a shift of the flying plan, or its "no payload",
applies to either.
"""

import functools

import numpy as np

from drivers.protocol.bundle import Bundle, encode_bundle, gains_at, reference_at
from drivers.protocol.gains import compress_gains, compress_reference
from groundstation.control.lqr import GainSchedule
from groundstation.control.onboard import TrackingSource
from groundstation.control.reference import Reference
from groundstation.errors import ConfigError

HEAD_S = 6.0
"""Length of a replan's head [s]: its tail goes up only ``TAIL_LEAD_S`` (2.5 s) before the
head ends (:mod:`groundstation.mission.tail_flow`), so the next replan, due within about
2 s, usually takes the spare slot first and the tail never goes up: about one upload per
replan on a radio shared with the poses."""
SHORTEST_HEAD_S = 1.5
"""A head shortened to keep its end away from the grasp is at least this long [s]."""
TAIL_BEFORE_GRASP_S = 0.5
"""The switch from head to tail comes at least this long before the planned grasp [s] ...
"""
GRASP_CLEARANCE_S = 1.0
"""... or, where the head cannot be shortened that far, this long after it [s]: the
switch stays out of the grasp's way."""
SHORTEST_TAIL_S = 1.0
"""A plan that would leave a tail shorter than this [s] is flown whole."""
REFERENCE_TOLERANCE = 3e-2
"""The reference splines' relative fitting tolerance (:func:`bundle_stage`)."""
_EPS = 1e-9


def split_time(duration: float, grasp_time: float | None, head_s: float = HEAD_S) -> float | None:
    """Where a plan of ``duration`` [s] with its grasp at ``grasp_time`` [s, plan time] is
    split into head and tail [s, plan time], or None to fly it whole.

    The head is ``head_s`` long; one that would end less than :data:`TAIL_BEFORE_GRASP_S`
    before the grasp or less than :data:`GRASP_CLEARANCE_S` after it ends
    :data:`TAIL_BEFORE_GRASP_S` before the grasp if that leaves :data:`SHORTEST_HEAD_S`,
    else :data:`GRASP_CLEARANCE_S` after it.
    """
    split = head_s
    if grasp_time is not None and -TAIL_BEFORE_GRASP_S < split - grasp_time < GRASP_CLEARANCE_S:
        shorter = grasp_time - TAIL_BEFORE_GRASP_S
        split = shorter if shorter >= SHORTEST_HEAD_S else grasp_time + GRASP_CLEARANCE_S
    return split if split <= duration - SHORTEST_TAIL_S else None


def bundle_stage(
    reference: Reference,
    schedule: GainSchedule | None,
    plan_id: int,
    start_time: float,
    window: tuple[float, float] | None = None,
    carried_shift: tuple[float, float, float] = (0.0, 0.0, 0.0),
    samples_per_segment: int = 351,
    reference_tolerance: float = REFERENCE_TOLERANCE,
    gain_tolerance: float = 2e-2,
) -> tuple[Bundle, bytes]:
    """The bundle flying ``window`` (default: all) of ``reference`` with ``schedule`` (None:
    the bundle borrows the gains flying).

    ``start_time`` [s, station clock] is when the plan's first node is; the bundle starts
    ``window[0]`` [s, plan time] into the plan; ``carried_shift`` [m] is the flying plan's
    shift that its reference includes (:class:`~drivers.protocol.bundle.Bundle`). The
    tolerances are the splines' relative fitting tolerances (:mod:`drivers.protocol.gains`):
    the reference's positions, velocities, attitude and rod angles stay within the drivers'
    absolute ceilings (0.2 mm, 0.5 mrad: the hook point within about half a millimetre),
    its rates and inputs within 3 % of their largest sample, K(t) within about 3 % of its
    largest entry. A replan's head across the grasp then takes 2.0–2.8 KB instead of
    2.3–3.3 KB with 1e-2, and the class campaign (lockstep, seed 1000) grasps as often
    (91/100 either way, 6 runs won and 6 lost).
    """
    begin, end = (reference.start_time, reference.end_time) if window is None else window
    if not reference.start_time - _EPS <= begin < end <= reference.end_time + _EPS:
        raise ConfigError(f"window {window!r} outside the plan's [{reference.start_time}, "
                         f"{reference.end_time}] s")  # fmt: skip
    times, states, inputs = [], [], []
    for index, segment in enumerate(reference.segments):
        lo, hi = max(segment.start, begin), min(segment.end, end)
        if hi - lo <= _EPS:
            continue
        share = (hi - lo) / (segment.end - segment.start)
        t = np.linspace(lo, hi, max(8, round(samples_per_segment * share)))
        times.append(t - begin)
        states.append(reference.state(t, index))
        inputs.append(reference.input(t, index))
    inner = tuple(b - begin for b in reference.breaks[1:-1] if begin + _EPS < b < end - _EPS)
    breaks = (0.0, *inner, end - begin)
    t_g = reference.grasp_time
    grasp_inside = t_g is not None and begin + _EPS < t_g < end - _EPS
    bundle = Bundle(
        plan_id=plan_id,
        start_time=float(start_time + begin - reference.start_time),
        duration=end - begin,
        switch_time=t_g - begin if grasp_inside else end - begin,
        load_mass_before=float(reference.load_mass(begin)),
        load_mass_after=float(reference.load_mass(end)),
        reference=compress_reference(
            np.concatenate(times),
            np.vstack(states),
            np.vstack(inputs),
            breaks,
            relative_tolerance=reference_tolerance,
        ),
        gains=None if schedule is None else _gain_window(schedule, begin, end, gain_tolerance),
        carried_shift=carried_shift,
    )
    return bundle, encode_bundle(bundle)


def bundle_tracking_source(bundle: Bundle) -> TrackingSource:
    """The onboard law's source read from an uploaded bundle, exactly as the drone evaluates it
    (plan time t ∈ [0, T]; :func:`~drivers.protocol.bundle.reference_at` and
    :func:`~drivers.protocol.bundle.gains_at`)."""
    return TrackingSource(
        functools.partial(reference_at, bundle), functools.partial(gains_at, bundle)
    )


def _gain_window(schedule: GainSchedule, begin: float, end: float, tolerance: float):
    """The gain spline of K(t) over [begin, end], its time 0 at ``begin``."""
    t = schedule.times
    inside = (t > begin + _EPS) & (t < end - _EPS)
    times = np.concatenate([[begin], t[inside], [end]]) - begin
    gains = np.concatenate(
        [schedule.gain(begin)[None], schedule.gains[inside], schedule.gain(end)[None]]
    )
    inner = tuple(b - begin for b in schedule.breaks[1:-1] if begin + _EPS < b < end - _EPS)
    return compress_gains(times, gains, (0.0, *inner, end - begin), tolerance)


def plan_split(reference: Reference) -> float | None:
    """:func:`split_time` of ``reference`` [s, plan time from its start], or None."""
    t_g = reference.grasp_time
    return split_time(reference.duration, None if t_g is None else t_g - reference.start_time)


def head_bundle(
    reference: Reference,
    schedule: GainSchedule | None,
    plan_id: int,
    start_time: float,
    offset: float,
    carried_shift: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> bytes:
    """The head of ``reference`` up to ``offset`` [s, plan time from its start], flown with
    ``schedule`` (its own gains), or None: with the gains flying (:func:`borrowed_gains`)."""
    window = (reference.start_time, reference.start_time + offset)
    return bundle_stage(reference, schedule, plan_id, start_time, window, carried_shift)[1]


def tail_bundle(
    reference: Reference, schedule: GainSchedule, plan_id: int, start_time: float, offset: float
) -> bytes:
    """The tail of ``reference`` from ``offset`` [s, plan time from its start] on."""
    window = (reference.start_time + offset, reference.end_time)
    return bundle_stage(reference, schedule, plan_id, start_time, window)[1]


def borrowed_gains(
    reference: Reference,
    start_time: float,
    flown: GainSchedule,
    flown_start_time: float,
    flown_reference_start: float,
    offset: float,
) -> GainSchedule | None:
    """The gains the drone flies a head of ``reference`` with when it borrows them from the
    plan flown before (module docstring), in ``reference``'s time, or None where they do not
    serve.

    ``start_time`` [s, station clock] is when ``reference``'s first node is; ``flown`` is
    the earlier plan's schedule in its own time, whose node ``flown_reference_start`` [s]
    lies at ``flown_start_time`` [s, station clock]; ``offset`` [s] the head's length. They
    serve when they cover the head and switch at the same grasp as ``reference`` (half a
    controller tick apart at most), or neither has a grasp: a later replan borrows them
    again, and its head may reach the grasp.
    """
    moved = flown.moved(
        (flown_start_time - flown_reference_start) - (start_time - reference.start_time)
    )
    begin, end = reference.start_time, reference.start_time + offset
    if moved.times[0] > begin + _EPS or moved.times[-1] < end - _EPS:
        return None
    grasp, lent = reference.grasp_time, moved.break_time
    if (grasp is None) != (lent is None) or (grasp is not None and abs(grasp - lent) > 1e-3):
        return None
    return moved
