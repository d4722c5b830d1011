"""Firmware refusals of a start travel back to the caller over both links, with a reason.

The real :class:`~sim_bridge.firmware.DroneFirmware` sits behind each fake; the link's
``start`` raises :class:`~drivers.errors.StartRefusedError` carrying the firmware's status
(``GEOFENCE``, ``EXPIRED``) and its words, and nothing is scheduled to fly.
"""

import time

import pytest
from link_fixtures import mission_bundle_bytes, run

from drivers.errors import LinkError, StartRefusedError
from drivers.link import open_link
from drivers.protocol.bundle import decode_bundle
from drivers.protocol.start import StartStatus, StartVerdict
from sim_bridge.fake_crazyflie import FakeCrazyflie
from sim_bridge.fake_mavlink import FakeMavlinkVehicle
from sim_bridge.firmware import DroneFirmware, FirmwareConfig

FAST = dict(connect_timeout=3.0, command_timeout=0.3, command_attempts=2)


@pytest.fixture(scope="module")
def bundle_bytes() -> bytes:
    return mission_bundle_bytes(plan_id=4)


def tight_fence() -> DroneFirmware:
    """A firmware whose fence (±0.1 m) the 17 s mission's reference leaves."""
    return DroneFirmware(
        config=FirmwareConfig(geofence_min=(-0.1, -0.1, 0.0), geofence_max=(0.1, 0.1, 0.5))
    )


def test_the_firmware_verdict_names_geofence_and_expiry(bundle_bytes):
    bundle = decode_bundle(bundle_bytes)
    verdict = tight_fence().on_start(0, bundle, 1.0)
    assert verdict.status is StartStatus.GEOFENCE and verdict.reason.startswith("geofence at")
    assert len(verdict.reason.encode()) <= 27 and not verdict.accepted
    firmware = DroneFirmware()
    firmware.tick(1000.0)  # the drone clock is past the plan's end
    late = firmware.on_start(1, bundle, 1.0)
    assert late.status is StartStatus.EXPIRED and "ends before now" in late.reason
    assert DroneFirmware().on_start(0, bundle, 1.0) == StartVerdict(StartStatus.ACCEPTED)
    joining = DroneFirmware()
    joining.tick(1.3)  # a replan verified after its switch time is joined on its own clock
    assert joining.on_start(0, bundle, 1.0) == StartVerdict(StartStatus.ACCEPTED)


@pytest.mark.parametrize("link", ["crazyflie", "mavlink"])
def test_a_geofence_refusal_reaches_the_links_start_call(link, bundle_bytes, tmp_path):
    firmware = tight_fence()

    async def scenario():
        if link == "crazyflie":
            fake = FakeCrazyflie(firmware, port=0)
            options = dict(cache_dir=tmp_path)
        else:
            fake = FakeMavlinkVehicle(firmware, port=0)
            options = FAST
        async with fake, open_link(fake.uri, **options) as drone:
            await drone.upload(bundle_bytes, slot=0)
            with pytest.raises(StartRefusedError) as refused:
                await drone.start(0, time.monotonic() + 0.5)
            # the slot stays open for a corrected plan: a new upload is accepted
            await drone.upload(bundle_bytes, slot=0)
            return refused.value

    error = run(scenario)
    assert isinstance(error, LinkError)
    assert error.status is StartStatus.GEOFENCE
    assert error.reason.startswith("geofence at t=")
    assert "GEOFENCE" in str(error) and error.reason in str(error)
    assert firmware.refused and firmware.refused[0][0] == 0
