"""The bytes that go up: a plan's reference and gains as bundles, whole or in two parts.

:func:`bundle_stage` encodes a plan time window ``[begin, end]`` of a reference ξ*(t), u*(t)
and its gain schedule K(t) as one :class:`~drivers.protocol.bundle.Bundle`, its plan time 0
at ``begin``. A replan is flown in two parts (:func:`split_time`): a short *head* that goes
up first, so that a correction reaches the drone within a few tenths of a second of upload
instead of the whole remaining horizon's (about 0.8 s over the radio for 16 s), and the
*tail*, the rest of the same plan, uploaded into the other slot shortly before the head
ends (unless a newer replan replaced the plan by then) and started at the head's end. The
drone switches from head to tail as between any two plans (atomic, at the agreed time);
both carry the same plan id, so a shift of the flying plan, or its "no payload", applies
to either.
"""

from dataclasses import dataclass

import numpy as np

from drivers.protocol.bundle import Bundle, encode_bundle
from drivers.protocol.gains import compress_gains, compress_reference
from groundstation.control.lqr import GainSchedule
from groundstation.control.reference import Reference
from groundstation.errors import ConfigError

HEAD_S = 6.0
"""Length of a replan's head [s]: room for the next replans to switch in before the tail
must go up (:data:`groundstation.mission.plan_flow.TAIL_LEAD_S` before the head's
end), at about a third of the whole plan's bytes."""
GRASP_CLEARANCE_S = 1.0
"""A head lengthened past the planned grasp ends this long after it [s]: the switch to the
tail stays out of the grasp's way."""
LAST_REPLANS_S = 4.5
"""The head never ends within this long before the planned grasp [s] (it is lengthened past
the grasp instead): the tail takes the spare slot ``TAIL_LEAD_S`` (2.5 s) before the head
ends, and a replan that would switch in after that waits until the tail flies, by when the
grasp is too close to replan (seen on the class campaign: a head ending 2 s before the
grasp kept every replan out of the last 5 s while the payload left its forecast by 29 cm)."""
SHORTEST_TAIL_S = 1.0
"""A plan that would leave a tail shorter than this [s] is flown whole."""
_EPS = 1e-9


@dataclass(frozen=True)
class PlanBundles:
    """The encoded parts of one plan: ``head`` alone, or ``head`` then ``tail`` from
    ``tail_offset_s`` [s, plan time]."""

    head: bytes
    tail: bytes = b""
    tail_offset_s: float | None = None


def split_time(duration: float, grasp_time: float | None, head_s: float = HEAD_S) -> float | None:
    """Where a plan of ``duration`` [s] with its grasp at ``grasp_time`` [s, plan time] is
    split into head and tail [s, plan time], or None to fly it whole.

    The head is ``head_s`` long, lengthened to end :data:`GRASP_CLEARANCE_S` after the grasp
    when it would end less than :data:`LAST_REPLANS_S` before the grasp or less than
    :data:`GRASP_CLEARANCE_S` after it.
    """
    split = head_s
    if grasp_time is not None and -LAST_REPLANS_S < split - grasp_time < GRASP_CLEARANCE_S:
        split = grasp_time + GRASP_CLEARANCE_S
    return split if split <= duration - SHORTEST_TAIL_S else None


def bundle_stage(
    reference: Reference,
    schedule: GainSchedule,
    plan_id: int,
    start_time: float,
    window: tuple[float, float] | None = None,
    carried_shift: tuple[float, float, float] = (0.0, 0.0, 0.0),
    samples_per_segment: int = 351,
    reference_tolerance: float = 1e-2,
    gain_tolerance: float = 2e-2,
) -> tuple[Bundle, bytes]:
    """The bundle flying ``window`` (default: all) of ``reference`` with ``schedule``.

    ``start_time`` [s, station clock] is when the plan's first node is; the bundle starts
    ``window[0]`` [s, plan time] into the plan; ``carried_shift`` [m] is the flying plan's
    shift that its reference includes (:class:`~drivers.protocol.bundle.Bundle`). The
    tolerances are the splines' relative fitting tolerances (:mod:`drivers.protocol.gains`):
    on a 16.5 s plan 1e-2 and 2e-2 keep the reference within about 0.1 mm and K(t) within
    about 3 % of its largest entry, at less than half the bytes of the drivers' defaults.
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
        gains=_gain_window(schedule, begin, end, gain_tolerance),
        carried_shift=carried_shift,
    )
    return bundle, encode_bundle(bundle)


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


def plan_bundles(
    reference: Reference,
    schedule: GainSchedule,
    plan_id: int,
    start_time: float,
    split: bool,
    carried_shift: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> PlanBundles:
    """The plan's bundles: whole, or (``split``) head and tail at :func:`split_time`; the
    first carries ``carried_shift`` [m] (the tail follows its own head, shift and all)."""
    offset = None
    if split:
        t_g = reference.grasp_time
        offset = split_time(reference.duration, None if t_g is None else t_g - reference.start_time)
    if offset is None:
        whole = bundle_stage(reference, schedule, plan_id, start_time, None, carried_shift)
        return PlanBundles(whole[1])
    at = reference.start_time + offset
    window_head, window_tail = (reference.start_time, at), (at, reference.end_time)
    _, head = bundle_stage(reference, schedule, plan_id, start_time, window_head, carried_shift)
    _, tail = bundle_stage(reference, schedule, plan_id, start_time, window_tail)
    return PlanBundles(head, tail, offset)
