"""Teleoperation messages: every value validated, hostile text refused with a reason, never an exception."""

from __future__ import annotations

import json
import math
import random
from typing import Any

import numpy as np
import pytest

from ccmc.errors import InputError
from ccmc.limits import MAX_MESSAGE_NUMBER, MAX_WEIGHT
from ccmc.teleop import Message, Protocol, check_message, parse_message, read_message

PLRCM = Protocol(8, {"gaze": 6, "joints": 8})
BIG = "1" + "0" * 400  # a 401-digit integer
HUGE = "9" * 10**5  # a 10**5-digit integer

# each field of a message, as a template whose {} receives one JSON value, and the name errors give it
FIELDS = {
    "dx": ('{{"dx": [{}, 0, 0, 0, 0, 0]}}', "dx[0]"),
    "v": ('{{"v": [{}, 0, 0, 0, 0, 0]}}', "v[0]"),
    "t": ('{{"v": [0, 0, 0, 0, 0, 0], "t": {}}}', "t"),
    "q": ('{{"q": [{}, 0, 0, 0, 0, 0, 0, 0]}}', "q[0]"),
    "weights": ('{{"weights": {{"gaze": {}}}}}', "weights.gaze"),
    "weights-list": ('{{"weights": {{"gaze": [{}, 1, 1, 1, 1, 1]}}}}', "weights.gaze[0]"),
}

HOSTILE_VALUES = {
    BIG: "is a 401-digit integer",
    "-" + BIG: "is a 401-digit integer",
    "0." + "0" * 80 + "1": "is a number written with 83 characters",
    "1e400": "is not finite",
    "-1e400": "is not finite",
    "NaN": "is NaN",
    "Infinity": "is Infinity",
    "-Infinity": "is -Infinity",
    "1e308": "is out of range",
    "-1e308": "is out of range",
    "1e13": "is out of range",
    "true": "must be a number, got true",
    "false": "must be a number, got false",
    "null": "must be a number, got null",
    '"1"': "must be a number, got a string of 1 character",
    "[]": "must be a number, got a list of 0 items",
    "[[1]]": "must be a number, got a list of 1 item",
    "{}": "must be a number, got an object with 0 keys",
}


@pytest.mark.parametrize("field", FIELDS)
@pytest.mark.parametrize("value", HOSTILE_VALUES)
def test_every_field_refuses_every_hostile_number(field: str, value: str) -> None:
    template, name = FIELDS[field]
    parsed = read_message(template.format(value), PLRCM)
    assert parsed.message is None and not parsed.stop
    expected = HOSTILE_VALUES[value]
    if field.startswith("weights") and "out of range" in expected:
        expected = "is out of range; send finite numbers of magnitude at most 1e6"
    if field == "weights" and value in ("[]", "[[1]]"):  # a list is a per-DOF weight list there
        expected = "needs 6 weights (one a DOF)"
    if field == "weights" and value in ('"1"', "{}", "true", "false", "null"):
        expected = "must be H, M, L, a string of them"
    if field == "weights-list" and value == '"1"':
        expected = "must be H, M, L or a number"
    assert parsed.error is not None and f"{name} {expected}".strip() in parsed.error, parsed.error


@pytest.mark.parametrize("field", FIELDS)
def test_a_number_of_10_to_the_5_digits_is_a_refused_line(field: str) -> None:
    template, _ = FIELDS[field]
    text = template.format(HUGE)
    assert read_message(text, PLRCM).error == "the message is longer than 65536 characters"
    assert read_message(text.encode(), PLRCM).error == "the message is longer than 65536 bytes"
    # and one that fits in a line is refused by its length, before Python converts it
    short = template.format("9" * 60000)
    assert "is a 60000-digit integer" in str(read_message(short, PLRCM).error)


def test_values_at_the_limits_are_accepted() -> None:
    m = parse_message(
        json.dumps(
            {
                "v": [MAX_MESSAGE_NUMBER, -MAX_MESSAGE_NUMBER, 0, 1e-300, -0.0, 10**12],
                "t": -MAX_MESSAGE_NUMBER,
                "weights": {"gaze": [MAX_WEIGHT, 0, "H", "M", "L", 1], "joints": "L"},
                "q": [0.5] * 8,
            }
        ),
        8,
    )
    assert m.v is not None and m.v.dtype == float and m.v.shape == (6,)
    assert m.t == -1e12 and m.weights == {"gaze": [1e6, 0.0, "H", "M", "L", 1.0], "joints": "L"}
    assert read_message('{"weights": {"gaze": "HHHLLH"}}', PLRCM).message is not None


@pytest.mark.parametrize(
    ("text", "error"),
    [
        ('{"dx": [1, 0, 0, 0, 0, 0], "dx": [0, 0, 0, 0, 0, 0]}', "duplicate key 'dx'; send each key once"),
        ('{"weights": {"gaze": "H", "gaze": "L"}}', "weights: duplicate objective 'gaze'"),
        ('{"weights": {"nope": 1}}', "weights: objective 'nope' does not exist; objectives: gaze, joints"),
        ('{"weights": {"gaze": -1}}', "weights.gaze is negative"),
        ('{"weights": {"gaze": 1e7}}', "weights.gaze is out of range"),
        ('{"weights": {"gaze": "HHH"}}', "weights.gaze needs 6 letters (one a DOF), got 3"),
        ('{"weights": {"gaze": "HXH"}}', "weights.gaze must be H, M, L, a string of them"),
        ('{"weights": {"gaze": [1, 1, 1, 1, 1, "X"]}}', "weights.gaze[5] must be H, M, L or a number"),
        ('{"weights": {"gaze": [1, 1]}}', "weights.gaze needs 6 weights (one a DOF), got a list of 2 items"),
        ('{"weights": {"gaze": {"a": 1}}}', "weights.gaze must be H, M, L, a string of them (one a DOF"),
        ('{"q": [0, 0, 0, 0, 0, 0, 0, 0, 0]}', "q must be a list of 8 numbers"),
        ('{"dx": "100000"}', "dx must be a list of 6 numbers (mm, rad), got a string of 6 characters"),
        ('{"dx": {"0": 1}}', "dx must be a list of 6 numbers (mm, rad), got an object with 1 key"),
        ('{"stop": 1}', "stop must be true or false, got a number"),
        ('{"stop": null}', "stop must be true or false, got null"),
        ("{}", "the message has nothing to do"),
        ('"stop"', "a message is a JSON object such as"),
        ("null", "a message is a JSON object such as"),
        ("1e999", "a message is a JSON object such as"),
        ('{"dx": [1, 0, 0, 0, 0, 0]} {"dx": [1, 0, 0, 0, 0, 0]}', "not JSON (Extra data"),
        ('{"dx": [1, 0, 0, 0, 0, 0]}\x00', "not JSON (Extra data"),
        ('{"k\x00": 1}', "not JSON (Invalid control character"),
        ('{"\\ud800": 1}', "unknown key '\\ud800'"),
        ('{"' + "k" * 5000 + '": 1}', "unknown key '" + "k" * 37 + "...'; keys:"),
        ('{"\\u0073top": true, "x": 1}', "unknown key 'x'"),  # an escaped key is the same key
        ('{"dx": [' + "[" * 400 + "]" * 400 + "]}", "the message has 402 lists and objects (at most 300)"),
    ],
)
def test_malformed_messages_are_explained_without_echoing_values(text: str, error: str) -> None:
    parsed = read_message(text, PLRCM)
    assert parsed.message is None
    assert parsed.error is not None and error in parsed.error, parsed.error
    assert "100000" not in parsed.error  # values are described, never echoed


def test_non_utf8_and_binary_lines_are_refused() -> None:
    assert read_message(b'{"dx": [1, 0, 0, 0, 0, 0], "x": "\xff"}', PLRCM).error == (
        "the line is not UTF-8 text (byte 34 of 36)"
    )
    assert read_message(bytes(range(256)), PLRCM).error is not None
    assert read_message(b"\xef\xbb\xbf{}", PLRCM).error is not None  # a BOM is not JSON whitespace


@pytest.mark.parametrize(
    "text",
    [
        '{"stop": true}',
        '{"stop": true, "dx": [NaN, 0, 0, 0, 0, 0]}',
        '{"stop": true, "t": 1e308}',
        '{"stop": true, "t": -1e308}',
        '{"stop": true, "weights": {"nope": 1}}',
        '{"stop": true, "q": [1' + "0" * 400 + "]}",
        '{"stop": true, "junk": [[[[1]]]]}',
        '{"stop": true, "stop": false}',
        '{"stop": false, "stop": true}',
        '{"\\u0073top": true}',
    ],
)
def test_a_stop_is_read_whatever_else_is_in_the_message(text: str) -> None:
    parsed = read_message(text, PLRCM)
    assert parsed.stop
    assert read_message(text.encode(), PLRCM).stop
    if text != '{"stop": true}' and text != '{"\\u0073top": true}':
        assert parsed.message is None and parsed.error  # the rest of it is refused, and said so
    # the stop is honoured even in a line that is not UTF-8
    assert read_message(b'{"stop": true, "x": "\xff"}', PLRCM).stop


def test_python_values_are_checked_like_json() -> None:
    ok = check_message({"dx": np.array([1.0, 0, 0, 0, 0, 0])})
    assert ok.dx is not None and ok.dx.tolist() == [1, 0, 0, 0, 0, 0]
    assert check_message({"dx": (np.float64(1), np.int64(2), 0, 0, 0, 0)}).dx is not None
    for bad, error in [
        ({"dx": [10**400, 0, 0, 0, 0, 0]}, "dx[0] is out of range"),
        ({"dx": [float("nan"), 0, 0, 0, 0, 0]}, "dx[0] is not finite"),
        ({"dx": [1.0, float("nan"), 0, 0, 0, 0]}, "dx[1] is not finite"),
        ({"dx": [float("inf"), float("-inf"), 0, 0, 0, 0]}, "dx[0] is not finite"),
        ({"dx": [np.bool_(True), 0, 0, 0, 0, 0]}, "dx[0] must be a number, got true"),
        ({"dx": [1j, 0, 0, 0, 0, 0]}, "dx[0] must be a number, got a complex"),
        ({"dx": [None] * 6}, "dx[0] must be a number, got null"),
        ({1: 2}, "unknown key 'a number'"),
        ({"stop": np.bool_(True)}, "stop must be true or false"),
        ({"weights": {"gaze": float("nan")}}, "weights.gaze is not finite"),
        ({"weights": {3: "H"}}, "objective names are strings"),
        ("not a dict", "not JSON"),
        (42, "a message is a JSON object"),
    ]:
        parsed = read_message(bad, PLRCM)  # type: ignore[arg-type]
        assert parsed.message is None and error in str(parsed.error), (bad, parsed.error)
    with pytest.raises(InputError, match="dx must be a list of 6 numbers"):
        parse_message({"dx": [1, 2]})


class _Odd(dict[str, Any]):
    def get(self, *args: Any) -> Any:
        raise RuntimeError("odd")

    def keys(self) -> Any:
        raise RuntimeError("odd")


def test_an_odd_mapping_from_python_is_refused_not_raised() -> None:
    parsed = read_message(_Odd(dx=[1, 0, 0, 0, 0, 0]), PLRCM)
    assert parsed.message is None and parsed.error == "cannot read the message (RuntimeError)"


# -- a seeded sample of generated hostile messages ---------------------------------------------------

_ATOMS = [
    "0", "1", "-1", "0.5", "1e12", "1e13", "-1e308", "1e400", "NaN", "-Infinity", BIG, "true", "false",
    "null", '"H"', '"HHHLLH"', '"x"', "[]", "{}", '"\\u0000"', "1E-400", "-0", "123456789012345678901234567890",
]  # fmt: skip
_KEYS = ["dx", "v", "t", "q", "weights", "stop", "gaze", "joints", "x", "", "\\u0064x"]


def _value(rng: random.Random, depth: int = 0) -> str:
    r = rng.random()
    if depth > 3 or r < 0.5:
        return rng.choice(_ATOMS)
    if r < 0.8:
        return "[" + ", ".join(_value(rng, depth + 1) for _ in range(rng.choice([0, 1, 2, 5, 6, 6, 8, 9]))) + "]"
    keys = rng.sample(_KEYS, rng.randint(0, 3))
    return "{" + ", ".join(f'"{k}": {_value(rng, depth + 1)}' for k in keys) + "}"


def _message(rng: random.Random) -> str | bytes:
    keys = [rng.choice(_KEYS) for _ in range(rng.randint(1, 4))]
    text = "{" + ", ".join(f'"{k}": {_value(rng)}' for k in keys) + "}"
    r = rng.random()
    if r < 0.15:  # a mutation: cut, insert a byte, or binary
        data = bytearray(text.encode())
        i = rng.randrange(len(data) + 1)
        if rng.random() < 0.5:
            del data[i:]
        else:
            data[i:i] = bytes([rng.randrange(256)])
        return bytes(data)
    return text


def _check(message: Message) -> None:
    for name, n in (("dx", 6), ("v", 6), ("q", 8)):
        value = getattr(message, name)
        if value is not None:
            assert value.shape == (n,) and value.dtype == float
            assert np.all(np.abs(value) <= MAX_MESSAGE_NUMBER)
    assert message.t is None or (math.isfinite(message.t) and abs(message.t) <= MAX_MESSAGE_NUMBER)
    assert isinstance(message.stop, bool)
    for name, w in (message.weights or {}).items():
        assert name in ("gaze", "joints")
        items = [w] if not isinstance(w, list) else w
        for item in items:
            assert isinstance(item, str) or (type(item) is float and 0 <= item <= MAX_WEIGHT)


def test_a_seeded_sample_of_generated_messages_never_raises() -> None:
    rng = random.Random(20240611)
    valid = 0
    for _ in range(3000):
        raw = _message(rng)
        parsed = read_message(raw, PLRCM)
        assert (parsed.message is None) != (parsed.error is None)
        if parsed.message is not None:
            valid += 1
            _check(parsed.message)
    assert 0 < valid < 3000  # the sample reaches both outcomes
