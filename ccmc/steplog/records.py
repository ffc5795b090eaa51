"""The three records of a step log (header, step, closing record) and the checks that read them.

Every field is checked for its type, its length and its value before anything uses it; a
problem is a :class:`~ccmc.errors.SpecError` located at the log's ``file:line`` and naming
the field (``robot.files[1].sha256``, ``q``, ``weights.joints[3]``). A value from the log is
quoted in a message only as ASCII and shortened (:func:`~ccmc.steplog.jsonline.shown`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ccmc.errors import SpecError, SpecIssue
from ccmc.kinematics.transforms import Array
from ccmc.limits import MAX_JOINTS, MAX_LIST_ITEMS
from ccmc.result import MOVING, STATUSES
from ccmc.steplog.chain import GENESIS, HASHES
from ccmc.steplog.jsonline import shown

FORMAT = "ccmc-steplog"
FORMAT_VERSION = 2
"""2: lines hash-chained, a closing record. 1 (read with ``allow_unproven``): neither."""
READABLE_VERSIONS = (1, 2)

MAX_NAME_CHARS = 256
"""Longest joint, objective or backend name, or ccmc version, in a log."""
MAX_PATH_CHARS = 4096
MAX_MESSAGE_CHARS = 16384
"""Longest step message kept in a log (the writer shortens longer ones)."""
MAX_REPR_CHARS = 1024
"""Longest text kept for an input that is not numbers (the writer shortens longer ones)."""
MAX_ROBOT_FILES = 32
"""Most files in a robot's ``extend`` chain that a log lists."""
MAX_STEP = 2**53
COMMAND_SIZE = 6

_BACKEND = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")
_VERSION = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+!-]*")
_HEX64 = re.compile(r"[0-9a-f]{64}")
_NON_FINITE = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


@dataclass(frozen=True)
class Where:
    """A line of a log: makes the located errors about its fields."""

    file: str
    line: int

    def error(self, fld: str, message: str) -> SpecError:
        return SpecError([SpecIssue(self.file, self.line, 1, fld, message)])


@dataclass(frozen=True)
class LoggedFile:
    """One file a log names: its path as logged and its SHA-256 then."""

    path: str
    sha256: str


@dataclass(frozen=True)
class LoggedFiles:
    """The robot or task file of a run; ``files``: it and, for a robot, the files it extends."""

    path: str
    files: tuple[LoggedFile, ...]


@dataclass(frozen=True)
class LogHeader:
    """The first line of a log, checked."""

    format_version: int
    ccmc: str
    backend: str
    hash: str
    """How the lines are chained: ``sha256`` or ``hmac-sha256`` (format 1: ``""``, no chain)."""
    robot: LoggedFiles | None
    task: LoggedFiles | None
    deadline: float | None
    singular_tol: float | None
    nonlinear_check: bool
    diagnose_infeasible: bool
    objectives: tuple[str, ...]
    joints: tuple[str, ...]
    chain: str = ""
    """The header's own chain hash (format 2)."""
    data: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)
    """The header as read (JSON)."""


@dataclass(frozen=True)
class LoggedStep:
    """One step line of a log, decoded (``line``: its line number in the file)."""

    line: int
    step: int
    q: Array | str
    command: Array | str
    weights: dict[str, Array]
    status: str
    dq: Array
    fingerprint: str
    backend: str
    version: str
    message: str = ""
    chain: str = ""
    """The line's chain hash (format 2)."""
    envelopes: dict[str, dict[str, Any]] | None = None
    """The envelopes in effect (``Controller.envelope_state``), for tasks that have them."""


@dataclass(frozen=True)
class LogEnd:
    """The closing record: how many step lines the log holds."""

    line: int
    steps: int


# -- field checks -------------------------------------------------------------------------


def _only(
    where: Where, data: dict[str, Any], required: Sequence[str], optional: Sequence[str] = (), prefix: str = ""
) -> None:
    for key in data:
        if key not in required and key not in optional:
            raise where.error(prefix + key if _printable(key) else prefix.rstrip("."), f"unknown field {shown(key)}")
    for key in required:
        if key not in data:
            raise where.error(prefix + key, "missing")


def _printable(text: str) -> bool:
    return len(text) <= MAX_NAME_CHARS and text.isprintable() and text.isascii()


def _mapping(where: Where, value: Any, fld: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise where.error(fld, f"must be an object, got {_type(value)}")
    return value


def _type(value: Any) -> str:
    names = {dict: "an object", list: "an array", str: "a string", bool: "true/false", int: "a number"}
    if value is None:
        return "null"
    return names.get(type(value), "a number")


def text(where: Where, value: Any, fld: str, max_chars: int, pattern: re.Pattern[str] | None = None) -> str:
    if not isinstance(value, str):
        raise where.error(fld, f"must be a string, got {_type(value)}")
    if len(value) > max_chars:
        raise where.error(fld, f"a string of {len(value)} characters (at most {max_chars})")
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        raise where.error(fld, "holds a lone surrogate escape (\\ud800 to \\udfff): not text") from None
    if pattern is not None and not pattern.fullmatch(value):
        raise where.error(fld, f"{shown(value)} is not a valid value here")
    return value


def _name(where: Where, value: Any, fld: str) -> str:
    name = text(where, value, fld, MAX_NAME_CHARS)
    if not name or not name.isprintable():
        raise where.error(fld, f"{shown(name)} is not a name (empty or with control characters)")
    return name


def integer(where: Where, value: Any, fld: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise where.error(fld, f"must be a whole number, got {_type(value)}")
    if not lo <= value <= hi:
        raise where.error(fld, f"{value} is outside {lo}..{hi}")
    return value


def boolean(where: Where, value: Any, fld: str) -> bool:
    if not isinstance(value, bool):
        raise where.error(fld, f"must be true or false, got {_type(value)}")
    return value


def _number(where: Where, value: Any, fld: str, optional: bool = False) -> float | None:
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise where.error(fld, f"must be a number{' or null' if optional else ''}, got {_type(value)}")
    number = float(value)  # parse_line bounds ints to 16 digits and floats to finite values
    if not math.isfinite(number) or number < 0:
        raise where.error(fld, f"must be a finite number >= 0, got {value!r}")
    return number


def hex64(where: Where, value: Any, fld: str) -> str:
    if not isinstance(value, str) or not _HEX64.fullmatch(value):
        raise where.error(fld, "must be 64 lowercase hex digits (a SHA-256)")
    return value


def vector(
    where: Where, value: Any, fld: str, size: int | None, finite: bool, max_items: int = MAX_LIST_ITEMS
) -> Array:
    """A flat list of numbers (and, unless ``finite``, ``"nan"``, ``"inf"``, ``"-inf"``)."""
    if not isinstance(value, list):
        raise where.error(fld, f"must be an array of numbers, got {_type(value)}")
    if size is not None and len(value) != size:
        raise where.error(fld, f"must have {size} entries, got {len(value)}")
    if len(value) > max_items:
        raise where.error(fld, f"has {len(value)} entries (at most {max_items})")
    out = np.empty(len(value))
    for i, item in enumerate(value):
        if isinstance(item, float) or (isinstance(item, int) and not isinstance(item, bool)):
            out[i] = item
        elif not finite and isinstance(item, str) and item in _NON_FINITE:
            out[i] = _NON_FINITE[item]
        else:
            kind = "a finite number" if finite else 'a number or "nan", "inf", "-inf"'
            raise where.error(f"{fld}[{i}]", f"must be {kind}, got {_type(item)}")
    return out


def logged_input(where: Where, value: Any, fld: str, size: int, wrong_allowed: bool) -> Array | str:
    """``q`` or ``command``: ``size`` finite numbers; a refused input (status ``invalid-input``)
    may be any flat list of numbers, non-finite ones included, or ``{"repr": text}``."""
    if not wrong_allowed:
        return vector(where, value, fld, size, finite=True)
    if isinstance(value, dict):
        _only(where, value, ("repr",), prefix=f"{fld}.")
        return text(where, value["repr"], f"{fld}.repr", MAX_REPR_CHARS)
    return vector(where, value, fld, None, finite=False)


# -- the records --------------------------------------------------------------------------


def _files(where: Where, value: Any, kind: str) -> LoggedFiles | None:
    if value is None:
        return None
    entry = _mapping(where, value, kind)
    _only(where, entry, ("path", "files"), prefix=f"{kind}.")
    path = text(where, entry["path"], f"{kind}.path", MAX_PATH_CHARS)
    listed = entry["files"]
    most = MAX_ROBOT_FILES if kind == "robot" else 1
    if not isinstance(listed, list) or not 1 <= len(listed) <= most:
        got = f"{len(listed)} entries" if isinstance(listed, list) else _type(listed)
        raise where.error(f"{kind}.files", f"must be an array of 1 to {most} files, got {got}")
    files = []
    for i, item in enumerate(listed):
        fld = f"{kind}.files[{i}]"
        one = _mapping(where, item, fld)
        _only(where, one, ("path", "sha256"), prefix=f"{fld}.")
        file_path = text(where, one["path"], f"{fld}.path", MAX_PATH_CHARS)
        if not file_path or "\0" in file_path:
            raise where.error(f"{fld}.path", "must be a file name (not empty, no NUL character)")
        files.append(LoggedFile(file_path, hex64(where, one["sha256"], f"{fld}.sha256")))
    if files[0].path != path:
        raise where.error(f"{kind}.files[0].path", f"must be the {kind} file itself, {shown(path)}")
    return LoggedFiles(path, tuple(files))


def _names(where: Where, value: Any, fld: str, lo: int, hi: int) -> tuple[str, ...]:
    if not isinstance(value, list) or not lo <= len(value) <= hi:
        got = f"{len(value)} entries" if isinstance(value, list) else _type(value)
        raise where.error(fld, f"must be an array of {lo} to {hi} names, got {got}")
    names = tuple(_name(where, v, f"{fld}[{i}]") for i, v in enumerate(value))
    seen: set[str] = set()
    for name in names:
        if name in seen:
            raise where.error(fld, f"{shown(name)} appears twice")
        seen.add(name)
    return names


def read_header(where: Where, data: Any) -> LogHeader:
    """The header record (format 1 or 2) from its JSON; SpecError naming the field otherwise."""
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise where.error("", f"not a ccmc step log (the first line must be its {FORMAT} header)")
    version = data.get("format_version")
    if isinstance(version, bool) or version not in READABLE_VERSIONS:
        raise where.error("format_version", f"step log format {shown(str(version))}; this ccmc reads formats 1 and 2")
    common = ("format", "format_version", "ccmc", "backend", "robot", "task", "controller", "objectives", "joints")
    if version == 2:
        _only(where, data, (*common, "hash", "prev"))
        hash_name = text(where, data["hash"], "hash", 16)
        if hash_name not in HASHES:
            raise where.error("hash", f"{shown(hash_name)} is not a chain hash; hashes: {', '.join(HASHES)}")
        if hex64(where, data["prev"], "prev") != GENESIS:
            raise where.error("prev", "a header's prev must be 64 zeros (no line comes before it)")
    else:
        _only(where, data, common)
        hash_name = ""
    settings = _mapping(where, data["controller"], "controller")
    _only(where, settings, ("deadline", "singular_tol", "nonlinear_check", "diagnose_infeasible"), prefix="controller.")
    deadline = _number(where, settings["deadline"], "controller.deadline", optional=True)
    return LogHeader(
        format_version=version,
        ccmc=text(where, data["ccmc"], "ccmc", MAX_NAME_CHARS, _VERSION),
        backend=text(where, data["backend"], "backend", MAX_NAME_CHARS, _BACKEND),
        hash=hash_name,
        robot=_files(where, data["robot"], "robot"),
        task=_files(where, data["task"], "task"),
        deadline=deadline,
        singular_tol=_number(where, settings["singular_tol"], "controller.singular_tol", optional=True),
        nonlinear_check=boolean(where, settings["nonlinear_check"], "controller.nonlinear_check"),
        diagnose_infeasible=boolean(where, settings["diagnose_infeasible"], "controller.diagnose_infeasible"),
        objectives=_names(where, data["objectives"], "objectives", 0, MAX_LIST_ITEMS),
        joints=_names(where, data["joints"], "joints", 1, MAX_JOINTS),
        data=data,
    )


STEP_FIELDS = ("step", "q", "command", "weights", "status", "message", "dq", "fingerprint")


def read_step(where: Where, data: Any, header: LogHeader, chain: str = "") -> LoggedStep:
    """A step record from its JSON, checked against its header; SpecError naming the field otherwise."""
    rec = _mapping(where, data, "")
    if header.format_version == 2:
        _only(where, rec, (*STEP_FIELDS, "prev"), ("envelopes",))
        hex64(where, rec["prev"], "prev")
    else:
        _only(where, rec, STEP_FIELDS, ("backend", "ccmc"))
    n = len(header.joints)
    status = text(where, rec["status"], "status", MAX_NAME_CHARS)
    if status not in STATUSES:
        raise where.error("status", f"{shown(status)} is not a status; statuses: {', '.join(STATUSES)}")
    if status == "deadline" and header.deadline is None:
        raise where.error("status", "'deadline' in a log of a controller without a deadline")
    refused = status == "invalid-input"
    dq = vector(where, rec["dq"], "dq", n, finite=True)
    if status not in MOVING and dq.any():
        raise where.error("dq", f"a step with status '{status}' holds position: its dq must be zero")
    weights = _mapping(where, rec["weights"], "weights")
    if set(weights) != set(header.objectives):
        missing = [o for o in header.objectives if o not in weights]
        extra = [k for k in weights if k not in header.objectives]
        what = f"missing {shown(missing[0])}" if missing else f"{shown(extra[0])} is not an objective of the header"
        raise where.error("weights", f"must give the weights of each objective of the header: {what}")
    decoded = {}
    for name in header.objectives:
        w = vector(where, weights[name], f"weights.{name}", None, finite=True, max_items=max(COMMAND_SIZE, n))
        if not len(w) or (w < 0).any():
            raise where.error(f"weights.{name}", "must be 1 or more numbers >= 0")
        decoded[name] = w
    version = header.ccmc
    backend = header.backend
    if "backend" in rec:
        backend = text(where, rec["backend"], "backend", MAX_NAME_CHARS, _BACKEND)
    if "ccmc" in rec:
        version = text(where, rec["ccmc"], "ccmc", MAX_NAME_CHARS, _VERSION)
    return LoggedStep(
        line=where.line,
        step=integer(where, rec["step"], "step", 0, MAX_STEP),
        q=logged_input(where, rec["q"], "q", n, refused),
        command=logged_input(where, rec["command"], "command", COMMAND_SIZE, refused),
        weights=decoded,
        status=status,
        dq=dq,
        fingerprint=hex64(where, rec["fingerprint"], "fingerprint"),
        backend=backend,
        version=version,
        message=text(where, rec["message"], "message", MAX_MESSAGE_CHARS),
        chain=chain,
        envelopes=_envelope_state(where, rec["envelopes"]) if "envelopes" in rec else None,
    )


def _pose(where: Where, value: Any, fld: str) -> list[list[float]]:
    if not isinstance(value, list) or len(value) != 4:
        raise where.error(fld, f"must be a 4x4 pose (4 rows of 4 numbers), got {_type(value)}")
    return [vector(where, row, f"{fld}[{i}]", 4, finite=True).tolist() for i, row in enumerate(value)]


def _envelope_state(where: Where, value: Any) -> dict[str, dict[str, Any]]:
    """A step's ``envelopes`` record: scene poses and each envelope's margin, on/off and pose."""
    data = _mapping(where, value, "envelopes")
    _only(where, data, (), ("scene", "envelopes"), prefix="envelopes.")
    out: dict[str, dict[str, Any]] = {}
    if "scene" in data:
        scene = _mapping(where, data["scene"], "envelopes.scene")
        if len(scene) > MAX_LIST_ITEMS:
            raise where.error("envelopes.scene", f"more than {MAX_LIST_ITEMS} scene frames")
        out["scene"] = {name: _pose(where, pose, f"envelopes.scene.{name}") for name, pose in scene.items()}
    if "envelopes" in data:
        regions = _mapping(where, data["envelopes"], "envelopes.envelopes")
        if len(regions) > MAX_LIST_ITEMS:
            raise where.error("envelopes.envelopes", f"more than {MAX_LIST_ITEMS} envelopes")
        changes: dict[str, Any] = {}
        for name, change in regions.items():
            at = f"envelopes.envelopes.{name}"
            entry = _mapping(where, change, at)
            _only(where, entry, ("margin", "enabled", "pose"), prefix=at + ".")
            margin = _number(where, entry["margin"], at + ".margin")
            if margin is None or margin < 0:
                raise where.error(at + ".margin", "must be a number >= 0 (mm)")
            changes[name] = {"margin": margin, "enabled": boolean(where, entry["enabled"], at + ".enabled"),
                             "pose": _pose(where, entry["pose"], at + ".pose")}  # fmt: skip
        out["envelopes"] = changes
    return out


def is_end(data: Any) -> bool:
    return isinstance(data, dict) and "closed" in data


def read_end(where: Where, data: dict[str, Any]) -> LogEnd:
    _only(where, data, ("closed", "steps", "prev"))
    if data["closed"] is not True:
        raise where.error("closed", "must be true")
    hex64(where, data["prev"], "prev")
    return LogEnd(where.line, integer(where, data["steps"], "steps", 0, MAX_STEP))
