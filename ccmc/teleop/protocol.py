"""The teleoperation message: JSON text (or a dict) in, a validated :class:`Message` or the reason out.

Every value is checked before anything acts on it: numbers are real, finite, at most
``MAX_MESSAGE_NUMBER`` in magnitude and written with at most ``MAX_MESSAGE_NUMBER_CHARS`` characters
(so a 401-digit integer is refused before Python converts it); booleans are not numbers;
vectors have the right length; keys are known and appear once; weights name objectives of the
task and are H, M, L or numbers in [0, ``MAX_WEIGHT``]. Errors say what is wrong and what is
expected, without echoing the input's values (only a short, escaped key name).
"""

from __future__ import annotations

import json
import math
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from ccmc.errors import InputError, did_you_mean, unknown_name
from ccmc.kinematics.transforms import Array
from ccmc.limits import (
    MAX_JOINTS,
    MAX_MESSAGE_BRACKETS,
    MAX_MESSAGE_BYTES,
    MAX_MESSAGE_NUMBER,
    MAX_MESSAGE_NUMBER_CHARS,
    MAX_WEIGHT,
)
from ccmc.spec.task import IMPORTANCE

if TYPE_CHECKING:
    from ccmc.controller import Controller

MESSAGE_KEYS = ("dx", "v", "t", "weights", "q", "scene", "envelopes", "stop")
_KEYS = frozenset(MESSAGE_KEYS)
_ACTIONS = frozenset(("dx", "v", "weights", "q", "scene", "envelopes", "stop"))
_ENVELOPE_CHANGES = ("margin", "enabled", "pose")
EXAMPLE = '{"dx": [1, 0, 0, 0, 0, 0]}'

WeightValue = str | float | list[str | float]
"""One objective's weights as :meth:`Controller.set_weights` takes them (validated)."""


class Message(NamedTuple):
    """A validated operator message (every field optional; at least one action)."""

    dx: Array | None = None
    """a displacement of the command frame for one cycle (mm, rad)"""
    v: Array | None = None
    """a velocity of the command frame (mm/s, rad/s)"""
    t: float | None = None
    """the sender's time stamp (s)"""
    weights: Mapping[str, WeightValue] | None = None
    q: Array | None = None
    """the measured joints (mm, rad)"""
    stop: bool = False
    scene: Mapping[str, Array] | None = None
    """scene frame -> its new pose (4x4, base coordinates, mm)"""
    envelopes: Mapping[str, Mapping[str, Any]] | None = None
    """keep-in / keep-out constraint -> its changes (``margin`` mm, ``enabled``, ``pose`` 4x4)"""

    @property
    def motion(self) -> bool:
        """True for a motion command (``dx`` or ``v``)."""
        return self.dx is not None or self.v is not None

    @property
    def state(self) -> bool:
        """True when the message changes the loop's state (``q``, ``weights``, ``scene``, ``envelopes``)."""
        return self.q is not None or bool(self.weights) or bool(self.scene) or bool(self.envelopes)


@dataclass(frozen=True)
class Protocol:
    """What a message is checked against: the robot's joint count and the task's objectives.

    ``None`` leaves a check to later (a source reading before a loop has told it the robot):
    any joint count from 1 to ``MAX_JOINTS``, any objective name.
    """

    n_joints: int | None = None
    objectives: Mapping[str, int] | None = None
    """objective name -> number of weights (DOF)"""
    scene: frozenset[str] | None = None
    """the task's scene frames"""
    envelopes: frozenset[str] | None = None
    """the task's keep-in / keep-out constraints"""

    @classmethod
    def for_controller(cls, controller: Controller) -> Protocol:
        names = controller.objective_names
        return cls(
            controller.robot.n,
            {n: len(controller.compiled.objective(n).weights) for n in names},
            frozenset(controller.scene_names),
            frozenset(controller.envelope_names),
        )


class Parsed(NamedTuple):
    """The outcome of reading one message: a message, or an error; ``stop`` either way.

    A message that asks to stop (a top-level ``"stop": true``) has ``stop`` set even when
    something else in it is invalid: a stop is honoured whatever else is on the line.
    """

    message: Message | None
    error: str | None = None
    stop: bool = False


# -- JSON --------------------------------------------------------------------------------------------


class _Bad:
    """A JSON value that cannot be a message's number: NaN, Infinity, an over-long number."""

    __slots__ = ("what",)

    def __init__(self, what: str) -> None:
        self.what = what


class _Object(dict[str, Any]):
    """A JSON object that remembers its first duplicate key and whether it said ``"stop": true``."""

    duplicate: str | None = None
    stop_pair: bool = False


def _object(pairs: list[tuple[str, Any]]) -> _Object:
    obj = _Object()
    for key, value in pairs:
        if key in obj and obj.duplicate is None:
            obj.duplicate = key
        if key == "stop" and value is True:
            obj.stop_pair = True
        obj[key] = value
    return obj


def _int(text: str) -> int | _Bad:
    if len(text) > MAX_MESSAGE_NUMBER_CHARS:
        return _Bad(f"a {len(text.lstrip('-'))}-digit integer")
    return int(text)


def _float(text: str) -> float | _Bad:
    if len(text) > MAX_MESSAGE_NUMBER_CHARS:
        return _Bad(f"a number written with {len(text)} characters")
    return float(text)


def _constant(name: str) -> _Bad:
    return _Bad(name)  # NaN, Infinity, -Infinity


_local = threading.local()


def _decoder() -> json.JSONDecoder:
    """One decoder a thread (its scanner keeps a memo while it runs)."""
    decoder: json.JSONDecoder | None = getattr(_local, "decoder", None)
    if decoder is None:
        decoder = json.JSONDecoder(
            object_pairs_hook=_object, parse_int=_int, parse_float=_float, parse_constant=_constant
        )
        _local.decoder = decoder
    return decoder


def _clip(text: str, limit: int = 40) -> str:
    """A key name fit for a message: escaped (no control or non-ASCII characters) and short."""
    escaped = json.dumps(text)[1:-1]
    return escaped if len(escaped) <= limit else escaped[: limit - 3] + "..."


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _kind(value: Any) -> str:
    """What a value is, without echoing it."""
    if isinstance(value, _Bad):
        return value.what
    if value is None:
        return "null"
    if isinstance(value, bool | np.bool_):
        return "true" if value else "false"
    if isinstance(value, str):
        return f"a string of {_count(len(value), 'character')}"
    if isinstance(value, Mapping):
        return f"an object with {_count(len(value), 'key')}"
    if isinstance(value, list | tuple | np.ndarray):
        return f"a list of {_count(len(value), 'item')}"
    if isinstance(value, int | float | np.integer | np.floating):
        return "a number"
    return f"a {type(value).__name__}"


# -- values ------------------------------------------------------------------------------------------


def _sci(x: float) -> str:
    """1e12, not 1e+12."""
    return f"{x:.0e}".replace("e+0", "e").replace("e+", "e")


def _range(bound: float) -> str:
    return f"finite numbers of magnitude at most {_sci(bound)}"


def _number(value: Any, what: str, bound: float = MAX_MESSAGE_NUMBER) -> float:
    """A real, finite number within ``bound`` (bool is not a number), as a float."""
    if isinstance(value, _Bad):
        raise InputError(f"{what} is {value.what}; send {_range(bound)}")
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.integer | np.floating):
        raise InputError(f"{what} must be a number, got {_kind(value)}")
    if isinstance(value, int | np.integer):
        if abs(int(value)) > bound:  # exact for any int, no overflow
            raise InputError(f"{what} is out of range; send {_range(bound)}")
        return float(value)
    x = float(value)
    if not math.isfinite(x):
        raise InputError(f"{what} is not finite; send {_range(bound)}")
    if abs(x) > bound:
        raise InputError(f"{what} is out of range; send {_range(bound)}")
    return x


def _items(value: Any, what: str, n: int | None, unit: str) -> list[Any]:
    if isinstance(value, np.ndarray) and value.ndim == 1:
        value = value.tolist()
    if not isinstance(value, list | tuple):
        expected = f"{n} numbers" if n is not None else "numbers"
        raise InputError(f"{what} must be a list of {expected} ({unit}), got {_kind(value)}")
    if n is not None and len(value) != n:
        raise InputError(f"{what} must be a list of {n} numbers ({unit}), got {_kind(value)}")
    if not 1 <= len(value) <= MAX_JOINTS:
        raise InputError(f"{what} must be a list of 1 to {MAX_JOINTS} numbers ({unit}), got {_kind(value)}")
    return list(value)


_PLAIN = frozenset((int, float))


def _vector(value: Any, n: int | None, what: str, unit: str) -> Array:
    items = _items(value, what, n, unit)
    # the common case at flood rates: plain numbers (not bool) in range; a NaN makes the sum NaN
    if set(map(type, items)) <= _PLAIN:
        total = sum(items)
        if total == total and min(items) >= -MAX_MESSAGE_NUMBER and max(items) <= MAX_MESSAGE_NUMBER:
            return np.array(items, dtype=float)
    return np.array([_number(v, f"{what}[{i}]") for i, v in enumerate(items)], dtype=float)


_WEIGHTS_HELP = f"H, M, L, a string of them (one a DOF, e.g. 'HHHLLH'), or numbers in [0, {_sci(MAX_WEIGHT)}]"


def _weight(value: Any, what: str) -> float:
    w = _number(value, what, MAX_WEIGHT)
    if w < 0:
        raise InputError(f"{what} is negative; weights are {_WEIGHTS_HELP}")
    return w


def _weight_value(value: Any, k: int | None, what: str) -> WeightValue:
    """One objective's weights, checked (``k``: its DOF count, if known) and normalized."""
    if isinstance(value, str):
        if value in IMPORTANCE:
            return value
        if not 1 <= len(value) <= MAX_JOINTS or any(c not in IMPORTANCE for c in value):
            raise InputError(f"{what} must be {_WEIGHTS_HELP}, got {_kind(value)}")
        if k is not None and len(value) != k:
            raise InputError(f"{what} needs {k} letters (one a DOF), got {len(value)}")
        return value
    if isinstance(value, list | tuple | np.ndarray):
        items = list(value.tolist() if isinstance(value, np.ndarray) else value)
        if k is not None and len(items) != k:
            raise InputError(f"{what} needs {k} weights (one a DOF), got {_kind(value)}")
        if not 1 <= len(items) <= MAX_JOINTS:
            raise InputError(f"{what} must be {_WEIGHTS_HELP}, got {_kind(value)}")
        out: list[str | float] = []
        for i, item in enumerate(items):
            if isinstance(item, str) and item in IMPORTANCE:
                out.append(item)
            elif isinstance(item, str):
                raise InputError(f"{what}[{i}] must be H, M, L or a number, got {_kind(item)}")
            else:
                out.append(_weight(item, f"{what}[{i}]"))
        return out
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.integer | np.floating | _Bad):
        raise InputError(f"{what} must be {_WEIGHTS_HELP}, got {_kind(value)}")
    return _weight(value, what)


def _weights(value: Any, objectives: Mapping[str, int] | None) -> dict[str, WeightValue]:
    if not isinstance(value, Mapping):
        raise InputError(f'weights must map objective names to weights, e.g. {{"gaze": "HHHLLH"}}, got {_kind(value)}')
    duplicate = getattr(value, "duplicate", None)
    if duplicate is not None:
        raise InputError(f"weights: duplicate objective '{_clip(duplicate)}'; name each objective once")
    if objectives is None and len(value) > MAX_JOINTS:
        raise InputError(f"weights names {len(value)} objectives; a task has a few")
    out: dict[str, WeightValue] = {}
    for name, w in value.items():
        if not isinstance(name, str):
            raise InputError(f"weights: objective names are strings, got {_kind(name)}")
        k: int | None = None
        if objectives is not None:
            if name not in objectives:
                raise InputError("weights: " + unknown_name("objective", _clip(name), list(objectives)))
            k = objectives[name]
        out[name] = _weight_value(w, k, f"weights.{_clip(name)}")
    return out


def _pose(value: Any, what: str) -> Array:
    """A 4x4 matrix of numbers (its rigidity is the controller's check)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, list | tuple) or len(value) != 4:
        raise InputError(f"{what} must be a 4x4 pose (4 rows of 4 numbers, mm), got {_kind(value)}")
    rows = []
    for i, row in enumerate(value):
        if not isinstance(row, list | tuple) or len(row) != 4:
            raise InputError(f"{what}[{i}] must be a row of 4 numbers, got {_kind(row)}")
        rows.append([_number(x, f"{what}[{i}][{j}]") for j, x in enumerate(row)])
    return np.array(rows, dtype=float)


def _named(value: Any, key: str, noun: str, known: frozenset[str] | None, example: str) -> list[tuple[str, Any]]:
    if not isinstance(value, Mapping):
        raise InputError(f"{key} must map {noun} names to changes, e.g. {example}, got {_kind(value)}")
    duplicate = getattr(value, "duplicate", None)
    if duplicate is not None:
        raise InputError(f"{key}: duplicate {noun} '{_clip(duplicate)}'; name each once")
    if not value:
        raise InputError(f"{key} names no {noun}; e.g. {example}")
    if len(value) > MAX_JOINTS:
        raise InputError(f"{key} names {len(value)} {noun}s; a task has a few")
    out = []
    for name, change in value.items():
        if not isinstance(name, str):
            raise InputError(f"{key}: {noun} names are strings, got {_kind(name)}")
        if known is not None and name not in known:
            raise InputError(f"{key}: " + unknown_name(noun, _clip(name), sorted(known)))
        out.append((name, change))
    return out


_SCENE_EXAMPLE = '{"scene": {"patient": [[1,0,0,10],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}}'
_ENVELOPE_EXAMPLE = '{"envelopes": {"organ": {"margin": 3, "enabled": true}}}'


def _scene(value: Any, known: frozenset[str] | None) -> dict[str, Array]:
    pairs = _named(value, "scene", "scene frame", known, _SCENE_EXAMPLE)
    return {name: _pose(pose, f"scene.{_clip(name)}") for name, pose in pairs}


def _envelopes(value: Any, known: frozenset[str] | None) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for name, change in _named(value, "envelopes", "envelope", known, _ENVELOPE_EXAMPLE):
        what = f"envelopes.{_clip(name)}"
        if not isinstance(change, Mapping) or not change:
            raise InputError(f"{what} must be an object of margin, enabled and/or pose, got {_kind(change)}")
        duplicate = getattr(change, "duplicate", None)
        if duplicate is not None:
            raise InputError(f"{what}: duplicate key '{_clip(duplicate)}'; send each key once")
        checked: dict[str, Any] = {}
        for key, v in change.items():
            if key not in _ENVELOPE_CHANGES:
                shown = _clip(key) if isinstance(key, str) else _kind(key)
                hint = did_you_mean(key, _ENVELOPE_CHANGES) if isinstance(key, str) and len(key) <= 40 else ""
                raise InputError(f"{what}: unknown key '{shown}'{hint}; keys: {', '.join(_ENVELOPE_CHANGES)}")
            if key == "margin":
                m = _number(v, f"{what}.margin")
                if m < 0:
                    raise InputError(f"{what}.margin must be >= 0 mm")
                checked[key] = m
            elif key == "enabled":
                if not isinstance(v, bool):
                    raise InputError(f"{what}.enabled must be true or false, got {_kind(v)}")
                checked[key] = v
            else:
                checked[key] = _pose(v, f"{what}.pose")
        out[name] = checked
    return out


# -- messages ----------------------------------------------------------------------------------------


def check_message(data: Any, protocol: Protocol = Protocol()) -> Message:
    """A parsed JSON value (or a dict from Python) as a :class:`Message`; :class:`InputError` if it is not one."""
    if not isinstance(data, Mapping):
        raise InputError(f"a message is a JSON object such as {EXAMPLE}, got {_kind(data)}")
    duplicate = getattr(data, "duplicate", None)
    if duplicate is not None:
        raise InputError(f"duplicate key '{_clip(duplicate)}'; send each key once")
    keys = data.keys()
    if not keys <= _KEYS:
        for key in keys:
            if not isinstance(key, str) or key not in _KEYS:
                name = _clip(key) if isinstance(key, str) else _kind(key)
                hint = did_you_mean(key, MESSAGE_KEYS) if isinstance(key, str) and len(key) <= 40 else ""
                raise InputError(f"unknown key '{name}'{hint}; keys: {', '.join(MESSAGE_KEYS)}")
    if "dx" in data and "v" in data:
        raise InputError("send either dx (a displacement) or v (a velocity) in one message, not both")
    if not keys & _ACTIONS:
        raise InputError("the message has nothing to do; send dx, v, weights, q, scene, envelopes or stop")
    stop = data.get("stop", False)
    if not isinstance(stop, bool):
        raise InputError(f"stop must be true or false, got {_kind(stop)}")
    t = _number(data["t"], "t") if "t" in data else None
    return Message(
        dx=_vector(data["dx"], 6, "dx", "mm, rad") if "dx" in data else None,
        v=_vector(data["v"], 6, "v", "mm/s, rad/s") if "v" in data else None,
        t=t,
        weights=_weights(data["weights"], protocol.objectives) if "weights" in data else None,
        q=_vector(data["q"], protocol.n_joints, "q", "mm, rad, one a joint") if "q" in data else None,
        stop=stop,
        scene=_scene(data["scene"], protocol.scene) if "scene" in data else None,
        envelopes=_envelopes(data["envelopes"], protocol.envelopes) if "envelopes" in data else None,
    )


def recheck(message: Message, protocol: Protocol) -> Message:
    """Check a message read with a looser protocol against ``protocol`` (the robot's, once known)."""
    if message.q is not None and protocol.n_joints is not None and len(message.q) != protocol.n_joints:
        n = protocol.n_joints
        raise InputError(
            f"q must be a list of {n} numbers (mm, rad, one a joint), got a list of {len(message.q)} items"
        )
    if message.weights and protocol.objectives is not None:
        _weights(message.weights, protocol.objectives)
    if message.scene and protocol.scene is not None:
        _named(message.scene, "scene", "scene frame", protocol.scene, _SCENE_EXAMPLE)
    if message.envelopes and protocol.envelopes is not None:
        _named(message.envelopes, "envelopes", "envelope", protocol.envelopes, _ENVELOPE_EXAMPLE)
    return message


def _decode(raw: str | bytes) -> tuple[Any, str | None]:
    """JSON text -> (value, None), or (value or None, the reason it is not a message's text)."""
    problem: str | None = None
    if isinstance(raw, bytes):
        if len(raw) > MAX_MESSAGE_BYTES + 2:
            return None, f"the message is longer than {MAX_MESSAGE_BYTES} bytes"
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            # still read it, so that a stop in it is honoured; the message itself is refused
            problem = f"the line is not UTF-8 text (byte {exc.start + 1} of {len(raw)})"
            text = raw.decode("utf-8", "replace")
    else:
        if len(raw) > MAX_MESSAGE_BYTES:
            return None, f"the message is longer than {MAX_MESSAGE_BYTES} characters"
        text = raw
    brackets = text.count("[") + text.count("{")
    if brackets > MAX_MESSAGE_BRACKETS:  # deep or huge nesting is slow to refuse in the decoder: do not start
        return None, (
            f"the message has {brackets} lists and objects (at most {MAX_MESSAGE_BRACKETS}); a message is one "
            f"flat object such as {EXAMPLE}"
        )
    try:
        return _decoder().decode(text), problem
    except RecursionError:
        return None, "the JSON is nested too deeply; a message is one flat object such as " + EXAMPLE
    except ValueError as exc:
        return None, problem or f"not JSON ({exc}); send one object a line, e.g. {EXAMPLE}"
    except Exception as exc:
        return None, problem or f"cannot read the message ({type(exc).__name__}); send one object a line"


def read_message(raw: str | bytes | Mapping[str, Any], protocol: Protocol = Protocol()) -> Parsed:
    """Read one message (JSON text or a dict); never raises."""
    problem: str | None = None
    data: Any
    if isinstance(raw, str | bytes):
        data, problem = _decode(raw)
    else:
        data = raw
    try:
        stop = data.stop_pair if isinstance(data, _Object) else isinstance(data, Mapping) and data.get("stop") is True
    except Exception:
        stop = False
    if problem is not None:
        return Parsed(None, problem, stop)
    try:
        message = check_message(data, protocol)
    except InputError as exc:
        return Parsed(None, str(exc), stop)
    except Exception as exc:
        return Parsed(None, f"cannot read the message ({type(exc).__name__})", stop)
    return Parsed(message, None, message.stop)


def parse_message(raw: str | bytes | Mapping[str, Any], n_joints: int | None = None) -> Message:
    """Validate one message; :class:`InputError` saying what is wrong and what is expected."""
    parsed = read_message(raw, Protocol(n_joints))
    if parsed.message is None:
        raise InputError(parsed.error or "not a message")
    return parsed.message
