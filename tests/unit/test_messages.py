"""The wire codec: round trips, version first, located field errors, nothing but MessageError."""

from __future__ import annotations

import json
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from drapecell.core.errors import MessageError
from drapecell.core.messages import (
    MESSAGE_TYPES,
    Ack,
    CobotState,
    JointTrajectory,
    SafetyState,
    decode,
    describe,
    encode,
    key,
)
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_round_trip_and_nan_survives_to_be_rejected_by_the_driver():
    msg = JointTrajectory(
        id="t1", joint_names=["a"], dt=0.002, q=[[math.nan]], dq=[[0.0]], ddq=[[0.0]], max_dq=[1.0], max_ddq=[1.0], max_dddq=[1.0]
    )
    back = decode(JointTrajectory, encode(msg))
    assert back.id == "t1" and math.isnan(back.q[0][0])


def test_version_is_checked_first():
    raw = json.loads(encode(Ack(accepted=True)))
    raw["v"] = 7
    raw["accepted"] = "not a bool"
    with pytest.raises(MessageError, match="unsupported message version 7"):
        decode(Ack, json.dumps(raw).encode())


def test_field_errors_name_the_path():
    raw = json.loads(encode(CobotState(seq=1, joint_names=["a"], q=[0.0], dq=[0.0], tcp=[0] * 7, mode="idle", speed_scale=1.0)))
    raw["q"] = [0.0, "x"]
    with pytest.raises(MessageError, match=r"CobotState.q\[1\]"):
        decode(CobotState, json.dumps(raw).encode())
    raw["q"] = [0.0]
    raw["colour"] = "red"
    with pytest.raises(MessageError, match="CobotState.colour: Extra inputs"):
        decode(CobotState, json.dumps(raw).encode())


def test_keys_refuse_wildcards():
    assert key("sim", "cobot", "arm", "state") == "drapecell/sim/cobot/arm/state"
    with pytest.raises(MessageError):
        key("sim", "cobot", "a*", "state")


def test_protocol_doc_is_generated_from_the_module():
    assert (ROOT / "docs" / "protocol.md").read_text() == describe() + "\n"


@settings(max_examples=300, deadline=None, derandomize=True)
@given(
    st.one_of(
        st.binary(max_size=200),
        st.recursive(
            st.one_of(st.none(), st.booleans(), st.floats(allow_nan=True), st.integers(), st.text(max_size=5)),
            lambda children: st.one_of(st.lists(children, max_size=4), st.dictionaries(st.text(max_size=6), children, max_size=5)),
            max_leaves=20,
        ).map(lambda v: json.dumps(v).encode()),
    ),
    st.sampled_from(MESSAGE_TYPES),
)
def test_decoding_anything_raises_only_message_error(payload, kind):
    try:
        decode(kind, payload)
    except MessageError as exc:
        assert str(exc).startswith(kind.__name__)


@settings(max_examples=100, deadline=None, derandomize=True)
@given(
    st.floats(0, 1),
    st.booleans(),
    st.sampled_from(["clear", "reduced", "protective"]),
    st.one_of(st.none(), st.floats(0, 10)),
    st.integers(0, 2**40),
)
def test_safety_state_round_trips(scale, stop, zone, distance, seq):
    msg = SafetyState(seq=seq, speed_scale=scale, stop=stop, zone=zone, min_distance=distance, separation_required=0.5)
    assert decode(SafetyState, encode(msg)) == msg


@pytest.mark.parametrize(
    "payload",
    [
        b"[" * 100_000 + b"]" * 100_000,
        b'{"v":1,"id":' + b"[" * 100_000 + b"]" * 100_000 + b"}",
        b'{"a":' * 100_000 + b"1" + b"}" * 100_000,
    ],
    ids=["array", "inside-a-message", "objects"],
)
def test_deep_nesting_is_refused_with_a_reason(payload):
    with pytest.raises(MessageError, match="JointTrajectory: JSON nested too deeply to parse"):
        decode(JointTrajectory, payload)
