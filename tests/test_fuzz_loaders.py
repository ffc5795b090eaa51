"""Fuzzing the robot and task loaders: hostile or broken YAML gives a located SpecError, nothing else.

Every input goes through the public loaders (``ccmc.load_robot`` / ``ccmc.load_task`` on a
file) and, when it loads, a little further (FK at home for a robot, compiling for a task), so
a bug anywhere between the YAML reader and the compiled problem shows up. The only exception
allowed is :class:`ccmc.SpecError`, and each of its issues names the file and, when the
input is text with lines, a line and column >= 1. No tag may run code: the inputs that try
(``!!python/object/apply:os.system`` and friends) would create a sentinel file. No message may
show the content of a file that is not a ccmc file (the corpus plants a secret in such files).

The corpus is seeded and reproducible; a failure prints the input's generator, index and
text. The suite runs a sample (about 4 000 inputs, 20-30 s on one core):

- truncations and character / byte mutations of every shipped robot and task file,
- the parsed shipped files with random subtrees replaced by values of the wrong type,
- hand-written hostile documents (tags, huge numbers, deep nesting, alias bombs),
- hypothesis-generated YAML-like text,
- the hostile corpus (:func:`hostile_corpus`): huge numbers, booleans, pathological strings,
  deep nesting, special files (devices, FIFOs, directories, symlinks), files over the size
  limit, hostile ``extend`` chains, inputs at every size limit,

and ``benchmarks/fuzz_loaders.py`` runs 10^4 inputs of the same generators, timing each and
measuring the peak memory (docs/reliability.md, "Loader fuzzing").
"""

from __future__ import annotations

import os
import random
import re
import shutil
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shipped import ROOT, robot

import ccmc
from ccmc import SpecError
from ccmc.compiler import compile_task
from ccmc.robot_file import build_robot
from ccmc.spec.compose import HAS_LIBYAML
from ccmc.spec.loader import parse_source, validate
from ccmc.spec.robot import RobotSpec
from ccmc.spec.task import TaskSpec
from ccmc.task_file import Task

SHIPPED = sorted((ROOT / "robots").glob("*.yaml")) + sorted((ROOT / "tasks").glob("*.yaml"))
TEXT_MUTATIONS = 2400
WRONG_TYPES = 840
HYPOTHESIS_EXAMPLES = 200
HOSTILE_SAMPLE = 500
"""Inputs of the hostile corpus the suite runs (benchmarks/fuzz_loaders.py runs 10^4)."""
FILE_EVERY = 5
MUTATIONS_PER_FILE = -(-TEXT_MUTATIONS // len(SHIPPED))
WRONG_TYPES_PER_FILE = -(-WRONG_TYPES // len(SHIPPED))
SECRET = "SECRET-7f3a"
"""Planted in files that are not ccmc files: no message may ever show it."""
HANG = 10.0
"""Seconds after which an input counts as a hang in the suite (the benchmark holds them to 1 s)."""

_PLRCM = robot("plrcm")

# Characters that mean something to YAML, plus some that a reader must reject.
_YAML_CHARS = [*":-[]{}&*!|>'\"%@`#,?~\n\t .=+eE0123456789", "\x00", "\x07", "\ufeff", "\u2028", "é", "\\"]
_NASTY_VALUES = [
    "1e999",
    "1.0e+999",
    "-1.0e+999",
    "10" + "0" * 400,
    "-" + "9" * 500,
    ".nan",
    ".inf",
    "-.inf",
    "'nan'",
    "'inf'",
    "'-inf'",
    "'1e999'",
    "'1e999 mm'",
    "'pi/0'",
    "'1/0 deg'",
    "0x7fffffffffffffffffffffffff",
    "0b",
    "1_000",
    "1:30:00",
    "2001-12-14",
    "~",
    "null",
    "[]",
    "{}",
    "[[[[[[]]]]]]",
    "yes",
    "''",
    "'H'",
    "HLX",
    "*nowhere",
    "&anchor 1",
    "!!binary aGVsbG8=",
    "!!set {a, b}",
    "!!omap [a: 1]",
    "!!str 1",
    "!!int x",
    "!!float 1e999",
    "!local 1",
    "!<tag:yaml.org,2002:python/none> ''",
    "-1",
    "1e-320",
    "'-31 deg deg'",
    "'pi pi'",
    "{relative: -1}",
    "{relative: 1e308, of: all}",
]


class Sentinel:
    """A file path that code run by a YAML tag would create."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def payloads(self) -> list[str]:
        p = str(self.path)
        return [
            f"!!python/object/apply:os.system ['touch {p}']",
            f"!!python/object/apply:subprocess.call [[touch, {p}]]",
            f"!!python/object/new:os.system ['touch {p}']",
            f"!!python/object/apply:pathlib.Path.touch [!!python/object/apply:pathlib.Path ['{p}']]",
            "!!python/name:os.system",
            "!!python/module:os",
            "!!python/object:__main__.Anything {}",
            f'!!python/object/apply:builtins.exec [\'open("{p}", "w")\']',
            f'!!python/object/apply:builtins.eval [\'__import__("os").system("touch {p}")\']',
            "!!python/tuple [1, 2]",
            "!!python/bytes aGVsbG8=",
        ]


@pytest.fixture()
def sentinel(tmp_path: Path) -> Iterator[Sentinel]:
    s = Sentinel(tmp_path / "pwned")
    yield s
    assert not s.path.exists(), "a YAML tag executed code (the sentinel file was created)"


@pytest.fixture()
def workdir(tmp_path: Path) -> Path:
    """A copy of robots/ and tasks/ side by side, so ``extend: plrcm.yaml`` still resolves."""
    for sub in ("robots", "tasks"):
        shutil.copytree(ROOT / sub, tmp_path / sub)
    return tmp_path


class Checker:
    """Loads one input and checks the outcome; counts what it saw.

    Through a file and ``ccmc.load_robot`` / ``ccmc.load_task`` for bytes (they may not be
    UTF-8), robot files that ``extend`` another, and every FILE_EVERY-th input; the others go
    through the same steps in memory (``parse_source``, ``validate``, ``build_robot``), which
    is what the loaders do after reading the file, without a slow file write per input.
    """

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self.count = 0
        self.loaded = 0
        self.errors = 0

    def __call__(self, data: str | bytes, kind: str, label: str) -> None:
        self.count += 1
        path = self.directory / ("fuzz-robot.yaml" if kind == "robot" else "fuzz-task.yaml")
        raw = data.encode("utf-8", "surrogatepass") if isinstance(data, str) else data
        try:
            text: str | None = raw.decode("utf-8")
        except UnicodeDecodeError:
            text = None
        via_file = text is None or isinstance(data, bytes) or "extend" in text or self.count % FILE_EVERY == 0
        if via_file:
            path.write_bytes(raw)
        try:
            if kind == "robot":
                if via_file:
                    robot = ccmc.load_robot(path)
                else:
                    assert text is not None
                    source = parse_source(text, str(path))
                    robot = build_robot(validate(RobotSpec, source), source, path.stem)
                for frame in robot.frames:
                    robot.fk(robot.home, frame)
            else:
                if via_file:
                    task = ccmc.load_task(path)
                else:
                    assert text is not None
                    source = parse_source(text, str(path))
                    task = Task(validate(TaskSpec, source), source)
                compile_task(_PLRCM, task)
            self.loaded += 1
        except SpecError as exc:
            self.errors += 1
            _check_located(exc, text, label, raw)
        except Exception as exc:  # the finding this test exists for
            pytest.fail(f"{label}: {type(exc).__name__}: {exc}\ninput ({kind}): {_show(raw)}")


def _check_located(exc: SpecError, text: str | None, label: str, raw: bytes) -> None:
    assert exc.issues, f"{label}: SpecError without issues\ninput: {_show(raw)}"
    message = str(exc)
    assert message, f"{label}: SpecError with an empty message"
    assert SECRET not in message, f"{label}: the message shows a file that is not a ccmc file: {message[:300]}"
    for issue in exc.issues:
        where = f"{label}: issue {issue!s} of\ninput: {_show(raw)}"
        assert issue.file, where
        assert issue.message, where
        if text is not None and text.strip():
            # the input has lines: the error must point at one of them
            assert issue.line >= 1 and issue.column >= 1, where


def _show(raw: bytes) -> str:
    return repr(raw[:600]) + (f" ... ({len(raw)} bytes)" if len(raw) > 600 else "")


# -- mutations of text --------------------------------------------------------------------


def _truncate(text: str, rng: random.Random, sentinel: Sentinel) -> str:
    return text[: rng.randrange(len(text) + 1)]


def _delete_span(text: str, rng: random.Random, sentinel: Sentinel) -> str:
    i = rng.randrange(len(text) + 1)
    return text[:i] + text[i + rng.randint(1, 40) :]


def _insert_chars(text: str, rng: random.Random, sentinel: Sentinel) -> str:
    for _ in range(rng.randint(1, 4)):
        i = rng.randrange(len(text) + 1)
        text = text[:i] + "".join(rng.choices(_YAML_CHARS, k=rng.randint(1, 3))) + text[i:]
    return text


def _replace_chars(text: str, rng: random.Random, sentinel: Sentinel) -> str:
    chars = list(text)
    for _ in range(rng.randint(1, 6)):
        if chars:
            chars[rng.randrange(len(chars))] = rng.choice(_YAML_CHARS)
    return "".join(chars)


def _replace_value(text: str, rng: random.Random, sentinel: Sentinel) -> str:
    """Put a nasty value (or a code-running tag) where a value was, after a ': ' or '- '."""
    lines = text.splitlines()
    spots = [(i, ln.index(": ") + 2) for i, ln in enumerate(lines) if ": " in ln]
    spots += [(i, ln.index("- ") + 2) for i, ln in enumerate(lines) if ln.lstrip().startswith("- ")]
    if not spots:
        return text
    i, col = rng.choice(spots)
    value = rng.choice(_NASTY_VALUES + sentinel.payloads())
    end = lines[i].find(" #", col)
    rest = lines[i][end:] if end >= 0 and rng.random() < 0.5 else ""
    lines[i] = lines[i][:col] + value + rest
    return "\n".join(lines) + "\n"


def _shuffle_lines(text: str, rng: random.Random, sentinel: Sentinel) -> str:
    lines = text.splitlines()
    if len(lines) < 2:
        return text
    i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
    op = rng.randrange(3)
    if op == 0:
        lines[i], lines[j] = lines[j], lines[i]
    elif op == 1:
        lines.insert(j, lines[i])
    else:
        lines[i] = " " * rng.randint(0, 8) + lines[i].lstrip()
    return "\n".join(lines) + "\n"


def _alias_bomb(text: str, rng: random.Random, sentinel: Sentinel) -> str:
    """Prepend an exponentially expanding alias chain and use it somewhere in the file."""
    fan, depth = rng.randint(2, 5), rng.randint(2, 5)  # small: the large ones are in _hostile
    bomb = ["x0: &a0 [1, 2]"] + [f"x{k}: &a{k} [{', '.join([f'*a{k - 1}'] * fan)}]" for k in range(1, depth)]
    lines = text.splitlines()
    spots = [i for i, ln in enumerate(lines) if ln and ln[0].isalpha() and ln.rstrip().endswith(":")]
    if spots:  # a top-level key whose value is a block: give it the bomb instead
        i = rng.choice(spots)
        lines[i] = f"{lines[i].rstrip()} *a{depth - 1}"
        lines.insert(i + 1, "_:")
    return "\n".join(bomb + lines) + "\n"


_TEXT_MUTATIONS: list[Callable[[str, random.Random, Sentinel], str]] = [
    _truncate,
    _delete_span,
    _insert_chars,
    _replace_chars,
    _replace_value,
    _shuffle_lines,
    _alias_bomb,
]


def _mutate_bytes(raw: bytes, rng: random.Random) -> bytes:
    out = bytearray(raw)
    for _ in range(rng.randint(1, 4)):
        i = rng.randrange(len(out))
        out[i] = rng.randrange(256) if rng.random() < 0.5 else out[i] ^ (1 << rng.randrange(8))
    return bytes(out)


def _strip_comments(text: str) -> str:
    """``text`` without comment lines and trailing comments (outside quotes)."""
    out = []
    for line in text.splitlines():
        cut = len(line)
        for k, ch in enumerate(line):
            if (
                ch == "#"
                and (k == 0 or line[k - 1] in " \t")
                and line[:k].count('"') % 2 == 0
                and line[:k].count("'") % 2 == 0
            ):
                cut = k
                break
        kept = line[:cut].rstrip()
        if kept:
            out.append(kept)
    return "\n".join(out) + "\n"


def _kind(path: Path) -> str:
    return "robot" if path.parent.name == "robots" else "task"


@pytest.mark.slow
@pytest.mark.parametrize("shipped", SHIPPED, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_mutated_shipped_files(shipped: Path, workdir: Path, sentinel: Sentinel) -> None:
    """Truncations and character/byte mutations of a shipped file: loaded, or a located SpecError."""
    full = shipped.read_text(encoding="utf-8")
    # most mutations start from the file without comments: the same data, half the text to scan
    bare = _strip_comments(full)
    assert yaml.safe_load(bare) == yaml.safe_load(full)
    check = Checker(workdir / shipped.parent.name)
    rng = random.Random(f"mutate {shipped.name}")
    for i in range(MUTATIONS_PER_FILE):
        text = full if i % 4 == 0 else bare
        if i % 8 == 7:
            check(_mutate_bytes(text.encode("utf-8"), rng), _kind(shipped), f"{shipped.name} bytes #{i}")
            continue
        mutate = _TEXT_MUTATIONS[i % len(_TEXT_MUTATIONS)]
        check(mutate(text, rng, sentinel), _kind(shipped), f"{shipped.name} {mutate.__name__} #{i}")
    assert check.count == MUTATIONS_PER_FILE
    # the mutations must not all fail the same trivial way: some still load, most are errors
    assert check.errors > MUTATIONS_PER_FILE // 2, f"only {check.errors} of {check.count} mutations were errors"


# -- wrong types in the parsed data --------------------------------------------------------


def _wrong_value(rng: random.Random, sentinel: Sentinel) -> Any:
    choices: list[Any] = [
        None,
        True,
        0,
        -1,
        10**400,
        1e308,
        -1e308,
        float("inf"),
        float("nan"),
        "",
        "x",
        "1e999",
        "nan",
        "-inf",
        "H" * 1000,
        [],
        {},
        [1, [2, [3]]],
        {"a": {"b": {"c": 1}}},
        {"kind": "interval"},
        {"tx": "d1", "ty": "d2"},
        [[1.0] * 6] * 3,
        list(range(100)),
        "joints",
        "base",
        "end",
        "all",
    ]
    return rng.choice(choices)


def _paths(data: Any, prefix: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    yield prefix
    if isinstance(data, dict):
        for k, v in data.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            yield from _paths(v, (*prefix, i))


def _replaced(data: Any, path: tuple[Any, ...], value: Any) -> Any:
    if not path:
        return value
    head, rest = path[0], path[1:]
    if isinstance(data, dict):
        return {k: (_replaced(v, rest, value) if k == head else v) for k, v in data.items()}
    return [(_replaced(v, rest, value) if i == head else v) for i, v in enumerate(data)]


_Dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)  # libyaml when there: the test's own cost


def _dump(data: Any) -> str:
    # YAML 1.1 writes inf / nan as .inf / .nan and huge ints as digits: the loader must reject them
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, width=10_000)


@pytest.mark.slow
@pytest.mark.parametrize("shipped", SHIPPED, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_wrong_types(shipped: Path, workdir: Path, sentinel: Sentinel) -> None:
    """The parsed shipped file with random subtrees (or keys) replaced by the wrong kind of value."""
    data = yaml.safe_load(shipped.read_text(encoding="utf-8"))
    check = Checker(workdir / shipped.parent.name)
    rng = random.Random(f"types {shipped.name}")
    for i in range(WRONG_TYPES_PER_FILE):
        mutated = data
        for _ in range(rng.randint(1, 3)):
            paths = [p for p in _paths(mutated) if p]
            mutated = _replaced(mutated, rng.choice(paths), _wrong_value(rng, sentinel))
        if i % 10 == 9:  # an unknown or misspelled key somewhere in a mapping
            mutated = dict(mutated)
            mutated[rng.choice(["joint", "frame", "constraint", "objective", "Chain", "kind", "__class__"])] = 1
        check(_dump(mutated), _kind(shipped), f"{shipped.name} wrong types #{i}")
    assert check.count == WRONG_TYPES_PER_FILE
    assert check.errors > 0


# -- hostile documents ---------------------------------------------------------------------


def _laughs(fan: int, depth: int) -> str:
    lines = ["lol0: &l0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    lines += [f"lol{k}: &l{k} [{', '.join([f'*l{k - 1}'] * fan)}]" for k in range(1, depth)]
    return "\n".join(lines) + "\n"


def _heavy() -> Iterator[tuple[str, str]]:
    """(label, text) of documents that are expensive to reject: deep, huge, expanding."""
    for depth in (65, 100, 300):
        yield f"closed flow list depth {depth}", "a: " + "[" * depth + "]" * depth + "\n"
        yield f"flow map depth {depth}", "a: " + "{b: " * depth + "1" + "}" * depth + "\n"
    for depth in (65, 1000, 10_000):
        yield f"flow list depth {depth}", "[" * depth
    for depth in (65, 300, 2000):
        yield f"block map depth {depth}", "".join("  " * k + "a:\n" for k in range(depth)) + "  " * depth + "1\n"
        yield f"block list depth {depth}", "".join("  " * k + "-\n" for k in range(depth)) + "  " * depth + "1\n"
    yield "billion laughs", _laughs(9, 9)
    yield "billion laughs wide", _laughs(100, 4)
    yield "huge string", "name: " + "x" * 200_000 + "\n"
    yield "many keys", "constants:\n" + "".join(f"  c{k}: {k}\n" for k in range(3000))
    yield "long list", "chain: [" + ", ".join(["{tx: 1}"] * 2000) + "]\n"


def _hostile(sentinel: Sentinel) -> Iterator[tuple[str, str]]:
    """(label, text) of small documents written to break YAML loaders."""
    for payload in sentinel.payloads():
        yield f"tag at top {payload}", payload + "\n"
        yield f"tag as value {payload}", f"name: {payload}\n"
        yield f"tag in list {payload}", f"chain:\n  - tx: {payload}\n"
        yield f"tag as key {payload}", f"? {payload}\n: 1\n"
    yield "self alias", "a: &a [*a]\n"
    yield "self alias map", "a: &a {b: *a}\n"
    yield "alias before anchor", "a: *b\nb: &b 1\n"
    yield "merge key", "a: &x {b: 1}\nc: {<<: *x}\n"
    yield "huge float", "joints: {d1: {lower: 1e999, upper: 1.0e+999}}\n"
    yield "huge int", f"joints: {{d1: {{lower: {10**400}, upper: 1}}}}\n"
    yield "nul", "name: \x00\n"
    yield "bell", "name: \x07\n"
    yield "lone surrogate escape", 'name: "\\ud800"\n'
    yield "bom", "\ufeffname: x\n"
    yield "yaml 1.3", "%YAML 1.3\n---\nname: x\n"
    yield "tag directive", "%TAG !e! tag:example.com,2000:\n---\nname: !e!thing x\n"
    yield "two documents", "name: a\n---\nname: b\n"
    yield "empty", ""
    yield "only comment", "# nothing\n"
    yield "only ---", "---\n"
    yield "list at top", "- a\n- b\n"
    yield "scalar at top", "42\n"
    yield "complex key", "? [a, b]\n: 1\n"
    yield "flow complex key", "{[a]: 1}\n"
    yield "null key", "~: 1\n"
    yield "bool key", "true: 1\n"
    yield "duplicate key", "name: a\nname: b\n"
    yield "empty float", "name: !!float ''\n"
    yield "empty int", "name: !!int\n"
    yield "empty bool", "name: !!bool ''\n"
    yield "not a bool", "redundant: !!bool maybe\n"
    yield "tab indent", "joints:\n\td1: {lower: 0, upper: 1}\n"
    yield "extend nul", 'extend: "a\\0b"\n'
    yield "extend long", 'extend: "' + "a" * 5000 + '"\n'
    yield "extend deep", 'extend: "' + "a/" * 3000 + 'b"\n'
    yield "extend surrogate", 'extend: "\\ud800.yaml"\n'
    yield "extend directory", "extend: .\n"
    yield "extend self", "extend: fuzz-robot.yaml\n"
    yield "extend device", "extend: /dev/null\n"
    yield "extend list", "extend: [plrcm.yaml]\n"
    yield (
        "nan in list[float]",
        "command: gaze\nobjectives: [{frame: gaze, weights: 1}]\nprotocol: {command: ['nan', 0, 0, 0, 0, 0]}\n",
    )
    yield (
        "inf in H",
        (
            "command: gaze\nobjectives: [{frame: gaze, weights: 1}]\n"
            "constraints: [{kind: linear, frame: gaze, dofs: [x], H: [['-inf']], h: [0]}]\n"
        ),
    )
    yield "inf weight", "command: gaze\nobjectives: [{frame: gaze, weights: 'inf'}]\n"
    yield "nan scale", "command: gaze\nobjectives: [{frame: gaze, weights: 1, scale: 'nan'}]\n"
    yield (
        "inf relative",
        (
            "command: gaze\nobjectives: [{frame: gaze, weights: 1}]\n"
            "constraints: [{kind: norm, frame: gaze, dofs: [x, y], bound: {relative: 'inf'}}]\n"
        ),
    )


@pytest.mark.parametrize("kind", ["robot", "task"])
def test_hostile_documents(kind: str, workdir: Path, sentinel: Sentinel) -> None:
    """Code-running tags, huge numbers, deep nesting, alias bombs: each a located SpecError."""
    check = Checker(workdir / "robots")
    # the expensive ones fail in the YAML reader, whatever the kind: run them once
    cases = list(_hostile(sentinel)) + (list(_heavy()) if kind == "robot" else [])
    for label, text in cases:
        check(text, kind, label)
    assert check.count == len(cases)
    assert check.errors == len(cases), f"{check.loaded} hostile documents loaded"


# -- regressions found by this file --------------------------------------------------------


def _load_error(tmp_path: Path, text: str, kind: str = "robot") -> SpecError:
    path = tmp_path / f"{kind}.yaml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    with pytest.raises(SpecError) as info:
        (ccmc.load_robot if kind == "robot" else ccmc.load_task)(path)
    return info.value


@pytest.mark.parametrize(
    "text",
    ['extend: "a\\0b"\n', 'extend: "' + "a" * 5000 + '"\n', 'extend: "\\ud800.yaml"\n'],
    ids=["nul", "too-long", "surrogate"],
)
def test_extend_with_an_unusable_file_name(tmp_path: Path, text: str) -> None:
    """Regression: these raised ValueError / OSError / UnicodeEncodeError from pathlib."""
    (issue,) = _load_error(tmp_path, text).issues
    if "ud800" in text and HAS_LIBYAML:  # libyaml refuses the escape of a lone surrogate itself
        assert (issue.line, issue.column) == (1, 12)
        assert "invalid Unicode character" in issue.message
        return
    assert (issue.line, issue.column, issue.field) == (1, 1, "extend")
    assert "file name" in issue.message


@pytest.mark.parametrize(
    ("field", "text"),
    [
        ("protocol.command[0]", "protocol: {command: ['nan', 0, 0, 0, 0, 0]}"),
        ("constraints[0].H[0][0]", "constraints: [{kind: linear, frame: gaze, dofs: [x], H: [['-inf']], h: [0]}]"),
        (
            "constraints[0].bound.relative",
            "constraints: [{kind: norm, frame: gaze, dofs: [x, y], bound: {relative: 'inf'}}]",
        ),
    ],
)
def test_non_finite_numbers_written_as_strings(tmp_path: Path, field: str, text: str) -> None:
    """Regression: pydantic read 'nan' / 'inf' strings as floats, so NaN reached the problem data."""
    error = _load_error(tmp_path, f"command: gaze\nobjectives: [{{frame: gaze, weights: 1}}]\n{text}\n", "task")
    assert field in [i.field for i in error.issues]
    assert all(i.line >= 1 for i in error.issues)


def test_deep_nesting_is_located(tmp_path: Path) -> None:
    """Regression: nesting too deep for the YAML composer gave line 0; now the first level too deep."""
    (issue,) = _load_error(tmp_path, "name: x\nchain: " + "[" * 1000 + "\n").issues
    assert (issue.line, issue.column) == (2, 8 + 64)
    assert "deeper than" in issue.message


@pytest.mark.parametrize("value", ["!!float ''", "!!int", "!!bool ''", "!!bool maybe"])
def test_empty_or_unknown_typed_scalars(tmp_path: Path, value: str) -> None:
    """Regression: PyYAML's constructors raised IndexError / KeyError for these."""
    (issue,) = _load_error(tmp_path, f"name: x\nredundant: {value}\n").issues
    assert (issue.line, issue.field) == (2, "redundant")
    assert "cannot read this value as" in issue.message


def test_unacceptable_character_is_located(tmp_path: Path) -> None:
    """Regression: a NUL or control character in the text gave line 0."""
    (issue,) = _load_error(tmp_path, "name: x\ndescription: a\x07b\n").issues
    assert (issue.line, issue.column) == (2, 15)


# -- hypothesis: YAML-like text ------------------------------------------------------------

_FRAGMENT_LIST = [
    "name",
    "joints",
    "chain",
    "frames",
    "lock",
    "constants",
    "extend",
    "command",
    "objectives",
    "constraints",
    "protocol",
    "kind",
    "interval",
    "norm",
    "polygon",
    "linear",
    "joint-limits",
    "frame",
    "weights",
    "bound",
    "dofs",
    "target",
    "tx",
    "rz",
    "d1",
    "lower",
    "upper",
    "after",
    "end",
    "base",
    "gaze",
    ": ",
    "- ",
    "\n",
    "\n  ",
    "\n    ",
    "[",
    "]",
    "{",
    "}",
    ", ",
    "&a ",
    "*a",
    "!!python/object/apply:os.system ['true']",
    "!!float ",
    "1e999",
    "-31 deg",
    "pi/2",
    "1",
    "0.5",
    "'",
    '"',
    "#",
    "|",
    ">",
    "?",
    "~",
    "H",
    "L",
]
_fragments = st.sampled_from(_FRAGMENT_LIST)


@settings(max_examples=HYPOTHESIS_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(parts=st.lists(_fragments, max_size=40), kind=st.sampled_from(["robot", "task"]))
def test_yaml_like_text(parts: list[str], kind: str, workdir: Path, sentinel: Sentinel) -> None:
    Checker(workdir / "robots")("".join(parts), kind, "hypothesis")


def test_loaded_mutants_are_finite(workdir: Path) -> None:
    """A mutated robot that loads has finite limits and home (no inf/nan slipped through)."""
    rng = random.Random("finite")
    text = (ROOT / "robots" / "plrcm.yaml").read_text(encoding="utf-8")
    loaded = 0
    for _ in range(100):
        path = workdir / "robots" / "finite.yaml"
        path.write_text(_replace_value(text, rng, Sentinel(workdir / "never")), encoding="utf-8")
        try:
            robot = ccmc.load_robot(path)
        except SpecError:
            continue
        loaded += 1
        assert np.all(np.isfinite(robot.lower)) and np.all(np.isfinite(robot.upper))
        assert np.all(np.isfinite(robot.home))
    assert loaded > 0


# -- the hostile corpus: files of every hostile class, through the loaders and validate ------------


@dataclass
class Case:
    """One hostile input: a file to load as ``kind`` (written by its generator)."""

    label: str
    kind: str
    path: Path


class Corpus:
    """The setting of the hostile corpus under ``directory``: shipped files, secrets, special files.

    ``robots/`` and ``tasks/`` are copies of the shipped ones (so that ``extend: plrcm.yaml``
    resolves); ``outside/secret.yaml`` is outside ``robots/``; ``robots/notes.yaml`` and
    ``robots/notes.txt`` are files of another kind inside it; all three hold :data:`SECRET`.
    ``robots/`` also has a FIFO, symlinks (to /dev/zero, out of the folder, dangling, a loop),
    a folder, and ``extend`` chains of 16, 17, 40 and 1 500 files.
    """

    CHAINS = (16, 17, 40, 1500)

    def __init__(self, directory: Path, sentinel: Sentinel) -> None:
        self.directory = directory
        self.sentinel = sentinel
        self.robots = directory / "robots"
        self.tasks = directory / "tasks"
        for sub in ("robots", "tasks"):
            if not (directory / sub).exists():
                shutil.copytree(ROOT / sub, directory / sub)
        self.shipped = {p.name: p.read_text(encoding="utf-8") for p in SHIPPED}
        outside = directory / "outside"
        outside.mkdir(exist_ok=True)
        (outside / "secret.yaml").write_text(f"{SECRET}: 1\nchain: [{SECRET}]\n")
        (self.robots / "notes.yaml").write_text(f"password: {SECRET}\n{SECRET}: [1, 2]\n")
        (self.robots / "notes.txt").write_bytes(f"{SECRET}\tis here\n\x00\xff{SECRET}\n".encode("latin-1"))
        (self.robots / "folder").mkdir(exist_ok=True)
        self.special: list[Path] = [
            Path(p) for p in ("/dev/zero", "/dev/null", "/dev/full", "/dev/urandom") if Path(p).exists()
        ]
        self.special += [self.robots / "folder", Path("/proc/self/status")]
        links = {"zero.yaml": "/dev/zero", "dangling.yaml": "nowhere.yaml", "loop.yaml": "loop.yaml"}
        for name, target in links.items():
            link = self.robots / name
            if not link.is_symlink():
                link.symlink_to(target)
            self.special.append(link)
        # a link out of the folder to a file that looks like a robot file: only ever extended
        if not (self.robots / "out.yaml").is_symlink():
            (self.robots / "out.yaml").symlink_to("../outside/secret.yaml")
        if hasattr(os, "mkfifo"):
            fifo = self.robots / "fifo.yaml"
            if not fifo.exists():
                os.mkfifo(fifo)
            self.special.append(fifo)
        for n in self.CHAINS:
            folder = self.robots / f"chain{n}"
            if not folder.exists():
                folder.mkdir()
                for i in range(n):
                    text = (
                        f"extend: r{i + 1}.yaml\nconstants: {{c{i}: {i}}}\n" if i < n - 1 else "extend: ../plrcm.yaml\n"
                    )
                    (folder / f"r{i}.yaml").write_text(text)
        self.count = 0

    def write(self, kind: str, data: str | bytes, label: str) -> Case:
        """A case of ``data`` written to a fresh file beside the shipped ones of ``kind``."""
        self.count += 1
        folder = self.robots if kind == "robot" else self.tasks
        path = folder / f"case-{self.count % 7}.yaml"
        raw = data.encode("utf-8", "surrogatepass") if isinstance(data, str) else data
        path.write_bytes(raw)
        return Case(label, kind, path)


def _shipped_case(corpus: Corpus, rng: random.Random) -> tuple[str, str]:
    """(kind, text) of a random shipped file."""
    name = rng.choice(sorted(corpus.shipped))
    kind = "robot" if (ROOT / "robots" / name).exists() else "task"
    return kind, corpus.shipped[name]


def _value_spots(text: str) -> list[tuple[int, int, int]]:
    """(line, start, end) of every plain value after ': ' or '- ' (up to a comma, bracket or comment)."""
    spots = []
    for i, line in enumerate(text.splitlines()):
        for sep in (": ", "- "):
            start = line.find(sep)
            while start >= 0:
                start += 2
                end = start
                while end < len(line) and line[end] not in ",]}#":
                    end += 1
                if end > start and line[start:end].strip():
                    spots.append((i, start, end))
                start = line.find(sep, start)
    return spots


def _with_value(text: str, rng: random.Random, value: str, numeric_only: bool = False) -> str:
    lines = text.splitlines()
    spots = _value_spots(text)
    if numeric_only:
        spots = [s for s in spots if lines[s[0]][s[1] : s[2]].strip()[:1] in set("-+.0123456789p")] or spots
    if not spots:
        return text
    i, start, end = rng.choice(spots)
    lines[i] = lines[i][:start] + value + lines[i][end:]
    return "\n".join(lines) + "\n"


_HUGE = [
    "1e300",
    "-1e300",
    "1.5e300",
    "1e301",
    "1e308",
    "-1.7976931348623157e308",
    "1e999",
    "1e-400",
    "10" + "0" * 299,
    "1" + "0" * 400,
    "9" * 4301,
    "1:" + "59:" * 200 + "1",
    "0x" + "f" * 300,
    "'1e300 mm'",
    "'1e308 deg'",
    "'1e300/1e-300'",
    "'2*pi'",
    "'1e299 * pi'",
    "'pi/1e-310'",
    "'1e300 deg'",
    "{relative: 1e300}",
    "{relative: 1e301}",
    "[1e300, -1e300, 1e300, 0, 0, 0]",
]
_BOOLEANS = [
    "yes",
    "no",
    "on",
    "off",
    "true",
    "false",
    "y",
    "n",
    "Yes",
    "OFF",
    "True",
    "[yes, off, on]",
    "{relative: on}",
]


def _huge_number(corpus: Corpus, rng: random.Random) -> Case:
    kind, text = _shipped_case(corpus, rng)
    value = rng.choice(_HUGE)
    return corpus.write(kind, _with_value(text, rng, value, numeric_only=True), f"huge number {value[:20]}")


def _boolean(corpus: Corpus, rng: random.Random) -> Case:
    kind, text = _shipped_case(corpus, rng)
    value = rng.choice(_BOOLEANS)
    return corpus.write(kind, _with_value(text, rng, value, numeric_only=True), f"boolean {value}")


def pathological_strings(n: int) -> list[str]:
    """Strings that make backtracking readers slow: long runs of one character, then a bad one."""
    runs = [" ", "1", "1.", "0", "_", ":", "-", "+", "e", "1e", "pi", "pi ", "a", "\t", "*", "/", "1:"]
    ends = ["!", "x", "", " ", ".", "e", ":", "-", "#"]
    out = [f"{run * (n // len(run))}{end}" for run in runs for end in ends]
    out += ["-" + " " * n + "!", "1" + " " * n + "deg!", "pi" + " " * n + "/", "2001-01-01 " + " " * n + "x"]
    out += ["1" * n + "." + "0" * n + "e", "1" + ":59" * (n // 3), "." * n, "1_" * (n // 2)]
    return out


def _pathological(corpus: Corpus, rng: random.Random) -> Case:
    kind, text = _shipped_case(corpus, rng)
    n = rng.choice([40, 80, 1000, 100_000])
    value = rng.choice(pathological_strings(n))
    quoted = '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"' if rng.random() < 0.5 else value
    return corpus.write(kind, _with_value(text, rng, quoted), f"pathological string {value[:12]!r} x{len(value)}")


def _deep(corpus: Corpus, rng: random.Random) -> Case:
    kind, text = _shipped_case(corpus, rng)
    depth = rng.choice([63, 64, 65, 66, 100, 999, 1000, 1001, 5000, 100_000])
    form = rng.randrange(4)
    if form == 0:
        value = "[" * depth + "]" * depth
    elif form == 1:
        value = "{a: " * depth + "1" + "}" * depth
    elif form == 2:
        value = "[" * depth  # unclosed
    else:
        value = "[{a: " * (depth // 2) + "1"
    return corpus.write(kind, _with_value(text, rng, value), f"deep nesting {form} x{depth}")


def _special(corpus: Corpus, rng: random.Random) -> Case:
    return Case(
        f"special file {corpus.special[rng.randrange(len(corpus.special))].name}",
        rng.choice(["robot", "task"]),
        corpus.special[rng.randrange(len(corpus.special))],
    )


def _hostile_extend(corpus: Corpus, rng: random.Random) -> Case:
    targets = [
        "/etc/passwd",
        "/etc/shadow",
        "/dev/zero",
        "../outside/secret.yaml",
        "out.yaml",
        "zero.yaml",
        "fifo.yaml",
        "folder",
        "notes.yaml",
        "notes.txt",
        "dangling.yaml",
        "loop.yaml",
        "case-0.yaml",
        ".",
        "..",
        "",
        "../robots/plrcm.yaml",
        "./plrcm.yaml",
        "folder/../plrcm.yaml",
        "folder/../../outside/secret.yaml",
        *(f"chain{n}/r0.yaml" for n in corpus.CHAINS),
        "plrcm.yaml",
        "big.yaml",
        "/proc/self/environ",
    ]
    target = rng.choice(targets)
    if target == "big.yaml":
        (corpus.robots / "big.yaml").write_text("constants:\n" + "".join(f"  c{i}: {i}\n" for i in range(80_000)))
    text = f"extend: {target!r}\nname: hostile\n" if rng.random() < 0.7 else f"extend: {target}\n"
    return corpus.write("robot", text, f"extend {target}")


def _chain_entry(corpus: Corpus, rng: random.Random) -> Case:
    n = rng.choice(corpus.CHAINS)
    start = rng.randrange(n)
    return Case(f"extend chain of {n - start}", "robot", corpus.robots / f"chain{n}" / f"r{start}.yaml")


def _huge_file(corpus: Corpus, rng: random.Random) -> Case:
    from ccmc.limits import MAX_SPEC_BYTES

    size = rng.choice([MAX_SPEC_BYTES - 1, MAX_SPEC_BYTES, MAX_SPEC_BYTES + 1, 2 * MAX_SPEC_BYTES, 10 * MAX_SPEC_BYTES])
    form = rng.randrange(5)
    head = "name: x\n"
    if form == 0:
        body = "#" * (size - len(head) - 1) + "\n"
    elif form == 1:
        body = "description: " + "x" * (size - len(head) - 14) + "\n"
    elif form == 2:
        items = ", ".join(["1"] * ((size - len(head)) // 3))
        body = f"chain: [{items}]\n"
    elif form == 3:
        body = "constants:\n" + "".join(f"  k{i}: {i}\n" for i in range((size - len(head)) // 12))
    else:
        body = "chain:\n" + "  - {tx: 1}\n" * ((size - len(head)) // 14)
    data = (head + body).encode()
    return corpus.write(rng.choice(["robot", "task"]), data[:size], f"file of {size} bytes, form {form}")


def _at_the_limits(corpus: Corpus, rng: random.Random) -> Case:
    """Inputs just under and over the size limits, and the most expensive ones that are allowed."""
    form = rng.randrange(9)
    n = rng.choice([255, 256, 257, 4095, 4096, 4097, 19_999, 20_001])
    if form == 0:  # joints
        k = min(n, 5000)
        text = "joints:\n" + "".join(f"  j{i}: {{lower: -1, upper: 1}}\n" for i in range(k))
        text += (
            "chain:\n"
            + "".join(f"  - {'rz' if i % 2 else 'tx'}: j{i}\n" for i in range(k))
            + "frames: {t: {after: end}}\n"
        )
    elif form == 1:  # frames on a big robot
        frames = rng.choice([63, 64, 65, 300])
        text = "joints:\n" + "".join(f"  j{i}: {{lower: -1, upper: 1}}\n" for i in range(256))
        text += "chain:\n" + "".join(f"  - rz: j{i}\n  - tx: 1\n" for i in range(256))
        text += "frames:\n" + "".join(f"  f{i}: {{after: j{i}, offset: [{{tz: 1}}]}}\n" for i in range(frames))
    elif form == 2:  # one long list
        text = "chain: [" + ", ".join(["{tx: 1}"] * n) + "]\n"
    elif form == 3:  # values budget
        rows = ", ".join(["[1, 2, 3, 4, 5, 6]"] * (n // 7))
        text = f"command: gaze\nobjectives: [{{frame: gaze, weights: 1}}]\nconstraints: [{{kind: linear, frame: gaze, H: [{rows}], h: [0]}}]\n"
    elif form == 4:  # aliases near the budget
        fan = rng.choice([5, 10, 20])
        lines = ["a0: &a0 [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]"]
        lines += [f"a{k}: &a{k} [{', '.join([f'*a{k - 1}'] * fan)}]" for k in range(1, 6)]
        text = "\n".join(lines) + "\n"
    elif form == 5:  # unknown names everywhere: did-you-mean work
        text = "constants:\n" + "".join(f"  c{i}: {i}\n" for i in range(min(n, 4096)))
        text += "joints: {a: {lower: -1, upper: 1}}\nchain:\n  - rz: a\n" + "".join(
            f"  - tx: c{i}x\n" for i in range(min(n, 4000))
        )
        text += "frames: {t: {after: end}}\n"
    elif form == 6:  # unknown keys everywhere
        text = "command: gaze\nobjectives:\n" + "".join(
            f"  - {{frame: gaze, weights: 1, wieghts{i}: 2}}\n" for i in range(min(n, 4000))
        )
    elif form == 7:  # many issues of the robot builder
        text = "joints:\n" + "".join(f"  j{i}: {{lower: 1, upper: -1}}\n" for i in range(256))
        text += "chain:\n" + "".join(f"  - rz: j{i}\n" for i in range(256)) + "frames: {t: {after: nowhere}}\n"
    else:  # a long chain of constants
        text = "joints: {a: {lower: -1, upper: 1}}\nchain:\n  - rz: a\n" + "  - tx: 1.5\n  - rx: 2 deg\n" * (
            min(n, 4096) // 2
        )
        text += "frames: {t: {after: end}}\n"
    kind = "task" if text.startswith("command") else "robot"
    return corpus.write(kind, text, f"at the limits form {form} n {n}")


def _fragments_text(corpus: Corpus, rng: random.Random) -> Case:
    parts = [rng.choice(_FRAGMENT_LIST) for _ in range(rng.randint(0, 60))]
    return corpus.write(rng.choice(["robot", "task"]), "".join(parts), "fragments")


def _mutated(corpus: Corpus, rng: random.Random) -> Case:
    kind, text = _shipped_case(corpus, rng)
    text = _strip_comments(text) if rng.random() < 0.7 else text
    if rng.random() < 0.15:
        return corpus.write(kind, _mutate_bytes(text.encode("utf-8"), rng), "byte mutation")
    mutate = rng.choice(_TEXT_MUTATIONS)
    return corpus.write(kind, mutate(text, rng, corpus.sentinel), mutate.__name__)


def _wrong_type(corpus: Corpus, rng: random.Random) -> Case:
    kind, text = _shipped_case(corpus, rng)
    data = yaml.safe_load(text)
    for _ in range(rng.randint(1, 3)):
        data = _replaced(data, rng.choice([p for p in _paths(data) if p]), _wrong_value(rng, corpus.sentinel))
    return corpus.write(kind, _dump(data), "wrong type")


def _hostile_document(corpus: Corpus, rng: random.Random) -> Case:
    label, text = rng.choice(list(_hostile(corpus.sentinel)) + list(_heavy()))
    return corpus.write(rng.choice(["robot", "task"]), text, f"hostile document: {label[:40]}")


GENERATORS: list[tuple[Callable[[Corpus, random.Random], Case], int]] = [
    (_mutated, 30),
    (_wrong_type, 12),
    (_huge_number, 8),
    (_boolean, 8),
    (_pathological, 8),
    (_deep, 5),
    (_special, 4),
    (_hostile_extend, 6),
    (_chain_entry, 3),
    (_huge_file, 3),
    (_at_the_limits, 5),
    (_hostile_document, 4),
    (_fragments_text, 4),
]
"""The generators of the hostile corpus, with their weights."""


def hostile_corpus(corpus: Corpus, count: int, seed: str = "hostile") -> Iterator[Case]:
    """``count`` seeded cases drawn from :data:`GENERATORS` by weight."""
    rng = random.Random(seed)
    makers = [g for g, w in GENERATORS for _ in range(w)]
    for i in range(count):
        maker = makers[i % len(makers)] if i < len(makers) else rng.choice(makers)
        case = maker(corpus, rng)
        case.label = f"#{i} {maker.__name__}: {case.label}"
        yield case


@dataclass
class Outcome:
    """What loading one case gave, and how long it took (s)."""

    loaded: bool
    seconds: float
    validate_seconds: float
    issues: int


def run_case(case: Case, check_validate: bool = True) -> Outcome:
    """Load ``case`` (and run ``ccmc validate`` on it); fail on anything but a located SpecError."""
    from ccmc.validate import validate_paths

    text: str | None = None
    raw = b""
    try:
        if case.path.is_file() and not case.path.is_symlink() and case.path.stat().st_size <= 2**21:
            raw = case.path.read_bytes()
            text = raw.decode("utf-8")
    except (OSError, UnicodeDecodeError):
        text = None
    loaded, issues = False, 0
    start = time.perf_counter()
    try:
        if case.kind == "robot":
            robot = ccmc.load_robot(case.path)
        else:
            task = ccmc.load_task(case.path)
        seconds = time.perf_counter() - start
        loaded = True
    except SpecError as exc:
        seconds = time.perf_counter() - start
        issues = len(exc.issues)
        _check_located(exc, text, case.label, raw)
    except Exception as exc:  # the finding this corpus exists for
        pytest.fail(f"{case.label}: {type(exc).__name__}: {exc}\ninput ({case.kind}): {_show(raw)}")
    validate_seconds = 0.0
    if check_validate:
        start = time.perf_counter()
        try:
            report = validate_paths([case.path])
        except Exception as exc:
            pytest.fail(f"{case.label}: ccmc validate raised {type(exc).__name__}: {exc}\ninput: {_show(raw)}")
        validate_seconds = time.perf_counter() - start
        for issue in report.issues:
            assert SECRET not in str(issue), f"{case.label}: validate shows a secret: {issue}"
    if loaded:  # a little further: nothing non-finite may have slipped through
        try:
            if case.kind == "robot":
                assert np.all(np.isfinite(robot.lower)) and np.all(np.isfinite(robot.upper)), case.label
                for frame in robot.frames:
                    assert np.all(np.isfinite(robot.fk(robot.home, frame))), case.label
            else:
                compile_task(_PLRCM, task)
        except SpecError as exc:
            _check_located(exc, text, case.label, raw)
        except Exception as exc:
            pytest.fail(f"{case.label} (after loading): {type(exc).__name__}: {exc}\ninput: {_show(raw)}")
    return Outcome(loaded, seconds, validate_seconds, issues)


@pytest.mark.slow
def test_hostile_corpus_sample(tmp_path: Path, sentinel: Sentinel) -> None:
    """A seeded sample of the hostile corpus: each a located SpecError (or loads), none a hang."""
    corpus = Corpus(tmp_path, sentinel)
    outcomes = []
    for case in hostile_corpus(corpus, HOSTILE_SAMPLE):
        outcome = run_case(case, check_validate=corpus.count % 3 == 0)
        assert outcome.seconds < HANG and outcome.validate_seconds < HANG, f"{case.label}: {outcome}"
        outcomes.append(outcome)
    assert sum(o.loaded for o in outcomes) > 10  # not everything fails the same trivial way
    assert sum(not o.loaded for o in outcomes) > HOSTILE_SAMPLE // 2


# -- regressions of the adversarial review (docs/reliability.md, "Loader fuzzing") --------------


def _timed_error(path: Path, kind: str = "robot") -> tuple[SpecError, float]:
    start = time.perf_counter()
    with pytest.raises(SpecError) as info:
        (ccmc.load_robot if kind == "robot" else ccmc.load_task)(path)
    return info.value, time.perf_counter() - start


def test_spaces_then_a_bang_is_read_at_once(tmp_path: Path) -> None:
    """Regression: a 169-byte robot file with lower: "<70 spaces>!" took a minute (regex backtracking)."""
    text = 'joints:\n  a: {lower: "' + " " * 70 + '!", upper: 1}\nchain:\n  - rz: a\nframes:\n  tip: {after: end}\n'
    path = tmp_path / "robot.yaml"
    path.write_text(text)
    error, seconds = _timed_error(path)
    assert seconds < 1, seconds  # about 1 ms; 2 s with 40 spaces and 138 s with 80 before
    assert [(i.line, i.column, i.field) for i in error.issues] == [(2, 7, "joints.a.lower")]


def _spec_patterns() -> list[tuple[str, re.Pattern[str]]]:
    """Every compiled regex of the spec loaders, and the YAML resolvers they run on each plain scalar."""
    import ccmc.robot_file
    import ccmc.spec.base
    import ccmc.spec.compose
    import ccmc.spec.files
    import ccmc.spec.loader
    import ccmc.spec.quantity
    import ccmc.spec.robot
    import ccmc.spec.task
    import ccmc.spec.text

    modules = [ccmc.robot_file, ccmc.spec.base, ccmc.spec.compose, ccmc.spec.files, ccmc.spec.loader]
    modules += [ccmc.spec.quantity, ccmc.spec.robot, ccmc.spec.task, ccmc.spec.text]
    found = [(f"{m.__name__}.{n}", v) for m in modules for n, v in vars(m).items() if isinstance(v, re.Pattern)]
    for loader in filter(None, [ccmc.spec.compose.C_LOADER, ccmc.spec.compose.PY_LOADER]):
        for first, resolvers in loader.yaml_implicit_resolvers.items():  # type: ignore[attr-defined]
            found += [(f"YAML resolver {tag} ({first!r})", pattern) for tag, pattern in resolvers]
    return found


@pytest.mark.slow
def test_every_regex_of_the_loaders_is_linear() -> None:
    """Each regex of ccmc/spec and ccmc/robot_file, and each YAML resolver, on 20 000-character
    pathological strings: a backtracking pattern takes seconds to hours, a linear one milliseconds."""
    patterns = _spec_patterns()
    assert len(patterns) > 20
    strings = pathological_strings(20_000)
    for name, pattern in patterns:
        start = time.perf_counter()
        for text in strings:
            pattern.match(text)
        seconds = time.perf_counter() - start
        assert seconds < 2, f"{name} took {seconds:.1f} s on {len(strings)} pathological strings"


def test_quantities_and_files_with_pathological_strings_are_fast(tmp_path: Path) -> None:
    """The same strings through parse_quantity, looks_like_quantity and a whole robot file."""
    from ccmc.spec.quantity import looks_like_quantity, parse_quantity

    strings = pathological_strings(100_000)
    start = time.perf_counter()
    for text in strings:
        with pytest.raises(ValueError):
            parse_quantity(text, "angle")
        looks_like_quantity(text)
    assert time.perf_counter() - start < 2
    for text in pathological_strings(10_000)[::7]:
        path = tmp_path / "robot.yaml"
        path.write_text(
            f"joints: {{a: {{lower: {text!r}, upper: 1}}}}\nchain: [{{rz: a}}]\nframes: {{t: {{after: end}}}}\n"
        )
        error, seconds = _timed_error(path)
        assert seconds < 1 and error.issues[0].line >= 1, (text[:20], seconds)


# sizes and special files


def test_a_file_over_the_size_limit_is_refused_unread(tmp_path: Path) -> None:
    """Regression: a 10 MB flat YAML list took 97 s and 3.3 GB before it was refused."""
    from ccmc.limits import MAX_SPEC_BYTES

    path = tmp_path / "robot.yaml"
    path.write_text("chain: [" + ", ".join(["1"] * (5 * 10**6)) + "]\n")
    error, seconds = _timed_error(path)
    assert seconds < 1
    (issue,) = error.issues
    assert (issue.line, issue.column) == (1, 1)
    assert f"larger than {MAX_SPEC_BYTES} bytes (ccmc.limits.MAX_SPEC_BYTES)" in issue.message
    path.write_text("name: x\n" + "#" * (MAX_SPEC_BYTES - 9) + "\n")  # exactly the limit: read
    assert "larger than" not in _timed_error(path)[0].issues[0].message


def test_a_growing_file_is_read_up_to_the_limit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A file whose size stat does not show (it grows while read, or a /proc file) is cut at limit + 1 bytes."""
    import ccmc.spec.files as files

    path = tmp_path / "robot.yaml"
    path.write_bytes(b"#" * 5000)
    real = os.fstat

    def small(fd: int) -> os.stat_result:
        st = real(fd)
        return os.stat_result((st.st_mode, st.st_ino, st.st_dev, st.st_nlink, st.st_uid, st.st_gid, 0, 0, 0, 0))

    reads: list[int] = []
    real_read = os.read
    monkeypatch.setattr(files.os, "fstat", small)
    monkeypatch.setattr(files.os, "read", lambda fd, n: reads.append(n) or real_read(fd, n))
    with pytest.raises(files.UnreadableFileError, match="larger than 1000 bytes"):
        files.read_bounded(path, 1000)
    assert sum(reads) <= 1001


def _in_a_thread(function: Callable[[], object], seconds: float = 10) -> object:
    """``function()`` run in a thread; fails if it does not return within ``seconds`` (a FIFO blocking)."""
    import threading

    out: list[object] = []

    def run() -> None:
        try:
            out.append(function())
        except BaseException as exc:  # handed to the test
            out.append(exc)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), f"blocked for {seconds} s"
    return out[0]


@pytest.mark.parametrize("special", ["/dev/zero", "/dev/full", "fifo", "directory", "link-to-zero", "dangling", "loop"])
@pytest.mark.parametrize("kind", ["robot", "task"])
def test_special_files_are_refused_without_reading(tmp_path: Path, special: str, kind: str) -> None:
    """Regression: 'ccmc validate --robot /dev/zero' was killed for memory; a FIFO must not block."""
    from ccmc.validate import validate_paths

    paths = {"fifo": tmp_path / "fifo.yaml", "directory": tmp_path, "link-to-zero": tmp_path / "zero.yaml"}
    paths |= {"dangling": tmp_path / "dangling.yaml", "loop": tmp_path / "loop.yaml"}
    path = paths.get(special, Path(special))
    if special == "fifo":
        if not hasattr(os, "mkfifo"):
            pytest.skip("no FIFOs here")
        os.mkfifo(path)
    elif special == "link-to-zero":
        path.symlink_to("/dev/zero")
    elif special == "dangling":
        path.symlink_to("nowhere.yaml")
    elif special == "loop":
        path.symlink_to("loop.yaml")
    if not path.exists() and special.startswith("/dev"):
        pytest.skip(f"no {special} here")
    load = ccmc.load_robot if kind == "robot" else ccmc.load_task
    error = _in_a_thread(lambda: load(path))
    assert isinstance(error, SpecError), error
    (issue,) = error.issues
    expected = {
        "/dev/zero": "is a device",
        "/dev/full": "is a device",
        "fifo": "is a FIFO",
        "directory": "is a directory",
    }
    expected |= {"link-to-zero": "is a device", "dangling": "file not found", "loop": "cannot use this file name"}
    assert expected[special] in issue.message and issue.file == str(path), issue
    report = _in_a_thread(lambda: validate_paths([tmp_path / "none.yaml"], robot=path))
    assert expected[special] in str(report.issues[0])  # type: ignore[attr-defined]


@pytest.mark.parametrize("what", ["list", "mapping"])
def test_long_lists_and_mappings_are_refused_where_they_get_too_long(tmp_path: Path, what: str) -> None:
    from ccmc.limits import MAX_LIST_ITEMS

    items = [f"  - {{tx: {i}}}\n" for i in range(MAX_LIST_ITEMS + 10)] if what == "list" else []
    items = items or [f"  c{i}: {i}\n" for i in range(MAX_LIST_ITEMS + 10)]
    path = tmp_path / "robot.yaml"
    path.write_text(("chain:\n" if what == "list" else "constants:\n") + "".join(items))
    (issue,) = _timed_error(path)[0].issues
    assert (issue.line, issue.column) == (MAX_LIST_ITEMS + 2, 5 if what == "list" else 3)
    assert f"a {what} of more than {MAX_LIST_ITEMS} entries (ccmc.limits.MAX_LIST_ITEMS)" in issue.message


def test_too_many_problems_are_cut(tmp_path: Path) -> None:
    from ccmc.spec.loader import MAX_ISSUES

    path = tmp_path / "robot.yaml"
    path.write_text("joints: {a: {lower: -1, upper: 1}}\nchain:\n  - rz: a\n" + "  - tx: nope\n" * 3000)
    error, seconds = _timed_error(path)
    assert len(error.issues) == MAX_ISSUES + 1 and "not listed" in error.issues[-1].message
    assert seconds < 5


# extend


def _robot_files(folder: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_text(text)


BASE_ROBOT = "joints: {a: {lower: -1, upper: 1}}\nchain: [{rz: a}]\nframes: {t: {after: end}}\n"


@pytest.mark.parametrize(
    "target",
    ["/etc/passwd", "../outside/secret.yaml", "sub/../../outside/secret.yaml", "out.yaml", "sub/out.yaml"],
)
def test_extend_stays_in_the_folder(tmp_path: Path, target: str) -> None:
    """Regression: 'extend: /etc/passwd' read any file on the machine and printed its first line."""
    robots = tmp_path / "robots"
    _robot_files(
        tmp_path, {"outside/secret.yaml": f"{SECRET}: x\nchain: [{SECRET}]\n", "robots/sub/ok.yaml": BASE_ROBOT}
    )
    (robots / "out.yaml").symlink_to("../outside/secret.yaml")
    (robots / "sub" / "out.yaml").symlink_to("../../outside/secret.yaml")
    _robot_files(robots, {"robot.yaml": f"name: r\nextend: {target}\n"})
    (issue,) = _timed_error(robots / "robot.yaml")[0].issues
    assert (issue.line, issue.field) == (2, "extend")
    assert "outside this file's folder" in issue.message and SECRET not in issue.message


def test_extend_below_the_folder_and_links_inside_it(tmp_path: Path) -> None:
    _robot_files(tmp_path, {"lib/base.yaml": BASE_ROBOT, "lib/mid.yaml": "extend: base.yaml\nlock: {a: 0.1}\n"})
    (tmp_path / "link.yaml").symlink_to("lib/mid.yaml")
    _robot_files(tmp_path, {"robot.yaml": "extend: lib/mid.yaml\nname: r\n", "via-link.yaml": "extend: link.yaml\n"})
    assert ccmc.load_robot(tmp_path / "robot.yaml").lock == {"a": 0.1}
    assert ccmc.load_robot(tmp_path / "via-link.yaml").n == 1
    from ccmc.robot_file import robot_files

    assert robot_files(tmp_path / "robot.yaml") == [
        (tmp_path / f).resolve() for f in ("robot.yaml", "lib/mid.yaml", "lib/base.yaml")
    ]


def test_the_first_file_extends_from_the_folder_it_is_named_in(tmp_path: Path) -> None:
    """A robot file that is a link to elsewhere extends files beside the link (as before)."""
    _robot_files(tmp_path, {"robots/base.yaml": BASE_ROBOT, "elsewhere/mine.yaml": "extend: base.yaml\nname: mine\n"})
    (tmp_path / "robots" / "mine.yaml").symlink_to("../elsewhere/mine.yaml")
    assert ccmc.load_robot(tmp_path / "robots" / "mine.yaml").name == "mine"


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (f"password: {SECRET}\n", "'notes.yaml' is not a robot file"),
        (f"{SECRET}: [1, 2\n", "YAML syntax error"),
        (f"a: b\n{SECRET}\tx: 1\n", "YAML syntax error|not a robot file"),  # libyaml reads the tab
        (f"{SECRET}: !!python/object:os.system x\n", "unsupported YAML tag '!!python/object:os.system'"),
        (f"a: *{SECRET}\n", "refers to no anchor"),
        (f"a: &{SECRET} 1\nb: &{SECRET} 2\n", "anchor name is used twice"),
        (f"a: !{SECRET} 1\n", "a local or unknown tag"),
        (f"a: 1\na: {SECRET}\n", "duplicate key"),
        (f"{SECRET}: é\xff\n", "is not UTF-8 text"),
        (f"a: !!int {SECRET}\n", "cannot read this value as an integer"),
        (f"- {SECRET}\n", "the top level must be a mapping"),
        (f"%TAG !{SECRET}! tag:x,2000:\n---\na: 1\n", "not a robot file"),
    ],
)
def test_no_message_shows_a_file_that_is_not_a_ccmc_file(tmp_path: Path, content: str, message: str) -> None:
    """An extended file in the folder that is not a robot file: located, never quoted (PyYAML's
    marks quote the line; the loader never prints them)."""
    (tmp_path / "notes.yaml").write_bytes(content.encode("latin-1"))
    (tmp_path / "robot.yaml").write_text("extend: notes.yaml\n")
    error, _ = _timed_error(tmp_path / "robot.yaml")
    text = str(error)
    assert SECRET not in text, text
    assert re.search(message, text), text
    assert all(i.line >= 1 for i in error.issues), text
    direct, _ = _timed_error(tmp_path / "notes.yaml")  # and loading it directly, as a robot or a task
    assert SECRET not in str(direct) and SECRET not in str(_timed_error(tmp_path / "notes.yaml", "task")[0])


def test_a_long_extend_chain_is_refused_at_the_extend_too_deep(tmp_path: Path) -> None:
    """Regression: a 1 500-file extend chain was reported at line 0; now at the first extend too deep."""
    from ccmc.limits import MAX_EXTEND_DEPTH

    for i in range(1500):
        text = f"name: r{i}\nextend: r{i + 1}.yaml\n" if i < 1499 else BASE_ROBOT
        (tmp_path / f"r{i}.yaml").write_text(text)
    error, seconds = _timed_error(tmp_path / "r0.yaml")
    (issue,) = error.issues
    assert seconds < 1
    assert (issue.file, issue.line, issue.column, issue.field) == (
        str(tmp_path / f"r{MAX_EXTEND_DEPTH}.yaml"),
        2,
        1,
        "extend",
    )
    assert f"longer than {MAX_EXTEND_DEPTH} files (ccmc.limits.MAX_EXTEND_DEPTH)" in issue.message
    # the deepest chain allowed: a file and MAX_EXTEND_DEPTH files it extends in turn
    assert ccmc.load_robot(tmp_path / f"r{1499 - MAX_EXTEND_DEPTH}.yaml").n == 1


def test_an_extend_chain_shares_one_budget(tmp_path: Path) -> None:
    """The files of one robot hold at most MAX_SPEC_BYTES bytes and MAX_SPEC_VALUES values together."""
    from ccmc.limits import MAX_SPEC_VALUES

    constants = "".join(f"  c{i}: {i}\n" for i in range(3000))
    for i in range(8):
        text = f"extend: r{i + 1}.yaml\nconstants:\n" + constants.replace("  c", f"  c{i}_") if i < 7 else BASE_ROBOT
        (tmp_path / f"r{i}.yaml").write_text(text)
    (issue,) = _timed_error(tmp_path / "r0.yaml")[0].issues
    assert issue.file == str(tmp_path / "r3.yaml")  # 6 005 keys and values a file
    assert (
        f"more than {MAX_SPEC_VALUES} keys and values (ccmc.limits.MAX_SPEC_VALUES, with the files this one extends"
        in issue.message
    )
    big = "#" * 600_000 + "\n"
    (tmp_path / "a.yaml").write_text(f"extend: b.yaml\n{big}")
    (tmp_path / "b.yaml").write_text(f"{BASE_ROBOT}{big}")
    (issue,) = _timed_error(tmp_path / "a.yaml")[0].issues
    assert (issue.line, issue.field) == (1, "extend") and "bytes left of ccmc.limits.MAX_SPEC_BYTES" in issue.message


# text that is not UTF-8


@pytest.mark.parametrize(
    ("raw", "where"),
    [
        (b"name: x\ndescription: caf\xe9\n", (2, 17)),
        (b"\xff\xfen\x00a\x00", (1, 1)),  # UTF-16 with its BOM
        (b"name: \xc3\xa9\xc3\xa9 \xed\xa0\x80\n", (1, 10)),  # an encoded lone surrogate after two e-acute
        (b"name: x\n\x80", (2, 1)),
    ],
)
def test_a_byte_that_is_not_utf8_is_located(tmp_path: Path, raw: bytes, where: tuple[int, int]) -> None:
    """Regression: a non-UTF-8 byte was reported without a line and column."""
    path = tmp_path / "robot.yaml"
    path.write_bytes(raw)
    (issue,) = _timed_error(path)[0].issues
    assert (issue.line, issue.column) == where and "is not UTF-8 text" in issue.message


def test_a_lone_surrogate_from_python_is_located() -> None:
    from ccmc.spec.loader import parse_source

    with pytest.raises(SpecError) as info:
        parse_source("name: x\nb: a\ud800\n", "<text>")
    assert (info.value.issues[0].line, info.value.issues[0].column) == (2, 5)


# the pure-Python YAML parser (when PyYAML has no libyaml) keeps every property


@pytest.mark.slow
@pytest.mark.skipif(not HAS_LIBYAML, reason="libyaml is what the loader uses; nothing to compare")
def test_libyaml_and_pure_python_read_the_same(monkeypatch: pytest.MonkeyPatch, sentinel: Sentinel) -> None:
    """Mutants of the shipped files: where both parsers accept, the same data at the same places;
    and with the pure-Python parser, every failure is a located SpecError too."""
    import ccmc.spec.loader as loader
    from ccmc.spec.loader import parse_source

    rng = random.Random("parity")
    compared = 0
    for shipped in SHIPPED:
        text = _strip_comments(shipped.read_text(encoding="utf-8"))
        for i in range(40):
            mutant = text if i == 0 else _TEXT_MUTATIONS[i % len(_TEXT_MUTATIONS)](text, rng, sentinel)
            results = []
            for c_loader in (loader.C_LOADER, None):
                monkeypatch.setattr(loader, "C_LOADER", c_loader)
                try:
                    results.append(parse_source(mutant, "x.yaml"))
                except SpecError as exc:
                    _check_located(exc, mutant, f"{shipped.name} #{i}", mutant.encode("utf-8", "surrogatepass"))
                    results.append(None)
            fast, pure = results
            if fast is not None and pure is not None:
                assert (fast.data, fast.positions) == (pure.data, pure.positions), f"{shipped.name} #{i}"
                compared += 1
    assert compared > len(SHIPPED) * 10
