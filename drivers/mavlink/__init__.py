"""The MAVLink link on pymavlink: :class:`~drivers.mavlink.link.MavlinkLink`.

:mod:`.protocol` holds what it shares with the fake vehicle: URIs, the signing key file, the
world ↔ NED conventions, the private commands, tunnel payloads and named telemetry values.
"""
