"""A plan in two parts: the head and tail bundles fly the same reference and gains as the
whole plan's bundle, each on its own clock, and the split keeps clear of the grasp; a head
may fly the gains of the plan before it, at the same instants of the clock, and then goes
up without gains."""

import numpy as np
import pytest
from test_control_cases import feasible_plan

from drivers.protocol.bundle import decode_bundle, gains_at, load_mass_at, reference_at
from groundstation.bundling import (
    GRASP_CLEARANCE_S,
    HEAD_S,
    REFERENCE_TOLERANCE,
    SHORTEST_HEAD_S,
    SHORTEST_TAIL_S,
    TAIL_BEFORE_GRASP_S,
    borrowed_gains,
    bundle_stage,
    head_bundle,
    plan_split,
    split_time,
    tail_bundle,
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
    assert split_time(16.5, HEAD_S + TAIL_BEFORE_GRASP_S + 0.01) == HEAD_S
    # a head ending just before the grasp is shortened to end well before it ...
    shorter = split_time(16.5, HEAD_S + 0.2)
    assert shorter == pytest.approx(HEAD_S + 0.2 - TAIL_BEFORE_GRASP_S)
    assert split_time(16.5, HEAD_S - 0.5) == pytest.approx(HEAD_S - 0.5 - TAIL_BEFORE_GRASP_S)
    assert split_time(16.5, HEAD_S - GRASP_CLEARANCE_S - 0.01) == HEAD_S
    # ... unless that leaves too short a head: then it ends well after the grasp
    grasp = SHORTEST_HEAD_S + TAIL_BEFORE_GRASP_S - 0.1
    assert split_time(16.5, grasp, head_s=2.0) == pytest.approx(grasp + GRASP_CLEARANCE_S)
    assert split_time(HEAD_S + SHORTEST_TAIL_S - 0.1, None) is None  # too short for a tail


def test_head_and_tail_fly_what_the_whole_bundle_flies(flight):
    reference, schedule = flight
    whole, _ = bundle_stage(reference, schedule, 3, 100.0)
    offset = plan_split(reference)
    head_data = head_bundle(reference, schedule, 3, 100.0, offset)
    tail_data = tail_bundle(reference, schedule, 3, 100.0, offset)
    head, tail = decode_bundle(head_data), decode_bundle(tail_data)
    t_g = reference.grasp_time
    assert offset is not None and abs(offset - t_g) >= TAIL_BEFORE_GRASP_S - 1e-9
    assert head.plan_id == tail.plan_id == 3
    assert head.start_time == 100.0 and tail.start_time == pytest.approx(100.0 + offset)
    assert head.duration == pytest.approx(offset)
    assert tail.duration == pytest.approx(whole.duration - offset)
    assert len(head_data) + len(tail_data) < 1.3 * len(_whole_bytes(reference, schedule))
    scale_x = np.abs([reference_at(whole, t)[0] for t in np.linspace(0, whole.duration, 50)]).max(0)
    scale_k = np.abs(gains_at(whole, 0.0)).max()
    for t in np.linspace(0.0, whole.duration, 167):
        part, local = (head, t) if t < offset else (tail, t - offset)
        x_part, u_part = reference_at(part, local)
        x_whole, u_whole = reference_at(whole, t)
        # each within the fitting tolerance of the plan, so within twice it of each other
        assert np.all(np.abs(x_part - x_whole) <= 2 * REFERENCE_TOLERANCE * scale_x + 2e-4), t
        assert np.allclose(u_part, u_whole, rtol=2 * REFERENCE_TOLERANCE, atol=0.02), t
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


def test_a_borrowed_head_flies_the_earlier_plans_gains_at_the_same_instants(flight):
    reference, schedule = flight
    # the same plan 0.4 s into the flown one, each on its own clock: the gains it borrows are
    # the flown plan's at the same station time, whatever either plan calls that time
    later, head_s = 0.4, 2.0
    flown = schedule.moved(later)  # its grasp, too, at the same instant as the replan's
    origin = reference.start_time + later
    moved = borrowed_gains(reference, 100.0 + later, flown, 100.0 + later, origin, head_s)
    assert moved is not None and moved.break_time == pytest.approx(reference.grasp_time)
    for t in np.linspace(reference.start_time, reference.start_time + head_s, 23):
        assert np.allclose(moved.gain(t), flown.gain(t + later)), t
    own = head_bundle(reference, moved, 4, 100.4, head_s)
    borrowing = head_bundle(reference, None, 4, 100.4, head_s)
    head = decode_bundle(borrowing)  # the drone keeps the gains flying: none go up
    assert head.borrows_gains and head.duration == pytest.approx(head_s)
    assert len(borrowing) < len(own) - 500
    x_own, _ = reference_at(decode_bundle(own), 0.7)
    assert np.array_equal(reference_at(head, 0.7)[0], x_own)


def test_borrowed_gains_that_do_not_serve_the_head_are_refused(flight):
    reference, schedule = flight
    t_g = reference.grasp_time
    # the flown plan ended before the head would
    assert borrowed_gains(reference, 100.0 + reference.duration - 1.0, schedule, 100.0,
                          reference.start_time, HEAD_S) is None  # fmt: skip
    # gains that switch at another instant than the replan's grasp, inside its head or not
    for head_s in (t_g + 1.0 - reference.start_time, 1.0):
        late = borrowed_gains(reference, 100.3, schedule, 100.0, reference.start_time, head_s)
        assert late is None, head_s
    same = borrowed_gains(reference, 100.0, schedule, 100.0, reference.start_time, 1.0)
    assert same is not None and same.break_time == pytest.approx(t_g)


def _whole_bytes(reference, schedule) -> bytes:
    return bundle_stage(reference, schedule, 3, 100.0)[1]
