"""Tampering with a step log is found by its chain and closing record, each with its own message.

A real 100-step log is changed the ways an editor, a script or a crash would change it
(without recomputing the chain: that is test_steplog.py's ``_forge``). ``replay`` raises
``LogIntegrityError`` at the line where the log stops being whole, with a message that says
what was done; ``ccmc replay`` prints it and exits 1. Before format 2 every one of these
replayed as IDENTICAL (or gave a traceback).

Line numbers: the header is line 1, step k is line k + 1, the closing record line 102.
"""

from __future__ import annotations

import re
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
from test_steplog import ROOT, _logged_run, runner

from ccmc.cli.app import EXIT_FAILED
from ccmc.cli.main import app
from ccmc.steplog import LogIntegrityError, read_log, replay

Lines = list[bytes]


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Lines, Lines, Path]:
    """The lines (with their newlines) of a real log and of another run's log; the folder."""
    folder = tmp_path_factory.mktemp("tamper")
    files = (folder / "plrcm.yaml", folder / "translate-gaze.yaml")
    shutil.copy(ROOT / "robots" / "plrcm.yaml", files[0])
    shutil.copy(ROOT / "tasks" / "translate-gaze.yaml", files[1])
    path, _ = _logged_run(folder, files)
    other = folder / "other"
    other.mkdir()
    other_path, _ = _logged_run(other, files, change_weights=False)
    return path.read_bytes().splitlines(keepends=True), other_path.read_bytes().splitlines(keepends=True), folder


def _field(line: bytes, name: str, new: bytes) -> bytes:
    """``line`` with the value of its field ``name`` (a number, string or flat array) replaced."""
    changed, count = re.subn(
        rb'"' + name.encode() + rb'":(\[[^\]]*\]|"[^"]*"|[^,}]*)', b'"' + name.encode() + b'":' + new, line
    )
    assert count == 1 and changed != line
    return changed


def _first(lines: Lines, pattern: bytes) -> int:
    return next(i for i, line in enumerate(lines) if pattern in line and i > 0)


Tamper = Callable[[Lines, Lines], Lines]

TAMPERING: dict[str, tuple[Tamper, int, str]] = {
    # name: (change, line reported, message)
    "truncated at a line boundary: the closing record lost": (
        lambda ls, _: ls[:101],
        102,
        r"incomplete log: no closing record after step 100 \(line 101\): the file was truncated, or the run "
        r"that wrote it crashed or was killed \(which of the two cannot be told\)",
    ),
    "truncated at a line boundary mid-file": (
        lambda ls, _: ls[:51],
        52,
        r"no closing record after step 50 \(line 51\)",
    ),
    "header-only log": (lambda ls, _: ls[:1], 2, r"no closing record after the header \(line 1\)"),
    "truncated mid-line": (
        lambda ls, _: [*ls[:60], ls[60][: len(ls[60]) // 2]],
        61,
        r"line 61 is cut short \(the file ends inside it\): the file was truncated, or the run crashed",
    ),
    "closing record cut": (lambda ls, _: [*ls[:101], ls[101][:30]], 102, "line 102 is cut short"),
    "header cut": (lambda ls, _: [ls[0][:-1]], 1, "the file ends inside its header line"),
    "a step line deleted": (
        lambda ls, _: ls[:40] + ls[41:],
        41,
        r"step 40 is missing before line 41: a line was deleted",
    ),
    "several step lines deleted": (lambda ls, _: ls[:40] + ls[45:], 41, "steps 40 to 44 are missing before line 41"),
    "the first step line deleted": (
        lambda ls, _: ls[:1] + ls[2:],
        2,
        r"line 2 \(step 2\) was not written right after the header",
    ),
    "two lines swapped": (
        lambda ls, _: [*ls[:40], ls[41], ls[40], *ls[42:]],
        41,
        r"lines 41 and 42 \(steps 41 and 40\) were swapped",
    ),
    "a line moved to later": (
        lambda ls, _: ls[:10] + ls[11:60] + ls[10:11] + ls[60:],
        11,
        r"step 10 is missing before line 11: a line was deleted \(or moved\)",
    ),
    "a line moved to the end": (
        lambda ls, _: ls[:10] + ls[11:101] + ls[10:11] + ls[101:],
        11,
        r"step 10 is missing before line 11",
    ),
    "a line duplicated": (
        lambda ls, _: [*ls[:41], ls[40], *ls[41:]],
        42,
        r"step 40 appears twice \(lines 41 and 42\): a line was duplicated",
    ),
    "an earlier line copied in": (
        lambda ls, _: [*ls[:101], ls[20], *ls[101:]],
        102,
        r"step 20 comes after step 100 \(line 102\): lines were moved",
    ),
    "a step number changed": (
        lambda ls, _: [*ls[:30], _field(ls[30], "step", b"31"), *ls[31:]],
        31,
        r"line 31 was changed after it was written: its content does not match its chain",
    ),
    "a message changed": (
        lambda ls, _: [*ls[:30], _field(ls[30], "message", b'"all fine"'), *ls[31:]],
        31,
        "line 31 was changed after it was written",
    ),
    "a status changed": (
        lambda ls, _: [*ls[:70], _field(ls[70], "status", b'"infeasible"'), *ls[71:]],
        71,
        "line 71 was changed after it was written",
    ),
    "a dq changed": (
        lambda ls, _: [*ls[:70], _field(ls[70], "dq", b"[0,0,0,0,0,0,0,0]"), *ls[71:]],
        71,
        "line 71 was changed after it was written",
    ),
    "a q changed": (
        lambda ls, _: [*ls[:12], _field(ls[12], "q", b"[0,0,0,1.2,0,0,0,0]"), *ls[13:]],
        13,
        "line 13 was changed after it was written",
    ),
    "a weight changed": (  # ten times the first importance
        lambda ls, _: [
            *ls[:12],
            re.sub(rb'("weights":\{"gaze":\[)([0-9])', rb"\g<1>1\g<2>", ls[12], count=1),
            *ls[13:],
        ],
        13,
        "line 13 was changed after it was written",
    ),
    "a fingerprint changed": (
        lambda ls, _: [*ls[:12], _field(ls[12], "fingerprint", b'"' + b"0" * 64 + b'"'), *ls[13:]],
        13,
        "line 13 was changed after it was written",
    ),
    "a header field changed": (
        lambda ls, _: [_field(ls[0], "backend", b'"cvxpy"'), *ls[1:]],
        1,
        "the header was changed after it was written: it does not match its chain hash",
    ),
    "a header file hash changed": (
        lambda ls, _: [re.sub(rb'"sha256":"[0-9a-f]{64}"', b'"sha256":"' + b"1" * 64 + b'"', ls[0], count=1), *ls[1:]],
        1,
        "the header was changed after it was written",
    ),
    "the closing record's count changed": (
        lambda ls, _: [*ls[:101], _field(ls[101], "steps", b"99")],
        102,
        "line 102 was changed after it was written",
    ),
    "the closing record moved up, steps after it deleted": (
        lambda ls, _: [*ls[:51], ls[101]],
        52,
        r"the closing record counts 100 steps but the log has 50: step lines were deleted or added",
    ),
    "a line after the closing record": (
        lambda ls, _: [*ls, ls[5]],
        103,
        r"a line after the closing record \(line 102\): a log ends with it",
    ),
    "a blank line inserted": (
        lambda ls, _: [*ls[:20], b"\n", *ls[20:]],
        21,
        r"this line has no chain hash at its end \(,\"chain\":\"...\"}\): it was changed or inserted",
    ),
    "the chain of a line changed": (
        lambda ls, _: [*ls[:20], ls[20][:-4] + (b"0" if ls[20][-4:-3] != b"0" else b"1") + ls[20][-3:], *ls[21:]],
        21,
        "line 21 was changed after it was written",
    ),
    "a line of another run put in": (
        lambda ls, other: [*ls[:50], other[50], *ls[51:]],
        51,
        r"line 51 \(step 50\) was not written after line 50: one of them was replaced, or lines of another log",
    ),
    "a line cut short in the middle": (
        lambda ls, _: [*ls[:20], ls[20][:100] + b"\n", *ls[21:]],
        21,
        "this line has no chain hash at its end",
    ),
    "line endings turned into CRLF": (
        lambda ls, _: [line[:-1] + b"\r\n" for line in ls],
        1,
        "the header's chain hash is not at its end",
    ),
}


@pytest.mark.parametrize("name", list(TAMPERING))
def test_tampering_is_found_with_its_own_message(name: str, logs: tuple[Lines, Lines, Path]) -> None:
    lines, other, folder = logs
    change, line, message = TAMPERING[name]
    path = folder / "tampered.jsonl"
    path.write_bytes(b"".join(change(list(lines), other)))
    with pytest.raises(LogIntegrityError) as info:
        replay(path)
    assert info.value.line == line, info.value
    assert re.search(message, info.value.message), info.value.message
    result = runner.invoke(app, ["replay", str(path)])
    assert result.exit_code == EXIT_FAILED
    assert f"error: {path}:{line}: " in result.output and re.search(message, result.output), result.output


def test_the_untouched_log_is_whole(logs: tuple[Lines, Lines, Path]) -> None:
    """The fixture's log itself passes: the tampering tests fail because of the tampering."""
    lines, _, folder = logs
    path = folder / "whole.jsonl"
    path.write_bytes(b"".join(lines))
    header, steps = read_log(path)
    assert sum(1 for _ in steps) == 100 and steps.complete and len(lines) == 102
    assert header.chain and steps.final == lines[-1][-67:-3].decode()


@pytest.mark.parametrize(
    ("change", "steps", "note"),
    [
        (lambda ls: ls[:101], 100, "no closing record after step 100"),
        (lambda ls: [*ls[:60], ls[60][:200]], 59, "line 61 is cut short"),
        (lambda ls: ls[:1], 0, "no closing record after the header"),
    ],
)
def test_an_incomplete_log_replays_when_allowed_and_says_so(
    change: Callable[[Lines], Lines], steps: int, note: str, logs: tuple[Lines, Lines, Path]
) -> None:
    """A run that crashed leaves no closing record: its steps replay with --allow-unproven, noted."""
    lines, _, folder = logs
    path = folder / "crashed.jsonl"
    path.write_bytes(b"".join(change(list(lines))))
    report = replay(path, allow_unproven=True)
    assert report.identical and report.steps == steps and not report.complete
    assert any(note in n and "its completeness cannot be proven" in n for n in report.notes), report.notes
    result = runner.invoke(app, ["replay", str(path), "--allow-unproven"])
    assert result.exit_code == 0 and "completeness not proven" in result.output, result.output


def test_tampering_is_refused_even_when_unproven_is_allowed(logs: tuple[Lines, Lines, Path]) -> None:
    """--allow-unproven accepts a missing end, not a broken chain."""
    lines, _, folder = logs
    path = folder / "deleted.jsonl"
    path.write_bytes(b"".join(lines[:40] + lines[41:101]))
    with pytest.raises(LogIntegrityError, match="step 40 is missing"):
        replay(path, allow_unproven=True)
