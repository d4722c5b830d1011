"""A plan in two parts: the head and tail bundles fly the same reference and gains as the
whole plan's bundle, each on its own clock, and the split keeps clear of the grasp."""

import numpy as np
import pytest
from test_control_cases import feasible_plan

from drivers.protocol.bundle import decode_bundle, gains_at, load_mass_at, reference_at
from groundstation.bundling import (
    GRASP_CLEARANCE_S,
    HEAD_S,
    LAST_REPLANS_S,
    SHORTEST_TAIL_S,
    bundle_stage,
    plan_bundles,
    split_time,
)
from groundstation.control.lqr import Linearization, solve_lqr
from groundstation.control.reference import reference_from_plan
from groundstation.model.dynamics import HookedQuadrotor

PAYLOAD_MASS = 0.1


@pytest.fixture(scope="module")
def flight():
    model = HookedQuadrotor()
    plan = feasible_plan(model, payload_mass=PAYLOAD_MASS)
    reference = reference_from_plan(
        model, plan.times, plan.hook_states, plan.inputs, plan.load_masses
    )
    return reference, solve_lqr(reference, Linearization(model)).schedule


def test_the_split_keeps_clear_of_the_grasp():
    assert split_time(16.5, 12.0) == HEAD_S
    assert split_time(16.5, None) == HEAD_S
    near = split_time(16.5, HEAD_S + 0.4)
    assert near == pytest.approx(HEAD_S + 0.4 + GRASP_CLEARANCE_S)
    assert split_time(16.5, HEAD_S - 0.5) == pytest.approx(HEAD_S - 0.5 + GRASP_CLEARANCE_S)
    # a head ending shortly before the grasp would keep the last replans out: lengthened
    late = split_time(16.5, HEAD_S + LAST_REPLANS_S - 0.1)
    assert late == pytest.approx(HEAD_S + LAST_REPLANS_S - 0.1 + GRASP_CLEARANCE_S)
    assert split_time(16.5, HEAD_S + LAST_REPLANS_S + 0.1) == HEAD_S
    assert split_time(HEAD_S + SHORTEST_TAIL_S - 0.1, None) is None  # too short for a tail


def test_head_and_tail_fly_what_the_whole_bundle_flies(flight):
    reference, schedule = flight
    whole, _ = bundle_stage(reference, schedule, 3, 100.0)
    parts = plan_bundles(reference, schedule, 3, 100.0, split=True)
    head, tail = decode_bundle(parts.head), decode_bundle(parts.tail)
    offset = parts.tail_offset_s
    t_g = reference.grasp_time
    assert offset is not None and abs(offset - t_g) >= GRASP_CLEARANCE_S - 1e-9
    assert head.plan_id == tail.plan_id == 3
    assert head.start_time == 100.0 and tail.start_time == pytest.approx(100.0 + offset)
    assert head.duration == pytest.approx(offset)
    assert tail.duration == pytest.approx(whole.duration - offset)
    assert len(parts.head) + len(parts.tail) < 1.3 * len(_whole_bytes(reference, schedule))
    scale_x = np.abs([reference_at(whole, t)[0] for t in np.linspace(0, whole.duration, 50)]).max(0)
    scale_k = np.abs(gains_at(whole, 0.0)).max()
    for t in np.linspace(0.0, whole.duration, 167):
        part, local = (head, t) if t < offset else (tail, t - offset)
        x_part, u_part = reference_at(part, local)
        x_whole, u_whole = reference_at(whole, t)
        assert np.all(np.abs(x_part - x_whole) <= 0.01 * scale_x + 2e-4), t
        assert np.allclose(u_part, u_whole, rtol=0.02, atol=0.02), t
        assert np.abs(gains_at(part, local) - gains_at(whole, t)).max() < 0.05 * scale_k, t
        assert load_mass_at(part, local) == load_mass_at(whole, t), t


def test_a_grasp_in_the_head_switches_the_mass_there_and_the_tail_carries_it(flight):
    reference, schedule = flight
    t_g = reference.grasp_time
    _, data = bundle_stage(reference, schedule, 1, 0.0, window=(0.0, t_g + 1.0))
    head = decode_bundle(data)
    assert head.switch_time == pytest.approx(t_g)
    assert head.load_mass_after > head.load_mass_before
    _, data = bundle_stage(reference, schedule, 1, 0.0, window=(t_g + 1.0, reference.end_time))
    tail = decode_bundle(data)
    assert tail.load_mass_before == tail.load_mass_after == pytest.approx(head.load_mass_after)


def test_a_window_outside_the_plan_is_refused(flight):
    reference, schedule = flight
    with pytest.raises(ValueError, match="window"):
        bundle_stage(reference, schedule, 1, 0.0, window=(1.0, reference.end_time + 1.0))


def test_a_first_plan_flies_whole(flight):
    reference, schedule = flight
    parts = plan_bundles(reference, schedule, 1, 0.0, split=False)
    assert parts.tail == b"" and parts.tail_offset_s is None
    assert decode_bundle(parts.head).duration == pytest.approx(reference.duration)


def _whole_bytes(reference, schedule) -> bytes:
    return bundle_stage(reference, schedule, 3, 100.0)[1]
