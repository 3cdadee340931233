"""The compiled fast path of the encoder frame and the torque command
(allocator/wire/fast_codec.py, src/core/wire_codec.cpp) against protobuf's codec, the
reference: on every value it writes, the bytes are protobuf's; on every payload it reads,
the value is protobuf's reader's, bit for bit; whatever it declines (None), and every
payload protobuf's reader rejects, goes to the reference, so ``decode`` and ``encode``
keep their verdicts and error texts."""

import math
import struct

import numpy as np
import pytest
from google.protobuf.message import DecodeError

from allocator import _core
from allocator.allocation.result import AllocationStatus
from allocator.control.modes import CONTROLLER_MODES
from allocator.errors import MessageError
from allocator.wire import DriverFlags, EncoderFrame, MessageKind, TorqueCommand, decode, encode
from allocator.wire.codec import _CODECS, from_message, to_message

FRAME, COMMAND = MessageKind.ENCODER_FRAME, MessageKind.TORQUE_COMMAND
NAME_CHARS = "ABCXYZabcxyz0189_.-"
SEQS = [0, 1, 127, 128, 300, 2**32, 2**63, 2**64 - 1]
STAMPS = [0.0, -0.0, 5e-324, 1e-300, 0.001, 123.456, 1e10]
SPECIAL = [0.0, -0.0, 5e-324, -5e-324, 1e-310, 1.7976931348623157e308, -1.7976931348623157e308]


def reference_decode(kind: MessageKind, payload: bytes) -> object:
    """protobuf's reader (decode's path without the fast one); raises MessageError."""
    message = _CODECS[kind].type()
    try:
        message.ParseFromString(payload)
    except DecodeError as exc:
        raise MessageError(str(exc)) from None
    return from_message(kind, message)


def reference_encode(kind: MessageKind, value: object) -> bytes:
    return to_message(kind, value).SerializeToString()  # type: ignore[arg-type]


def check_declines_or_agrees(kind: MessageKind, writer, value: object) -> None:
    """A value protobuf's writer refuses is declined by the compiled ``writer`` and
    ``encode`` raises protobuf's MessageError, same text; one it takes is declined or
    written the same, and ``encode`` gives protobuf's bytes."""
    fast = writer(value)
    try:
        want = reference_encode(kind, value)
    except MessageError as exc:
        assert fast is None
        with pytest.raises(MessageError) as raised:
            encode(kind, value)
        assert str(raised.value) == str(exc)
        return
    assert fast is None or fast == want
    assert encode(kind, value) == want


def same(a: object, b: object) -> bool:
    """Equal values of equal types, floats and arrays bit for bit (and dtype, shape)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray)
        return (
            a.dtype == b.dtype
            and a.shape == b.shape
            and a.tobytes() == b.tobytes()
            and a.flags.writeable == b.flags.writeable
        )
    if isinstance(a, float):
        return struct.pack("<d", a) == struct.pack("<d", b)
    if isinstance(a, tuple):
        assert isinstance(b, tuple)
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def random_name(rng: np.random.Generator) -> str:
    size = int(rng.choice([1, 2, 5, 63, 64]))
    return "".join(rng.choice(list(NAME_CHARS), size))


def random_doubles(rng: np.random.Generator) -> np.ndarray:
    values = rng.normal(size=8) * 10.0 ** rng.integers(-5, 5)
    for k in rng.choice(8, int(rng.integers(0, 3)), replace=False):
        values[k] = rng.choice(SPECIAL)
    return values


def random_frame(rng: np.random.Generator) -> EncoderFrame:
    return EncoderFrame(
        random_name(rng),
        SEQS[int(rng.integers(len(SEQS)))] if rng.random() < 0.5 else int(rng.integers(0, 2**40)),
        float(rng.choice(STAMPS)) if rng.random() < 0.5 else float(rng.uniform(0, 1e4)),
        random_doubles(rng),
        random_doubles(rng),
        DriverFlags(*(rng.random(8) < 0.3 for _ in range(3))),
    )


def random_command(rng: np.random.Generator) -> TorqueCommand:
    return TorqueCommand(
        random_name(rng),
        SEQS[int(rng.integers(len(SEQS)))],
        float(rng.choice(STAMPS)),
        random_doubles(rng),
        CONTROLLER_MODES[int(rng.integers(4))],
        list(AllocationStatus)[int(rng.integers(len(AllocationStatus)))],
        "",
    )


def test_registered_statuses_follow_the_proto_numbers():
    from allocator.wire.fields import _STATUS

    for status in AllocationStatus:
        command = TorqueCommand("v", 1, 0.0, np.zeros(8), CONTROLLER_MODES[0], status)
        payload = _core.encode_torque_command(command)
        assert payload is not None
        assert same(_core.decode_torque_command(payload), reference_decode(COMMAND, payload))
        assert payload[-5:-3] == bytes([0x30, _STATUS.to_proto[status]])  # then 0xa0 0x06 0x01


@pytest.mark.parametrize("kind", [FRAME, COMMAND])
def test_valid_values_byte_for_byte_and_back(kind):
    rng = np.random.default_rng(11)
    make = random_frame if kind is FRAME else random_command
    fast_encode = _core.encode_encoder_frame if kind is FRAME else _core.encode_torque_command
    fast_decode = _core.decode_encoder_frame if kind is FRAME else _core.decode_torque_command
    for _ in range(3000):
        value = make(rng)
        payload = fast_encode(value)
        assert payload is not None, value
        assert payload == reference_encode(kind, value)
        assert encode(kind, value) == payload
        decoded = fast_decode(payload)
        assert decoded is not None
        assert same(decoded, reference_decode(kind, payload))
        assert same(decode(kind, payload), decoded)


def mutations(payload: bytes, rng: np.random.Generator) -> list[bytes]:
    """Truncations, single-byte changes, and non-canonical but valid rewrites."""
    out = [payload[:n] for n in range(len(payload))]
    for at in range(len(payload)):
        for value in {0x00, 0x01, 0x02, 0x7F, 0x80, 0xFF, int(rng.integers(256))}:
            out.append(payload[:at] + bytes([value]) + payload[at + 1 :])
    out += [
        payload + b"\x08\x01",  # an unknown field 1 varint after the version
        b"\xf8\x01\x05" + payload,  # unknown field 31 first
        payload[:-3],  # without the version
        payload[:-1] + b"\x02",  # version 2
        payload[:-1] + b"\x81\x00",  # non-minimal version varint
        payload + payload,  # every field twice (the last wins for scalars)
        payload[:-3] + b"\xa0\x06\x00" + payload[-3:],  # the version twice
    ]
    # seq as a non-minimal varint: 0x10 <seq bytes with a padding 0x80 0x00>
    at = payload.index(b"\x10", 2 + payload[1])
    end = at + 1
    while payload[end] & 0x80:
        end += 1
    seq = bytearray(payload[at + 1 : end + 1])
    seq[-1] |= 0x80
    out.append(payload[: at + 1] + bytes(seq) + b"\x00" + payload[end + 1 :])
    return out


@pytest.mark.parametrize("kind", [FRAME, COMMAND])
def test_any_payload_fast_is_none_or_the_reference(kind):
    """For every mutated payload: where protobuf's reader refuses, the fast path declines;
    where it accepts, the fast path declines or gives the same value."""
    rng = np.random.default_rng(12)
    make = random_frame if kind is FRAME else random_command
    fast_decode = _core.decode_encoder_frame if kind is FRAME else _core.decode_torque_command
    taken = declined = 0
    for _ in range(40):
        payload = reference_encode(kind, make(rng))
        for mutated in mutations(payload, rng):
            fast = fast_decode(mutated)
            try:
                want = reference_decode(kind, mutated)
            except MessageError:
                assert fast is None, mutated
                with pytest.raises(MessageError):
                    decode(kind, mutated)
                declined += 1
                continue
            if fast is None:
                declined += 1
            else:
                assert same(fast, want), mutated
                taken += 1
            assert same(decode(kind, mutated), want)
    assert taken and declined


def test_payloads_the_fast_path_leaves_to_protobuf():
    """Valid but not canonical, or with a fallback reason: declined, and decode reads them
    as before."""
    frame = random_frame(np.random.default_rng(13))
    payload = reference_encode(FRAME, frame)
    assert _core.decode_encoder_frame(bytearray(payload)) is None  # only bytes
    assert same(decode(FRAME, bytearray(payload)), reference_decode(FRAME, payload))
    appended = payload + b"\x08\x01"  # unknown field after the version: protobuf skips it
    assert _core.decode_encoder_frame(appended) is None
    assert same(decode(FRAME, appended), reference_decode(FRAME, appended))
    command = TorqueCommand(
        "pcv-1",
        5,
        0.005,
        np.ones(8),
        CONTROLLER_MODES[3],
        AllocationStatus.FALLBACK_INFEASIBLE,
        "infeasible: ü",
    )
    assert _core.encode_torque_command(command) is None
    payload = encode(COMMAND, command)
    assert payload == reference_encode(COMMAND, command)
    assert _core.decode_torque_command(payload) is None
    assert same(decode(COMMAND, payload), reference_decode(COMMAND, payload))


def bad_frames() -> list[EncoderFrame]:
    base = random_frame(np.random.default_rng(14))
    flags = base.flags
    return [
        base._replace(vehicle=""),
        base._replace(vehicle="a" * 65),
        base._replace(vehicle="a b"),
        base._replace(vehicle="é"),
        base._replace(seq=-1),
        base._replace(seq=2**64),
        base._replace(seq=np.int64(3)),  # protobuf takes it: the fast path leaves it
        base._replace(seq=True),
        base._replace(stamp=-1.0),
        base._replace(stamp=math.nan),
        base._replace(stamp=math.inf),
        base._replace(stamp=1.0000001e10),
        base._replace(stamp=3),  # an int: protobuf takes it
        base._replace(stamp=np.float64(2.5)),  # a float subclass: taken by both
        base._replace(positions=np.r_[base.positions[:7], math.nan]),
        base._replace(positions=np.r_[base.positions[:7], -math.inf]),
        base._replace(positions=base.positions[:7]),
        base._replace(positions=np.ones(8, dtype=np.float32)),
        base._replace(positions=list(base.positions)),
        base._replace(rates=np.tile(base.rates, 2)[::2]),  # not contiguous
        base._replace(rates=base.rates.reshape(2, 4)),
        base._replace(flags=DriverFlags(flags.saturated[:7], *flags[1:])),
        base._replace(flags=DriverFlags(flags.saturated.astype(np.uint8), *flags[1:])),
        base._replace(flags=DriverFlags(np.arange(8, dtype=np.uint8).view(bool), *flags[1:])),
        base._replace(flags=tuple(flags)),
    ]


@pytest.mark.parametrize("index", range(len(bad_frames())))
def test_writer_on_bad_frames_declines_or_agrees(index):
    check_declines_or_agrees(FRAME, _core.encode_encoder_frame, bad_frames()[index])


def bad_commands() -> list[TorqueCommand]:
    base = random_command(np.random.default_rng(15))
    return [
        base._replace(vehicle=""),
        base._replace(vehicle="x" * 65),
        base._replace(frame_seq=-3),
        base._replace(frame_stamp=-0.5),
        base._replace(frame_stamp=math.nan),
        base._replace(torques=np.r_[base.torques[:7], math.inf]),
        base._replace(torques=np.zeros(9)),
        base._replace(torques=np.zeros(8, dtype=np.float32)),
        base._replace(mode="fast"),
        base._replace(mode="qp"),  # the member's value: taken by both
        base._replace(status="optimal"),
        base._replace(status="unknown"),
        base._replace(fallback_reason=None),
        base._replace(fallback_reason="\ud800"),
    ]


@pytest.mark.parametrize("index", range(len(bad_commands())))
def test_writer_on_bad_commands_declines_or_agrees(index):
    check_declines_or_agrees(COMMAND, _core.encode_torque_command, bad_commands()[index])


@pytest.mark.parametrize("kind", [FRAME, COMMAND, MessageKind.ALLOCATOR_STATE])
def test_none_is_declined_and_refused_with_a_message_error(kind):
    """Regression: the compiled functions refused None with nanobind's TypeError, so
    ``encode(kind, None)`` and ``decode(kind, None)`` raised it instead of the
    MessageError of protobuf's path."""
    from allocator.wire.fast_codec import FAST_DECODE, FAST_ENCODE

    assert FAST_ENCODE[kind](None) is None
    with pytest.raises(MessageError, match=rf"^{kind}: cannot encode NoneType"):
        encode(kind, None)  # type: ignore[arg-type]
    if kind in FAST_DECODE:
        assert FAST_DECODE[kind](None) is None
        with pytest.raises(MessageError, match=rf"^{kind}: payload must be bytes. Got: NoneType"):
            decode(kind, None)  # type: ignore[arg-type]
