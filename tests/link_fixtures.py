"""What the link tests share: a mission bundle, bounded scenarios and waiting for a condition.

Every scenario runs under ``asyncio.timeout``, so a hang fails the test instead of blocking.
"""

import asyncio

from test_protocol_mission import DURATION, GRASP, sample_times, synthetic_gains
from test_protocol_mission import synthetic_reference as synthetic_states

from drivers.protocol.bundle import Bundle, encode_bundle
from drivers.protocol.gains import compress_gains, compress_reference

SCENARIO_TIMEOUT = 20.0
"""The longest a scenario may take [s]."""


def mission_bundle_bytes(plan_id: int) -> bytes:
    """A 17 s mission bundle (about 5 KB) made as in test_protocol_mission."""
    times, phase = sample_times()
    states, inputs = synthetic_states(times, phase)
    breaks = (0.0, GRASP, DURATION)
    bundle = Bundle(
        plan_id=plan_id,
        start_time=0.0,
        duration=DURATION,
        switch_time=GRASP,
        load_mass_before=0.02,
        load_mass_after=0.096,
        reference=compress_reference(times, states, inputs, breaks, relative_tolerance=1e-3),
        gains=compress_gains(times, synthetic_gains(times, phase), breaks, 2e-3),
    )
    return encode_bundle(bundle)


def run(scenario):
    """Run the coroutine function ``scenario`` in a new event loop, within SCENARIO_TIMEOUT."""

    async def bounded():
        async with asyncio.timeout(SCENARIO_TIMEOUT):
            return await scenario()

    return asyncio.run(bounded())


async def wait_until(condition, timeout: float) -> None:
    """Poll ``condition()`` every 10 ms until it is true; TimeoutError after ``timeout`` [s]."""
    async with asyncio.timeout(timeout):
        while not condition():
            await asyncio.sleep(0.01)
