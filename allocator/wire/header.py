"""The leading fields of an encoder frame's payload, read without decoding it: what a
node can tell about a frame from its first bytes (cheap rejection of frames of
another vehicle before decoding; the newest frames first when more arrive than a
period can take; :mod:`allocator.service.node`).

:func:`encode` writes a message's fields in field-number order, so an
``EncoderFrame`` payload starts with ``vehicle`` (field 1), ``seq`` (2) and
``stamp`` (3)::

    0x0a <length> <vehicle>  0x10 <varint seq>  0x19 <8-byte little-endian double>

:func:`frame_header` reads those and nothing else: it does not check the rest of
the payload (:func:`~allocator.wire.codec.decode` does), and returns None for a
payload that does not start that way (another writer's field order, a truncated or
garbage payload), which the caller then decodes in full.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

# the tags of fields 1 (length-delimited), 2 (varint), 3 (64-bit): (number << 3) | wire type
_VEHICLE_TAG, _SEQ_TAG, _STAMP_TAG = 0x0A, b"\x10", b"\x19"
_DOUBLE = struct.Struct("<d")


class FrameHeader(NamedTuple):
    """The leading fields of an encoded ``EncoderFrame``.

    Attributes:
        vehicle: the vehicle id's bytes (UTF-8), as on the wire.
        seq: the frame number.
        stamp: plant clock [s], not checked (may be NaN or negative).
    """

    vehicle: bytes
    seq: int
    stamp: float


def frame_vehicle(payload: bytes) -> bytes | None:
    """The vehicle id's bytes at the start of an encoder frame's ``payload``, or None if it
    does not start with one (the first part of :func:`frame_header`, cheaper)."""
    if len(payload) < 2 or payload[0] != _VEHICLE_TAG or payload[1] >= 0x80:
        return None  # a vehicle id is at most 64 bytes: its length is one byte
    end = 2 + payload[1]
    return payload[2:end] if len(payload) >= end else None


def frame_header(payload: bytes) -> FrameHeader | None:
    """The vehicle, seq and stamp at the start of an encoder frame's ``payload``, or None
    if it does not start as :func:`~allocator.wire.codec.encode` writes one (module
    docstring). Costs about a microsecond, whatever the payload's length."""
    if len(payload) < 2 or payload[0] != _VEHICLE_TAG or payload[1] >= 0x80:
        return None  # a vehicle id is at most 64 bytes: its length is one byte
    at = 2 + payload[1]
    vehicle = payload[2:at]
    if payload[at : at + 1] != _SEQ_TAG:
        return None
    seq, shift, end = 0, 0, min(at + 11, len(payload))  # a uint64 varint: <= 10 bytes
    while True:
        at += 1
        if at >= end:
            return None
        byte = payload[at]
        seq |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            break
    at += 1
    if payload[at : at + 1] != _STAMP_TAG or len(payload) < at + 9:
        return None
    return FrameHeader(vehicle, seq, _DOUBLE.unpack_from(payload, at + 1)[0])
