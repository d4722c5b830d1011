"""The drivers' error hierarchy.

``drivers`` may not import ``groundstation`` (see DESIGN.md), so its errors live here. Each
derives from :class:`DriverError` and from the builtin it refines, so callers may catch
either.
"""


class DriverError(Exception):
    """Base class of every error the drivers raise on purpose."""


class ProtocolError(DriverError, ValueError):
    """Bytes, or the fields of a wire-format object, that break the format's rules.

    Raised by every decoder for malformed input (wrong magic, bad CRC, truncation, …) and by
    the constructors of wire-format objects whose fields could not be encoded.
    """


class ChecksumError(ProtocolError):
    """A packet whose checksum does not match its bytes: corrupted on the way."""


class InputError(DriverError, ValueError):
    """An array or option given to a drivers function has the wrong shape or value."""


class LinkError(DriverError, ConnectionError):
    """A link to a drone or a mocap server could not be opened, was lost, or refused a command.

    The message says which link (URI or address) and why.
    """


class StartRefusedError(LinkError):
    """The drone answered a start with a refusal.

    ``status`` is the :class:`~drivers.protocol.start.StartStatus` (over both links),
    ``reason`` the drone's words (may be empty).
    """

    def __init__(self, message: str, status, reason: str = "") -> None:
        super().__init__(message)
        self.status = status
        self.reason = reason
