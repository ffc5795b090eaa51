"""Hostile step logs: every malformed log is a located error, fast, bounded, and echoes no file.

The lines here carry a chain that matches them (``_forge`` / ``_sealed``), as a forger's
would: the checks behind the chain must hold on their own. Before format 2, these gave
tracebacks (``"files": 5``, a 401-digit number, 100 000 nested ``[``), exhausted memory or
hung (``/dev/zero`` or a FIFO as the log or in its header), or printed the first line of
``/etc/passwd``.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_steplog import ROOT, _forge, _lines, runner

import ccmc
from ccmc import SpecError
from ccmc.cli.app import EXIT_IO
from ccmc.cli.main import app
from ccmc.limits import MAX_LOG_LINE_BYTES
from ccmc.output import OutputError
from ccmc.simulate import simulate
from ccmc.steplog import LogIntegrityError, StepLog, replay
from ccmc.steplog import writer as writer_module
from ccmc.steplog.chain import GENESIS, Chain

PASSWD_FIRST_LINE = Path("/etc/passwd").read_text().splitlines()[0] if Path("/etc/passwd").is_file() else "root:x:"


@pytest.fixture(scope="module")
def real(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any], list[dict[str, Any]]]:
    """A real 5-step log (from outside the theta4 limit: moving and held steps); its header and steps."""
    folder = tmp_path_factory.mktemp("hostile")
    robot_file, task_file = folder / "plrcm.yaml", folder / "translate-gaze.yaml"
    shutil.copy(ROOT / "robots" / "plrcm.yaml", robot_file)
    shutil.copy(ROOT / "tasks" / "translate-gaze.yaml", task_file)
    robot, task = ccmc.load_robot(robot_file), ccmc.load_task(task_file)
    controller = ccmc.Controller(robot, task)
    path = folder / "real.jsonl"
    with StepLog(path, controller) as log:
        simulate(robot, task, steps=5, command=[4.0, 0, 0, 0, 0, 0], controller=controller, on_step=log.on_step)
    header, *steps = _lines(path)
    return folder, header, steps


def _ends_within(seconds: float, call: Callable[[], Any], fifo: Path | None = None) -> Any:
    """``call()``'s result or exception, failing the test if it takes longer than ``seconds``.

    If it blocks on ``fifo``, a writer is opened on it so that the thread ends.
    """
    box: dict[str, Any] = {}

    def run() -> None:
        try:
            box["result"] = call()
        except BaseException as exc:  # handed to the test
            box["error"] = exc

    thread = threading.Thread(target=run, daemon=True)
    start = time.perf_counter()
    thread.start()
    thread.join(seconds)
    if thread.is_alive():
        if fifo is not None:
            fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
            os.close(fd)
        pytest.fail(f"still running after {seconds} s (blocked?)")
    assert time.perf_counter() - start < seconds
    if "error" in box:
        raise box["error"]
    return box.get("result")


def _spec_issue(path: Path) -> Any:
    with pytest.raises(SpecError) as info:
        _ends_within(10, lambda: replay(path))
    (issue,) = info.value.issues
    return issue


# -- the header ---------------------------------------------------------------------------

HEADER_CASES: dict[str, tuple[Callable[[dict[str, Any]], None], str, str]] = {
    # name: (change to the header, field, message)
    "files is a number": (lambda h: h["robot"].update(files=5), "robot.files", "must be an array of 1 to 32 files"),
    "no files": (lambda h: h["robot"].update(files=[]), "robot.files", "got 0 entries"),
    "a file entry is text": (lambda h: h["task"].update(files=["x"]), "task.files[0]", "must be an object"),
    "two task files": (
        lambda h: h["task"].update(files=h["task"]["files"] * 2),
        "task.files",
        "must be an array of 1 to 1 files, got 2",
    ),
    "a hash that is not hex": (
        lambda h: h["robot"]["files"][0].update(sha256="x" * 64),
        "robot.files[0].sha256",
        "64 lowercase hex digits",
    ),
    "a path with NUL": (
        lambda h: (h["task"].update(path="a\0.yaml"), h["task"]["files"][0].update(path="a\0.yaml")),
        "task.files[0].path",
        "no NUL character",
    ),
    "a 5000-character path": (
        lambda h: h["task"].update(path="p" * 5000),
        "task.path",
        "a string of 5000 characters (at most 4096)",
    ),
    "path and files[0] differ": (
        lambda h: h["task"].update(path="/elsewhere.yaml"),
        "task.files[0].path",
        "must be the task file itself",
    ),
    "300 joints": (lambda h: h.update(joints=[f"j{i}" for i in range(300)]), "joints", "1 to 256 names, got 300"),
    "a joint name that is a number": (lambda h: h["joints"].__setitem__(0, 7), "joints[0]", "must be a string"),
    "a joint name twice": (lambda h: h["joints"].__setitem__(1, h["joints"][0]), "joints", "'d1' appears twice"),
    "a control character in a name": (
        lambda h: h["objectives"].__setitem__(0, "ga\x1bze"),
        "objectives[0]",
        "not a name",
    ),
    "a lone surrogate": (lambda h: h.update(ccmc="\ud800"), "ccmc", "lone surrogate"),
    "a huge version string": (lambda h: h.update(ccmc="9" * 100_000), "ccmc", "100000 characters (at most 256)"),
    "a backend name with a path": (lambda h: h.update(backend="../x"), "backend", "'../x' is not a valid value"),
    "settings as text": (
        lambda h: h["controller"].update(singular_tol="1e-9"),
        "controller.singular_tol",
        "must be a number or null",
    ),
    "a negative deadline": (lambda h: h["controller"].update(deadline=-1), "controller.deadline", ">= 0"),
    "a setting that is not a bool": (
        lambda h: h["controller"].update(nonlinear_check=1),
        "controller.nonlinear_check",
        "true or false",
    ),
    "an unknown setting": (
        lambda h: h["controller"].update(fast=True),
        "controller.fast",
        "unknown field 'fast'",
    ),
    "an unknown field": (lambda h: h.update(extra=1), "extra", "unknown field 'extra'"),
    "a field missing": (lambda h: h.pop("joints"), "joints", "missing"),
    "an unknown chain hash": (lambda h: h.update(hash="md5"), "hash", "'md5' is not a chain hash"),
    "a format version 3": (lambda h: h.update(format_version=3), "format_version", "this ccmc reads formats 1 and 2"),
    "a format version true": (lambda h: h.update(format_version=True), "format_version", "reads formats 1 and 2"),
}


@pytest.mark.parametrize("name", list(HEADER_CASES))
def test_a_hostile_header_is_a_located_error(name: str, real: tuple[Path, dict, list], tmp_path: Path) -> None:
    _, header, steps = real
    change, field, message = HEADER_CASES[name]
    bad = json.loads(json.dumps(header))
    change(bad)
    issue = _spec_issue(_forge(tmp_path / "bad.jsonl", [bad, *steps]))
    assert (issue.line, issue.field) == (1, field), issue
    assert message in issue.message, issue
    result = runner.invoke(app, ["replay", str(tmp_path / "bad.jsonl")])
    assert result.exit_code == 2 and f"bad.jsonl:1:1: {field}: " in result.output, result.output


def test_a_header_prev_must_be_zeros(real: tuple[Path, dict, list], tmp_path: Path) -> None:
    _, header, _ = real
    line, _ = Chain().seal(header, "1" * 64)
    (tmp_path / "bad.jsonl").write_text(line)
    issue = _spec_issue(tmp_path / "bad.jsonl")
    assert (issue.line, issue.field) == (1, "prev") and "64 zeros" in issue.message


# -- raw text that a JSON encoder would never write ---------------------------------------


def _raw_step(real: tuple[Path, dict, list], tmp_path: Path, edit: Callable[[str], str | bytes]) -> Path:
    """A log whose second step line is ``edit`` applied to its JSON text (prev included), sealed,
    and the lines after it chained to it."""
    _, header, steps = real
    good = _forge(tmp_path / "good.jsonl", [header, *steps]).read_text().splitlines(keepends=True)
    edited = edit(good[2][: good[2].index(',"chain":"')] + "}")
    content = edited.encode() if isinstance(edited, str) else edited
    prev = Chain().digest(content)
    out = [line.encode() for line in good[:2]] + [content[:-1] + b',"chain":"' + prev.encode() + b'"}\n']
    for line in good[3:]:
        record = json.loads(line)
        del record["chain"]
        sealed, prev = Chain().seal(record, prev)
        out.append(sealed.encode())
    path = tmp_path / "raw.jsonl"
    path.write_bytes(b"".join(out))
    return path


RAW_CASES: dict[str, tuple[Callable[[str], str | bytes], str, str]] = {
    # name: (edit of the line's text, field ("" for the line), message)
    "a 401-digit number": (lambda t: t.replace('"step":2', '"step":' + "9" * 401), "", "an integer with 401 digits"),
    "a 5000-digit number": (lambda t: t.replace('"step":2', '"step":' + "9" * 5000), "", "5000 digits"),
    "a NaN token": (lambda t: t.replace('"q":[', '"q":[NaN,', 1), "", "NaN is not JSON"),
    "an Infinity token": (lambda t: t.replace('"q":[', '"q":[-Infinity,', 1), "", "-Infinity is not JSON"),
    "1e999": (lambda t: t.replace('"q":[', '"q":[1e999,', 1), "", "1e999 is beyond the range of a double"),
    "a 60-character number": (
        lambda t: t.replace('"q":[', '"q":[0.' + "0" * 57 + "1,", 1),
        "",
        "a number written with 60 characters",
    ),
    "a duplicate key": (lambda t: t.replace('"step":2', '"step":2,"step":3'), "", "the key 'step' appears twice"),
    "100000 nested [": (lambda t: t.replace('"q":[', '"q":' + "[" * 100_000, 1), "", "nest deeper than 16 levels"),
    "17 nested [ closed": (
        lambda t: t.replace('"message":""', '"message":' + "[" * 17 + "]" * 17),
        "",
        "nest deeper than 16 levels",
    ),
    "brackets inside a string do not count": (
        lambda t: t.replace('"message":""', '"message":"' + "[" * 1000 + '"'),
        "",
        "",  # it replays: a message is not compared
    ),
    "a byte that is not UTF-8": (
        lambda t: t.encode().replace(b'"message":"', b'"message":"\xff', 1),
        "",
        "not UTF-8 text",
    ),
    "a lone surrogate escape": (lambda t: t.replace('"message":"', '"message":"\\udc00', 1), "message", "surrogate"),
    "a raw control character": (lambda t: t.replace('"message":"', '"message":"\x07', 1), "", "Invalid control"),
    "a NUL escape in the status": (lambda t: t.replace('"status":"', '"status":"\\u0000', 1), "status", "not a status"),
    "a closing record with step fields": (
        lambda t: t.replace('{"step"', '{"closed":true,"step"'),
        "step",
        "unknown field 'step'",
    ),
    "JSON that ends early": (lambda t: t[: len(t) // 2] + "}", "", "not JSON"),
}


@pytest.mark.parametrize("name", list(RAW_CASES))
def test_hostile_text_in_a_line_is_a_located_error(name: str, real: tuple[Path, dict, list], tmp_path: Path) -> None:
    edit, field, message = RAW_CASES[name]
    path = _raw_step(real, tmp_path, edit)
    if not message:
        assert _ends_within(10, lambda: replay(path)).identical
        return
    issue = _spec_issue(path)
    assert (issue.line, issue.field) == (3, field), issue
    assert message in issue.message, issue


def test_a_line_over_the_limit_is_refused_without_reading_on(real: tuple[Path, dict, list], tmp_path: Path) -> None:
    _, header, _ = real
    path = tmp_path / "long.jsonl"
    first = _forge(tmp_path / "h.jsonl", [header]).read_text().splitlines(keepends=True)[0]
    with path.open("w") as f:
        f.write(first + '{"message":"' + "x" * (2 * MAX_LOG_LINE_BYTES))  # and no newline
    issue = _spec_issue(path)
    assert issue.line == 2 and f"longer than {MAX_LOG_LINE_BYTES} bytes" in issue.message


# -- the fields of a step -----------------------------------------------------------------

STEP_CASES: dict[str, tuple[Callable[[dict[str, Any]], None], str, str]] = {
    "q too short": (lambda s: s.update(q=s["q"][:3]), "q", "must have 8 entries, got 3"),
    "dq too long": (lambda s: s.update(dq=[*s["dq"], 0.0]), "dq", "must have 8 entries, got 9"),
    "command of 5": (lambda s: s.update(command=s["command"][:5]), "command", "must have 6 entries, got 5"),
    "a non-finite q in a moving step": (lambda s: s["q"].__setitem__(0, "nan"), "q[0]", "must be a finite number"),
    "a string for a number": (lambda s: s["dq"].__setitem__(0, "0.5"), "dq[0]", "must be a finite number"),
    "a repr in a moving step": (lambda s: s.update(q={"repr": "x"}), "q", "must be an array of numbers"),
    "a nested q in a refused step": (
        lambda s: s.update(status="invalid-input", q=[[1.0]], dq=[0.0] * 8),
        "q[0]",
        'a number or "nan"',
    ),
    "a repr with another key": (
        lambda s: s.update(status="invalid-input", q={"repr": "x", "y": 1}, dq=[0.0] * 8),
        "q.y",
        "unknown field 'y'",
    ),
    "an unknown status": (lambda s: s.update(status="exploded"), "status", "'exploded' is not a status"),
    "a deadline without one": (lambda s: s.update(status="deadline", dq=[0.0] * 8), "status", "without a deadline"),
    "a held step that moves": (lambda s: s.update(status="infeasible", dq=[1.0] * 8), "dq", "must be zero"),
    "a weight missing": (lambda s: s["weights"].pop("joints"), "weights", "missing 'joints'"),
    "a weight too many": (lambda s: s["weights"].update(x=[1.0]), "weights", "'x' is not an objective"),
    "a negative weight": (lambda s: s["weights"]["joints"].__setitem__(0, -1.0), "weights.joints", ">= 0"),
    "no weights": (lambda s: s["weights"].update(joints=[]), "weights.joints", "1 or more numbers"),
    "a weight vector too long": (lambda s: s["weights"].update(joints=[1.0] * 9), "weights.joints", "at most 8"),
    "a short fingerprint": (lambda s: s.update(fingerprint="abc"), "fingerprint", "64 lowercase hex"),
    "a negative step": (lambda s: s.update(step=-1), "step", "outside 0..9007199254740992"),
    "a step as text": (lambda s: s.update(step="1"), "step", "must be a whole number"),
    "a step as true": (lambda s: s.update(step=True), "step", "must be a whole number"),
    "a step as 1.0": (lambda s: s.update(step=1.0), "step", "must be a whole number"),
    "a huge message": (lambda s: s.update(message="m" * 20000), "message", "20000 characters (at most 16384)"),
    "a message that is a list": (lambda s: s.update(message=["x"]), "message", "must be a string"),
    "an unknown field": (lambda s: s.update(backend="clarabel"), "backend", "unknown field 'backend'"),
    "a field missing": (lambda s: s.pop("fingerprint"), "fingerprint", "missing"),
    "weights as a list": (lambda s: s.update(weights=[1.0]), "weights", "must be an object"),
    "a key that is not printable": (lambda s: s.update({"\x1b[2J": 1}), "", "unknown field '\\x1b[2J'"),
}


@pytest.mark.parametrize("name", list(STEP_CASES))
def test_a_hostile_step_field_is_a_located_error(name: str, real: tuple[Path, dict, list], tmp_path: Path) -> None:
    _, header, steps = real
    change, field, message = STEP_CASES[name]
    bad = json.loads(json.dumps(steps))
    change(bad[1])
    issue = _spec_issue(_forge(tmp_path / "bad.jsonl", [header, *bad]))
    assert (issue.line, issue.field) == (3, field), issue
    assert message in issue.message, issue


def test_a_weight_above_max_weight_is_refused(real: tuple[Path, dict, list], tmp_path: Path) -> None:
    _, header, steps = real
    bad = json.loads(json.dumps(steps))
    bad[2]["weights"]["joints"][0] = 1e300
    issue = _spec_issue(_forge(tmp_path / "heavy.jsonl", [header, *bad]))
    assert (issue.line, issue.field) == (4, "weights.joints") and "MAX_WEIGHT" in issue.message


# -- special files ------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["/dev/zero", "directory", "fifo", "symlink to /dev/zero", "missing", "NUL"])
def test_a_log_that_is_no_regular_file_is_refused_at_once(name: str, tmp_path: Path) -> None:
    fifo = None
    path: Any = tmp_path / "log.jsonl"
    if name == "/dev/zero":
        path = Path("/dev/zero")
    elif name == "directory":
        path.mkdir()
    elif name == "fifo":
        os.mkfifo(path)
        fifo = path
    elif name == "symlink to /dev/zero":
        path.symlink_to("/dev/zero")
    elif name == "NUL":
        path = str(path) + "\0x"
    with pytest.raises(SpecError) as info:
        _ends_within(10, lambda: replay(path), fifo)
    (issue,) = info.value.issues
    expected = {
        "/dev/zero": "a character device, not a regular file",
        "directory": "a directory, not a regular file",
        "fifo": "a FIFO, not a regular file",
        "symlink to /dev/zero": "a character device",
        "missing": "not found",
        "NUL": "embedded null byte",
    }[name]
    assert issue.message.startswith("cannot read the step log: ") and expected in issue.message


def _with_robot_path(real: tuple[Path, dict, list], tmp_path: Path, target: str, sha256: str | None = None) -> Path:
    _, header, steps = real
    bad = json.loads(json.dumps(header))
    bad["robot"] = {"path": target, "files": [{"path": target, "sha256": sha256 or "0" * 64}]}
    return _forge(tmp_path / "paths.jsonl", [bad, *steps])


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("/dev/zero", "is not a ccmc robot or task file"),
        ("/etc/passwd", "is not a ccmc robot or task file"),
        ("a symlink x.yaml to /etc/passwd", "(it leads to /etc/passwd) is not a ccmc robot or task file"),
        ("a FIFO named x.yaml", "a FIFO, not a regular file"),
        ("a symlink x.yaml to /dev/zero", "is not a ccmc robot or task file"),
        ("a directory named x.yaml", "a directory, not a regular file"),
        ("a 2 GB x.yaml", "larger than 1048576 bytes"),
        ("a missing x.yaml", "not found"),
    ],
)
def test_a_header_cannot_make_replay_read_a_file_that_is_not_a_ccmc_file(
    name: str, message: str, real: tuple[Path, dict, list], tmp_path: Path
) -> None:
    fifo = None
    target = tmp_path / "x.yaml"
    if name.startswith("/"):
        target = Path(name)
    elif "symlink" in name:
        target.symlink_to(name.split(" to ")[1])
    elif "FIFO" in name:
        os.mkfifo(target)
        fifo = target
    elif "directory" in name:
        target.mkdir()
    elif "2 GB" in name:
        with target.open("wb") as f:
            f.truncate(2 * 1024**3)  # sparse: no disk used
    path = _with_robot_path(real, tmp_path, str(target))
    with pytest.raises(SpecError) as info:
        _ends_within(10, lambda: replay(path), fifo)
    (issue,) = info.value.issues
    assert (issue.line, issue.field) == (1, "robot.files[0].path") and message in issue.message, issue
    assert "give the robot file with --robot" in issue.message
    result = runner.invoke(app, ["replay", str(path)])
    assert result.exit_code == 2 and PASSWD_FIRST_LINE not in result.output


def test_a_header_file_with_another_hash_is_not_read_into_an_error(
    real: tuple[Path, dict, list], tmp_path: Path
) -> None:
    """A .yaml file whose content the log's writer did not know is hashed, never parsed or shown."""
    secret = tmp_path / "secret.yaml"
    secret.write_text("password: hunter2\n")
    path = _with_robot_path(real, tmp_path, str(secret))
    with pytest.raises(ccmc.InputError, match=r"robot file .*secret.yaml changed since the run") as info:
        replay(path)
    assert "hunter2" not in str(info.value)
    result = runner.invoke(app, ["replay", str(path)])
    assert result.exit_code == 1 and "hunter2" not in result.output


def test_the_robot_files_must_be_the_extend_chain(real: tuple[Path, dict, list], tmp_path: Path) -> None:
    folder, header, steps = real
    distal = tmp_path / "plrcm-distal.yaml"
    shutil.copy(ROOT / "robots" / "plrcm-distal.yaml", distal)
    shutil.copy(ROOT / "robots" / "plrcm.yaml", tmp_path / "plrcm.yaml")
    digest = ccmc.steplog.file_hash(distal)
    path = _with_robot_path(real, tmp_path, str(distal), digest)  # lists distal only, not what it extends
    issue = _spec_issue(path)
    assert (
        issue.field == "robot.files" and "extends" in issue.message and "which the log does not list" in issue.message
    )
    bad = json.loads(json.dumps(header))  # lists a file it does not extend
    bad["robot"]["files"].append({"path": str(folder / "translate-gaze.yaml"), "sha256": "0" * 64})
    issue = _spec_issue(_forge(tmp_path / "more.jsonl", [bad, *steps]))
    assert issue.field == "robot.files[1].path" and "does not extend" in issue.message


def test_logged_paths_may_be_relative_to_the_log(real: tuple[Path, dict, list]) -> None:
    folder, header, steps = real
    moved = json.loads(json.dumps(header))
    for kind in ("robot", "task"):
        name = Path(moved[kind]["path"]).name
        moved[kind]["path"] = moved[kind]["files"][0]["path"] = name
    assert replay(_forge(folder / "relative.jsonl", [moved, *steps])).identical


# -- writing ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["/dev/full", "directory", "fifo"])
def test_a_log_cannot_be_written_to_a_special_file(name: str, real: tuple[Path, dict, list], tmp_path: Path) -> None:
    folder = real[0]
    robot, task = ccmc.load_robot(folder / "plrcm.yaml"), ccmc.load_task(folder / "translate-gaze.yaml")
    controller = ccmc.Controller(robot, task)
    target = Path("/dev/full") if name == "/dev/full" else tmp_path / "log.jsonl"
    if name == "directory":
        target.mkdir()
    elif name == "fifo":
        os.mkfifo(target)
    with pytest.raises(OutputError, match=f"cannot write the step log {target}: it exists and is not a regular"):
        _ends_within(10, lambda: StepLog(target, controller))
    args = ["simulate", str(folder / "translate-gaze.yaml"), "--robot", str(folder / "plrcm.yaml"), "--quiet"]
    result = runner.invoke(app, [*args, "--out", str(tmp_path / "run.csv"), "--steps", "3", "--log", str(target)])
    # the command line checks --log before the run (docs/cli.md: an output that cannot be written)
    assert result.exit_code == EXIT_IO and "cannot write" in result.output and str(target) in result.output, result.output


def test_a_full_disk_during_a_run_is_an_error_that_names_the_log(
    real: tuple[Path, dict, list], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = real[0]
    robot, task = ccmc.load_robot(folder / "plrcm.yaml"), ccmc.load_task(folder / "translate-gaze.yaml")
    controller = ccmc.Controller(robot, task)
    path = tmp_path / "full.jsonl"
    log = StepLog(path, controller)
    real_write, calls = os.write, []

    def full_after_three(fd: int, data: Any) -> int:
        calls.append(1)
        if len(calls) > 3:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_write(fd, data)

    monkeypatch.setattr(writer_module.os, "write", full_after_three)
    with pytest.raises(OutputError, match=f"cannot write the step log {path}: No space left on device"):
        simulate(robot, task, steps=5, controller=controller, on_step=log.on_step)
    monkeypatch.undo()
    log.close()  # the file is already closed: no closing record is written
    with pytest.raises(LogIntegrityError, match="no closing record after step 3"):
        replay(path)


@pytest.mark.slow
def test_a_killed_run_loses_no_step_it_logged(real: tuple[Path, dict, list], tmp_path: Path) -> None:
    """Each step is written when it is recorded: SIGKILL after step 7 leaves 7 whole step lines."""
    folder = real[0]
    path = tmp_path / "killed.jsonl"
    script = f"""
import os, signal, ccmc
from ccmc.steplog import StepLog
robot, task = ccmc.load_robot({str(folder / "plrcm.yaml")!r}), ccmc.load_task({str(folder / "translate-gaze.yaml")!r})
controller = ccmc.Controller(robot, task)
log = StepLog({str(path)!r}, controller)
for k in range(1, 8):
    log.record(k, robot.home, [1.0, 0, 0, 0, 0, 0], controller.step(robot.home, [1.0, 0, 0, 0, 0, 0]))
os.kill(os.getpid(), signal.SIGKILL)
"""
    done = subprocess.run([sys.executable, "-c", script], timeout=300, capture_output=True)
    assert done.returncode == -signal.SIGKILL, done.stderr.decode()
    with pytest.raises(LogIntegrityError, match=r"no closing record after step 7 .* crashed or was killed"):
        replay(path)
    report = replay(path, allow_unproven=True)
    assert report.steps == 7 and report.identical and not report.complete


def test_a_logged_wrong_input_is_kept_short_and_replays(real: tuple[Path, dict, list], tmp_path: Path) -> None:
    folder = real[0]
    robot, task = ccmc.load_robot(folder / "plrcm.yaml"), ccmc.load_task(folder / "translate-gaze.yaml")
    controller = ccmc.Controller(robot, task)

    class Hostile:
        def __repr__(self) -> str:
            raise RuntimeError("no repr")

    inputs: list[Any] = [np.zeros((3, 3)), np.zeros(5000), "x" * 100_000, Hostile(), "\ud800"]
    path = tmp_path / "wrong.jsonl"
    with StepLog(path, controller) as log:
        for k, q in enumerate(inputs, start=1):
            seen = "hostile" if isinstance(q, Hostile) else q  # (Robot.check_q shows the input's repr)
            log.record(k, q, [1.0, 0, 0, 0, 0, 0], controller.step(seen, [1.0, 0, 0, 0, 0, 0]))
    steps = _lines(path)[1:]
    assert [s["status"] for s in steps] == ["invalid-input"] * 5
    assert steps[3]["q"]["repr"].startswith("<Hostile instance") and len(steps[2]["q"]["repr"]) < 1024
    assert replay(path).identical


def test_the_first_step_may_be_step_0_and_prev_links_from_the_header(real: tuple[Path, dict, list]) -> None:
    _, header, steps = real
    text = _forge(real[0] / "zero.jsonl", [header, *[{**s, "step": s["step"] - 1} for s in steps]]).read_text()
    assert json.loads(text.splitlines()[0])["prev"] == GENESIS
    assert replay(real[0] / "zero.jsonl").identical


def test_a_log_never_overwrites_the_robot_or_task_file(real: tuple[Path, dict, list]) -> None:
    folder = real[0]
    robot, task = ccmc.load_robot(folder / "plrcm.yaml"), ccmc.load_task(folder / "translate-gaze.yaml")
    controller = ccmc.Controller(robot, task)
    before = (folder / "plrcm.yaml").read_bytes()
    with pytest.raises(OutputError, match="it is the run's robot or task file"):
        StepLog(folder / "plrcm.yaml", controller)
    assert (folder / "plrcm.yaml").read_bytes() == before


def test_a_log_dropped_without_close_is_incomplete(real: tuple[Path, dict, list], tmp_path: Path) -> None:
    folder = real[0]
    robot, task = ccmc.load_robot(folder / "plrcm.yaml"), ccmc.load_task(folder / "translate-gaze.yaml")
    controller = ccmc.Controller(robot, task)
    log = StepLog(tmp_path / "dropped.jsonl", controller)
    log.record(1, robot.home, [1.0, 0, 0, 0, 0, 0], controller.step(robot.home, [1.0, 0, 0, 0, 0, 0]))
    del log
    with pytest.raises(LogIntegrityError, match="no closing record after step 1"):
        replay(tmp_path / "dropped.jsonl")
