"""pymavlink's MAVLink 2 codec with the two holes in its signature check closed.

pymavlink 2.4's ``MAVLink.check_signature`` stores a frame's timestamp as the stream's
before it compares the signature: one wrongly signed frame stamped far in the future (2⁴⁸)
makes every later, correctly signed frame of that stream look old, and it is refused. And
``MAVLink.decode`` returns a frame of an unknown message id before any signature check, so
with a key set an unsigned or wrongly signed frame of an unknown id is still a message.

:class:`SigningCodec` is ``pymavlink.dialects.v20.common.MAVLink`` with both fixed: the
signature is compared first and nothing about the stream changes unless it matches, and a
frame of an unknown id must pass the same check as any other (its signature, or the
codec's ``allow_unsigned_callback``) or it is refused with pymavlink's own
``MAVError("Invalid signature")`` (a ``BAD_DATA`` under robust parsing). Both the station's
port and the fake vehicle use it, so they refuse alike.
"""

import hashlib
import hmac

from pymavlink.dialects.v20 import common

_SIGNATURE = 6
"""Bytes of the signature at the end of a signed frame."""
_SIGNATURE_BLOCK = common.MAVLINK_SIGNATURE_BLOCK_LEN
"""Link id, 6-byte timestamp and signature."""
_NEW_STREAM_SLACK = 6000 * 1000
"""A new stream's first timestamp may lag ours by this much [10 µs] (one minute, as MAVLink)."""


def _signed_v2(frame: bytes) -> bool:
    return (
        len(frame) >= common.HEADER_LEN_V2 + 2 + _SIGNATURE_BLOCK
        and frame[0] == common.PROTOCOL_MARKER_V2
        and bool(frame[2] & common.MAVLINK_IFLAG_SIGNED)
    )


def _message_id(frame: bytes) -> int:
    if frame[0] == common.PROTOCOL_MARKER_V2:
        return int.from_bytes(frame[7:10], "little")
    return frame[5]


class SigningCodec(common.MAVLink):
    """The MAVLink 2 codec of ``common.xml`` whose signature check (module docstring) holds."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        """True if ``msgbuf`` is signed with our key and newer than its stream's last frame.

        Only a frame that passes both moves its stream's timestamp (and ours) forward.
        """
        signing = self.signing
        frame = bytes(msgbuf)
        digest = hashlib.sha256(signing.secret_key + frame[:-_SIGNATURE]).digest()[:_SIGNATURE]
        if not hmac.compare_digest(digest, frame[-_SIGNATURE:]):
            return False
        link_id = frame[-_SIGNATURE_BLOCK]
        timestamp = int.from_bytes(frame[-12:-_SIGNATURE], "little")
        stream = (link_id, srcSystem, srcComponent)
        last = signing.stream_timestamps.get(stream)
        if last is not None and timestamp <= last:
            return False
        if last is None and timestamp + _NEW_STREAM_SLACK < signing.timestamp:
            return False
        signing.stream_timestamps[stream] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True

    def decode(self, msgbuf: bytearray) -> common.MAVLink_message:
        """pymavlink's decode; with a key, frames of unknown ids are checked too."""
        message = super().decode(msgbuf)
        if self.signing.secret_key is None or not isinstance(message, common.MAVLink_unknown):
            return message
        frame = bytes(msgbuf)
        if _signed_v2(frame) and self.check_signature(msgbuf, frame[5], frame[6]):
            return message
        allow = self.signing.allow_unsigned_callback
        if allow is not None and allow(self, _message_id(frame)):
            return message
        raise common.MAVError("Invalid signature")
