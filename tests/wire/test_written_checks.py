"""The per-period kinds (encoder frame, ground truth, torque command, allocator state)
check what they write instead of re-reading the message (allocator/wire/codec.py,
``checks_written``): this holds that their verdicts are the reader's. For values with
at most one bad field (wrong length, NaN, inf, out of range, a bad name, mode or
stamp), ``encode`` accepts exactly what ``from_message`` accepts on the same message
built without checks, writes the same bytes, and refuses with the reader's words."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from allocator.errors import MessageError
from allocator.wire import (
    AllocatorState,
    DriverFlags,
    EncoderFrame,
    GroundTruth,
    PeriodTimings,
    TorqueCommand,
    encode,
    from_message,
)
from allocator.wire.codec import _CODECS
from allocator.wire.fields import _STATUS
from pcv_proto import pcv_pb2 as pb

BAD_FLOATS = [math.nan, math.inf, -math.inf, -1.0, 1e300, -0.0]
finite = st.floats(-1e6, 1e6, allow_nan=False)


def floats(size: int) -> st.SearchStrategy[list[float]]:
    return st.lists(finite, min_size=size, max_size=size)


def bad_floats(size: int) -> st.SearchStrategy[list[float]]:
    """Wrong length, or one entry non-finite, negative or huge."""
    return st.one_of(
        st.lists(finite, min_size=size - 1, max_size=size - 1),
        st.lists(finite, min_size=size + 1, max_size=size + 1),
        st.tuples(floats(size), st.integers(0, size - 1), st.sampled_from(BAD_FLOATS)).map(
            lambda t: [*t[0][: t[1]], t[2], *t[0][t[1] + 1 :]]
        ),
    )


def bools(size: int) -> st.SearchStrategy[list[bool]]:
    return st.lists(st.booleans(), min_size=size, max_size=size)


def bad_bools(size: int) -> st.SearchStrategy[list[bool]]:
    return st.one_of(
        st.lists(st.booleans(), min_size=size - 1, max_size=size - 1),
        st.lists(st.booleans(), min_size=size + 1, max_size=size + 1),
    )


NAMES = st.sampled_from(["pcv-1", "v", "a" * 64])
BAD_NAMES = st.sampled_from(["", "a b", "a" * 65, "é", "x/y"])
STAMPS = st.floats(0.0, 1e10)
BAD_STAMPS = st.sampled_from([-1.0, math.nan, math.inf, 1.0000001e10, -0.0])
NUMBERS = st.floats(0.0, 1e6)
BAD_NUMBERS = st.sampled_from([-1e-9, math.nan, math.inf, -math.inf])
MODES = st.sampled_from(["naive", "pd", "pinv", "qp"])
BAD_MODES = st.sampled_from(["turbo", "PINV", "p i"])
STATUSES = st.sampled_from(sorted(_STATUS.to_proto))

# per kind: field -> (good, bad) strategies; a value has at most one bad field
FIELDS = {
    "encoder_frame": {
        "vehicle": (NAMES, BAD_NAMES),
        "stamp": (STAMPS, BAD_STAMPS),
        "positions": (floats(8), bad_floats(8)),
        "rates": (floats(8), bad_floats(8)),
        "saturated": (bools(8), bad_bools(8)),
        "back_emf_limited": (bools(8), bad_bools(8)),
        "watchdog_tripped": (bools(8), bad_bools(8)),
    },
    "ground_truth": {
        "vehicle": (NAMES, BAD_NAMES),
        "stamp": (STAMPS, BAD_STAMPS),
        "pose": (
            floats(3),
            st.tuples(floats(3), st.sampled_from(BAD_FLOATS[:3])).map(lambda t: [t[1], *t[0][1:]]),
        ),
        "twist": (
            floats(3),
            st.tuples(floats(3), st.sampled_from(BAD_FLOATS[:3])).map(lambda t: [*t[0][:2], t[1]]),
        ),
        "longitudinal": (
            floats(4),
            st.tuples(floats(4), st.sampled_from(BAD_FLOATS[:3])).map(lambda t: [t[1], *t[0][1:]]),
        ),
        "mu": (st.lists(NUMBERS, min_size=4, max_size=4), bad_floats(4)),
    },
    "torque_command": {
        "vehicle": (NAMES, BAD_NAMES),
        "frame_stamp": (STAMPS, BAD_STAMPS),
        "torques": (floats(8), bad_floats(8)),
        "mode": (MODES, BAD_MODES),
    },
    "allocator_state": {
        "vehicle": (NAMES, BAD_NAMES),
        "frame_stamp": (STAMPS, BAD_STAMPS),
        "mode": (MODES, BAD_MODES),
        "solver": (NAMES, BAD_NAMES),
        "pose": (
            floats(3),
            st.tuples(floats(3), st.sampled_from(BAD_FLOATS[:3])).map(
                lambda t: [*t[0][:1], t[1], *t[0][2:]]
            ),
        ),
        "slip": (floats(8), bad_floats(8)),
        "subset": (bools(8), bad_bools(8)),
        "tracking_error": (st.one_of(st.none(), NUMBERS), BAD_NUMBERS),
        "solve_time": (NUMBERS, BAD_NUMBERS),
        "residual": (NUMBERS, BAD_NUMBERS),
        "latency": (NUMBERS, BAD_NUMBERS),
    },
}


@st.composite
def fields(draw, kind: str) -> dict:
    spec = FIELDS[kind]
    bad = draw(st.sampled_from([None, *spec]))
    return {name: draw(spec[name][name == bad]) for name in spec} | {
        "seq": draw(st.integers(0, 2**64 - 1)),
        "status": draw(STATUSES),
    }


def value_and_message(kind: str, f: dict):
    """The library value of fields ``f`` and the message a writer without checks makes."""
    if kind == "encoder_frame":
        flags = [f["saturated"], f["back_emf_limited"], f["watchdog_tripped"]]
        value = EncoderFrame(
            f["vehicle"], f["seq"], f["stamp"], np.array(f["positions"]),
            np.array(f["rates"]), DriverFlags(*(np.array(b, dtype=bool) for b in flags)),
        )  # fmt: skip
        message = pb.EncoderFrame(
            vehicle=f["vehicle"], seq=f["seq"], stamp=f["stamp"], positions=f["positions"],
            rates=f["rates"], flags=pb.DriverFlags(**{n: f[n] for n in DriverFlags._fields}),
        )  # fmt: skip
    elif kind == "ground_truth":
        slip = np.column_stack([f["longitudinal"], np.zeros(4)])
        value = GroundTruth(
            f["vehicle"], f["seq"], f["stamp"], np.array(f["pose"]), np.array(f["twist"]),
            slip, np.array(f["mu"]),
        )  # fmt: skip
        message = pb.GroundTruth(
            vehicle=f["vehicle"], seq=f["seq"], stamp=f["stamp"],
            pose_in_world=pb.Pose2D(**dict(zip(["x", "y", "psi"], f["pose"], strict=True))),
            twist_in_body=pb.Twist2D(**dict(zip(["vx", "vy", "wz"], f["twist"], strict=True))),
            contact_slip_longitudinal=f["longitudinal"], contact_slip_lateral=[0.0] * 4,
            mu=f["mu"],
        )  # fmt: skip
    elif kind == "torque_command":
        value = TorqueCommand(
            f["vehicle"], f["seq"], f["frame_stamp"], np.array(f["torques"]), f["mode"],
            f["status"], "why",
        )  # fmt: skip
        message = pb.TorqueCommand(
            vehicle=f["vehicle"], frame_seq=f["seq"], frame_stamp=f["frame_stamp"],
            torques=f["torques"], mode=f["mode"], status=_STATUS.write("status", f["status"]),
            fallback_reason="why",
        )  # fmt: skip
    else:
        timings = PeriodTimings(1e-5, f["latency"], 1e-3)
        value = AllocatorState(
            f["vehicle"], f["seq"], f["frame_stamp"], f["mode"], f["solver"], np.array(f["pose"]),
            np.zeros(3), np.array(f["slip"]), np.array(f["subset"], dtype=bool), True,
            np.zeros(3), f["tracking_error"], f["status"], "", 3, f["solve_time"], f["residual"],
            timings,
        )  # fmt: skip
        message = pb.AllocatorState(
            vehicle=f["vehicle"], frame_seq=f["seq"], frame_stamp=f["frame_stamp"],
            mode=f["mode"], solver=f["solver"],
            estimated_pose_in_world=pb.Pose2D(
                **dict(zip(["x", "y", "psi"], f["pose"], strict=True))
            ),
            estimated_twist_in_body=pb.Twist2D(), slip=f["slip"], subset=f["subset"],
            consensus=True, pose_error_in_world=pb.Pose2D(),
            status=_STATUS.write("status", f["status"]), fallback_reason="", iterations=3,
            solve_time=f["solve_time"], residual=f["residual"],
            timings=pb.PeriodTimings(**timings._asdict()),
        )  # fmt: skip
        if f["tracking_error"] is not None:
            message.tracking_error = f["tracking_error"]
    message.schema_version = 1
    return value, message


@pytest.mark.parametrize("kind", sorted(FIELDS))
def test_the_writers_checks_give_the_readers_verdict(kind):
    assert _CODECS[kind].checks_written

    @settings(max_examples=300, deadline=None, derandomize=True)
    @given(f=fields(kind))
    def check(f):
        value, message = value_and_message(kind, f)
        try:
            from_message(kind, message)
        except MessageError as exc:
            with pytest.raises(MessageError) as refused:
                encode(kind, value)
            assert str(refused.value) == str(exc)
        else:
            assert encode(kind, value) == message.SerializeToString()

    check()
