"""Every failure of a command is one line and a documented exit code (ccmc/cli/app.py, docs/cli.md).

The commands run against hostile paths (directories, a parent that is a file, FIFOs, devices,
/dev/full, unwritable folders, disk full), hostile values (unknown choices, negative, huge and
non-finite numbers, malformed vectors), closed pipes, encodings, Ctrl-C and bugs. Each test
checks: no traceback, exactly one ``error:`` line (or the located spec lines), the exit code
of the table, and no partial output file (no temporary file left, a previous file intact).

Most run in-process through the typer app (CliRunner: the same code path, fast); the cases
that need a real process (a closed pipe, SIGINT, a file size limit, a FIFO that could block)
run ``python -m ccmc.cli.main`` as subprocesses, started together in one fixture.
"""

from __future__ import annotations

import json
import math
import os
import re
import resource
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from shipped import ROOT
from typer.testing import CliRunner

import ccmc.reproduce  # imported before any test patches ccmc.simulate.simulate, which it imports
from ccmc.cli.app import (
    EXIT_CODES,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_IO,
    EXIT_OK,
    EXIT_SPEC,
    EXIT_USAGE,
    one_line,
    report,
)
from ccmc.cli.main import app
from ccmc.limits import MAX_SPEC_BYTES, MAX_STEPS
from ccmc.output import OutputError, Outputs, strict_json

TASK = ROOT / "tasks" / "translate-gaze.yaml"
ROBOT = ROOT / "robots" / "plrcm.yaml"
HOME = "0,0,0,0,0,0,0,0"
ROOT_USER = os.geteuid() == 0
runner = CliRunner()


# -- what every failure must look like -----------------------------------------------------------


def one_error(stderr: str) -> str:
    """The single ``error:`` line of ``stderr`` (and nothing else there, no traceback)."""
    assert "Traceback" not in stderr, stderr
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr
    return lines[0]


def spec_lines(stderr: str, path: str | Path) -> list[str]:
    """The located spec-error lines of ``stderr``: each ``path: ...`` or ``path:line:col: ...``."""
    assert "Traceback" not in stderr, stderr
    lines = stderr.splitlines()
    assert lines and all(line.startswith(f"{path}:") for line in lines), stderr
    return lines


def temporaries(folder: Path) -> list[Path]:
    """Temporary output files left under ``folder`` (there must be none after any command)."""
    return [p for p in folder.rglob(".*") if ".tmp" in p.name]


@dataclass
class Run:
    code: int
    stdout: str
    stderr: str


def ccmc(*args: str | Path, charset: str = "utf-8") -> Run:
    """Run a command in-process (CliRunner); an exception escaping the app fails the test."""
    result = CliRunner(charset=charset).invoke(app, [str(a) for a in args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise AssertionError(f"exception escaped the app: {result.exception!r}") from result.exception
    return Run(result.exit_code, result.stdout, result.stderr)


def simulate_args(out: Path, *extra: str | Path) -> list[str | Path]:
    return ["simulate", TASK, "--robot", ROBOT, "--out", out, "--steps", "3", *extra]


@pytest.fixture
def no_run(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make any simulation fail loudly: the test proves a target is checked before the run."""

    def refuse(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("the run started before its outputs were checked")

    monkeypatch.setattr("ccmc.simulate.simulate", refuse)
    monkeypatch.setattr("ccmc.reproduce.simulate", refuse)


@pytest.fixture
def unwritable_folder(tmp_path: Path) -> Iterator[Path]:
    """A folder in which no file can be created (chmod for a user; /proc for root)."""
    if ROOT_USER:
        yield Path("/proc")
        return
    folder = tmp_path / "locked"
    folder.mkdir()
    folder.chmod(0o500)
    yield folder
    folder.chmod(0o700)


@pytest.fixture
def fifo(tmp_path: Path) -> Path:
    path = tmp_path / "fifo"
    os.mkfifo(path)
    return path


# -- the table ----------------------------------------------------------------------------------


def test_exit_codes_are_distinct_and_documented() -> None:
    assert len(set(EXIT_CODES.values())) == len(EXIT_CODES)
    text = (ROOT / "docs" / "cli.md").read_text()
    rows = dict(re.findall(r"^\| (\d+) \| `(EXIT_\w+)` \|", text, flags=re.MULTILINE))
    assert {name: int(code) for code, name in rows.items()} == EXIT_CODES
    readme = (ROOT / "README.md").read_text()
    assert "docs/cli.md" in readme


@pytest.mark.parametrize(
    ("args", "code"),
    [
        # one line per command and class: the same error has the same code in every command
        (["fk", ROBOT, "--q", "0,0"], EXIT_USAGE),
        (["fk", ROOT / "nope.yaml", "--q", "0"], EXIT_SPEC),
        (["fk", ROBOT], EXIT_USAGE),
        (["schema", "--out", "/dev/full"], EXIT_IO),
        (["schema", "--bogus"], EXIT_USAGE),
        (["validate", ROOT / "nope.yaml"], EXIT_SPEC),
        (["validate", ROOT / "docs"], EXIT_USAGE),  # no *.yaml there: nothing to check
        (["simulate", ROOT / "nope.yaml", "--robot", ROBOT, "--out", "x.csv"], EXIT_SPEC),
        (["simulate", TASK, "--robot", ROBOT, "--out", "x.csv", "--mode", "open"], EXIT_USAGE),
        (["simulate", TASK, "--robot", ROBOT, "--out", "/dev/full/x.csv"], EXIT_IO),
        (["reproduce", "--out", "/dev/full/x"], EXIT_IO),
        (["reproduce", "--out", "x", "--steps", "0"], EXIT_USAGE),
        (["bench", "--task", ROOT / "nope.yaml"], EXIT_SPEC),
        (["bench", "--steps", "-1"], EXIT_USAGE),
    ],
)
def test_every_command_uses_the_table(
    args: list[str | Path], code: int, tmp_path: Path, no_run: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    run = ccmc(*args)
    assert run.code == code, run.stderr
    if args[0] == "validate" and code == EXIT_SPEC:  # its findings and their count are its output
        *findings, count = run.stdout.splitlines()
        spec_lines("\n".join(findings), args[1])
        assert count == "0 files checked, 0 with errors; 1 path could not be read"
        assert run.stderr == ""
        return
    assert run.stdout == ""
    if code == EXIT_SPEC:
        spec_lines(run.stderr, args[1] if args[0] in ("fk", "simulate") else args[2])
    else:
        one_error(run.stderr)
    assert not temporaries(tmp_path)


def test_a_spec_error_has_one_code_in_validate_and_simulate(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("command: gaze\nobjectives: 3\n")
    checked = ccmc("validate", bad, "-q")
    ran = ccmc("simulate", bad, "--robot", ROBOT, "--out", tmp_path / "r.csv")
    assert checked.code == ran.code == EXIT_SPEC
    assert checked.stdout.splitlines() == spec_lines(ran.stderr, bad)


# -- output paths -------------------------------------------------------------------------------


def _target(kind: str, tmp_path: Path, unwritable: Path, fifo: Path, name: str) -> Path:
    (tmp_path / "a-file").write_text("x")
    return {
        "directory": tmp_path,
        "parent is a file": tmp_path / "a-file" / name,
        "FIFO nobody reads": fifo,
        "unwritable folder": unwritable / name,
    }[kind]


@pytest.mark.parametrize("kind", ["directory", "parent is a file", "FIFO nobody reads", "unwritable folder"])
@pytest.mark.parametrize(("option", "name"), [("--out", "r.csv"), ("--log", "r.jsonl"), ("--plot", "r.png")])
def test_simulate_checks_every_output_before_the_run(
    option: str, name: str, kind: str, tmp_path: Path, unwritable_folder: Path, fifo: Path, no_run: None
) -> None:
    target = _target(kind, tmp_path, unwritable_folder, fifo, name)
    outs = {"--out": tmp_path / "run.csv", "--log": None, "--plot": None}
    outs[option] = target
    args: list[str | Path] = ["simulate", TASK, "--robot", ROBOT, "--out", outs["--out"] or "", "--steps", "3"]
    args += [item for opt in ("--log", "--plot") if outs[opt] is not None for item in (opt, outs[opt])]  # type: ignore[misc]
    run = ccmc(*args)
    assert run.code == EXIT_IO
    line = one_error(run.stderr)
    assert line.startswith(f"error: cannot write {option} {target}"), line
    assert not (tmp_path / "run.csv").exists() and not (tmp_path / "run.json").exists()
    assert not temporaries(tmp_path)


@pytest.mark.parametrize(("option", "name"), [("--out", "r.csv"), ("--log", "r.jsonl"), ("--plot", "r.png")])
def test_disk_full_keeps_the_previous_files(option: str, name: str, tmp_path: Path) -> None:
    # /dev/full accepts the open and refuses the write: the run is done, its files are not
    # written, and the previous run's files are left as they were
    out = tmp_path / "run.csv"
    out.write_text("the previous run\n")
    (tmp_path / "run.json").write_text("{}\n")
    extra = [] if option == "--out" else [option, "/dev/full"]
    run = ccmc(*simulate_args(Path("/dev/full") if option == "--out" else out, *extra))
    assert run.code == EXIT_IO
    why = "it exists and is not a regular file" if option == "--log" else "No space left on device"  # a log: refused
    assert one_error(run.stderr) == f"error: cannot write {option} /dev/full: {why}"
    assert out.read_text() == "the previous run\n" and (tmp_path / "run.json").read_text() == "{}\n"
    assert not temporaries(tmp_path)


def test_outputs_that_collide_or_replace_an_input(tmp_path: Path, no_run: None) -> None:
    out = tmp_path / "run.csv"
    cases = [
        (simulate_args(out, "--log", out), "error: --log {0} is also --out; give each output its own file"),
        (
            simulate_args(tmp_path / "run.json"),
            "error: --out {1}/run.json: the run's JSON sidecar would be the same file",
        ),
        (
            simulate_args(out, "--plot", tmp_path / "run.json"),
            "error: --plot {1}/run.json: cannot draw a '.json' image",
        ),
        (simulate_args(out, "--log", tmp_path / "run.json"), "error: --log {1}/run.json is also the --out sidecar"),
        (simulate_args(out, "--plot", tmp_path / "r.xyz"), "error: --plot {1}/r.xyz: cannot draw a '.xyz' image"),
    ]
    copy = tmp_path / "task.yaml"
    copy.write_text(TASK.read_text())
    cases.append(
        (
            ["simulate", copy, "--robot", ROBOT, "--out", copy],
            "error: --out {1}/task.yaml would replace the input file {1}/task.yaml",
        )
    )
    for args, message in cases:
        run = ccmc(*args)
        assert run.code == EXIT_USAGE, run.stderr
        assert one_error(run.stderr).startswith(message.format(out, tmp_path)), run.stderr
    assert copy.read_text() == TASK.read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["task.yaml"]


def test_a_symlinked_output_replaces_its_target_and_a_stream_gets_no_sidecar(tmp_path: Path) -> None:
    real = tmp_path / "real" / "run.csv"
    real.parent.mkdir()
    real.write_text("old\n")
    link = tmp_path / "link.csv"
    link.symlink_to(real)
    run = ccmc(*simulate_args(link))
    assert run.code == EXIT_OK, run.stderr
    assert link.is_symlink() and real.read_text().startswith("step,status,")
    assert not temporaries(tmp_path)
    sidecar = Path("/dev/null.json")
    existed = sidecar.exists()
    run = ccmc(*simulate_args(Path("/dev/null")))
    assert run.code == EXIT_OK and "wrote /dev/null\n" in run.stdout
    assert sidecar.exists() == existed  # never a regular file made in /dev


@pytest.mark.parametrize("kind", ["file", "parent is a file", "device", "unwritable folder"])
def test_schema_out(kind: str, tmp_path: Path, unwritable_folder: Path) -> None:
    (tmp_path / "a-file").write_text("x")
    target = {
        "file": tmp_path / "a-file",
        "parent is a file": tmp_path / "a-file" / "schemas",
        "device": Path("/dev/full"),
        "unwritable folder": unwritable_folder / "schemas",
    }[kind]
    run = ccmc("schema", "--out", target)
    assert run.code == EXIT_IO and run.stdout == ""
    assert one_error(run.stderr).startswith(f"error: cannot write into --out {target}")
    assert not temporaries(tmp_path)


@pytest.mark.parametrize("kind", ["file", "parent is a file", "device"])
def test_reproduce_checks_its_folder_before_the_runs(kind: str, tmp_path: Path, no_run: None) -> None:
    (tmp_path / "a-file").write_text("x")
    target = {"file": tmp_path / "a-file", "parent is a file": tmp_path / "a-file" / "x", "device": "/dev/full/x"}[kind]
    run = ccmc("reproduce", "--out", target, "--steps", "1", "--no-plot", "--root", ROOT)
    assert run.code == EXIT_IO
    assert one_error(run.stderr).startswith(f"error: cannot write into --out {target}: ")


# -- input paths --------------------------------------------------------------------------------


def _input(kind: str, tmp_path: Path) -> Path:
    if kind == "missing":
        return tmp_path / "missing.yaml"
    if kind == "directory":
        return tmp_path
    path = tmp_path / f"{kind.replace(' ', '-')}.yaml"
    if kind == "too big":
        with path.open("wb") as fh:
            fh.truncate(MAX_SPEC_BYTES + 1)
    elif kind == "not UTF-8":
        path.write_bytes(b"name: \xff\xfe\n")
    elif kind == "unreadable":
        if ROOT_USER:
            return Path("/proc/self/mem")  # a file root cannot read either
        path.write_text("name: x\n")
        path.chmod(0)
    return path


INPUT_KINDS = ["missing", "directory", "too big", "not UTF-8", "unreadable"]


@pytest.mark.parametrize("kind", INPUT_KINDS)
@pytest.mark.parametrize("where", ["simulate TASK", "simulate --robot", "fk ROBOT", "validate PATH", "bench --task"])
def test_input_files(where: str, kind: str, tmp_path: Path) -> None:
    (tmp_path / "in").mkdir()
    bad = _input(kind, tmp_path / "in")
    out = tmp_path / "out" / "run.csv"
    args: list[str | Path] = {
        "simulate TASK": ["simulate", bad, "--robot", ROBOT, "--out", out],
        "simulate --robot": ["simulate", TASK, "--robot", bad, "--out", out],
        "fk ROBOT": ["fk", bad, "--q", "0"],
        "validate PATH": ["validate", bad, "-q"],
        "bench --task": ["bench", "--task", bad, "--robot", "plrcm", "--steps", "1"],
    }[where]
    located = bad
    if where == "validate PATH" and kind == "directory":  # a directory is expanded to its files
        located = tmp_path / "in" / "broken.yaml"
        located.write_text("bad: [\n")
    run = ccmc(*args)
    assert run.code == EXIT_SPEC
    lines = spec_lines(run.stdout if where == "validate PATH" else run.stderr, located)
    assert len(lines) == 1
    assert not out.parent.exists()
    if kind == "not UTF-8" or kind == "too big":
        assert "\\xff" not in lines[0]  # the content of a file is never echoed


# -- values -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "option", "closest", "choices"),
    [
        (
            ["simulate", TASK, "--robot", ROBOT, "--out", "x.csv", "--mode", "closedloop"],
            "--mode",
            "closed-loop",
            "incremental, closed-loop",
        ),
        (
            ["simulate", TASK, "--robot", ROBOT, "--out", "x.csv", "--controller", "pinv2"],
            "--controller",
            "pinv",
            "ccmc, pinv",
        ),
        (
            ["simulate", TASK, "--robot", ROBOT, "--out", "x.csv", "--backend", "clarabl"],
            "--backend",
            "clarabel",
            "cvxpy, clarabel, daqp",
        ),
        (["reproduce", "--out", "x", "--backend", "daq"], "--backend", "daqp", "cvxpy, clarabel, daqp"),
        (["bench", "--backend", "cvxp"], "--backend", "cvxpy", "cvxpy, clarabel, daqp, all"),
        (["bench", "--task", "translate-gaz"], "--task", "translate-gaze", "aim-laser"),
        (["bench", "--robot", "plrcm-dital"], "--robot", "plrcm-distal", "panda-laparoscope"),
    ],
)
def test_every_choice_says_did_you_mean_and_lists_the_choices(
    args: list[str | Path],
    option: str,
    closest: str,
    choices: str,
    tmp_path: Path,
    no_run: None,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    run = ccmc(*args)
    assert run.code == EXIT_USAGE
    line = one_error(run.stderr)
    assert line.startswith(f"error: {option} '{args[-1]}' does not exist (did you mean '{closest}'?); choices: ")
    assert choices in line
    assert list(tmp_path.iterdir()) == []


HOSTILE_COUNTS = ["-3", "0", "1" + "0" * 400, "nan", "1e3", "", "2.5", str(MAX_STEPS + 1)]


@pytest.mark.parametrize("value", HOSTILE_COUNTS)
@pytest.mark.parametrize("command", ["simulate", "reproduce", "bench"])
def test_hostile_step_counts(command: str, value: str, tmp_path: Path, no_run: None) -> None:
    args: list[str | Path] = {
        "simulate": ["simulate", TASK, "--robot", ROBOT, "--out", tmp_path / "r.csv"],
        "reproduce": ["reproduce", "--out", tmp_path / "runs", "--root", ROOT],
        "bench": ["bench"],
    }[command]
    run = ccmc(*args, "--steps", value)
    assert run.code == EXIT_USAGE
    line = one_error(run.stderr)
    assert "--steps" in line and len(line) < 300, line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("nan,0,0,0,0,0", "--command: x is 'nan', not a finite number; "),
        ("0,0,0,inf,0,0", "--command: rx is 'inf', not a finite number; "),
        ("0,0,1e400,0,0,0", "--command: z is '1e400', not a finite number; "),
        ("1,0,0,0,0,x", "--command: rz is 'x', not a number; "),
        ("1,2,3", "--command needs 6 numbers, got 3; "),
        ("1,0,0,0,0,0,0", "--command needs 6 numbers, got 7; "),
        ("," * 100_000, "--command has more than 4096 values; "),
        ("1;0;0;0;0;0", "--command: x is '1;0;0;0;0;0', not a number; "),
    ],
)
def test_command_vectors_name_the_bad_value(value: str, message: str, tmp_path: Path, no_run: None) -> None:
    run = ccmc(*simulate_args(tmp_path / "r.csv", "--command", value))
    assert run.code == EXIT_USAGE
    expected = "give 6 comma-separated numbers x,y,z,rx,ry,rz (mm, rad), e.g. 1,0,0,0,0,0"
    assert one_error(run.stderr) == f"error: {message}{expected}"


def test_the_library_names_the_bad_command_value_too() -> None:
    from ccmc import load_task
    from ccmc.errors import InputError
    from ccmc.simulate import command_profile

    task = load_task(TASK)
    with pytest.raises(InputError, match=r"; rx is nan$"):
        command_profile(task, 3, [0, 0, 0, math.nan, 0, 0])
    with pytest.raises(InputError, match=r"; step 2: y is inf$"):
        command_profile(task, 2, [[0] * 6, [0, math.inf, 0, 0, 0, 0]])
    with pytest.raises(InputError, match=r"shape \(3,\)"):
        command_profile(task, 2, [1, 2, 3])
    with pytest.raises(InputError, match=r"steps must be at most 100000 .*, got more than 10\^18"):
        command_profile(task, 10**400)
    with pytest.raises(InputError, match=r"steps must be a whole number, got float"):
        command_profile(task, 2.5)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "args",
    [
        ["simulate", TASK, "--out", "x.csv"],  # a missing option
        ["simulate", "--robot", ROBOT, "--out", "x.csv"],  # a missing argument
        ["simulate", TASK, "--robot", ROBOT, "--out", "x.csv", "--stepz", "3"],
        ["fk", ROBOT, "--q", HOME, "--json=yes"],
        ["simulat"],
        ["schema", "extra"],
    ],
)
def test_command_line_errors_are_one_line(
    args: list[str | Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    run = ccmc(*args)
    assert run.code == EXIT_USAGE
    line = one_error(run.stderr)
    assert re.search(r" \(see 'ccmc( \w+)? --help'\)$", line) or line.endswith("does not take a value."), line
    assert list(tmp_path.iterdir()) == []


def test_error_lines_are_printable_and_bounded() -> None:
    assert one_line("a\nb\x1b[31m\r") == "a\\nb\\x1b[31m\\r"
    assert one_line("x\udcff") == "x\\udcff"  # a file name that is not UTF-8
    assert len(one_line("y" * 10**6)) <= 2000
    run = ccmc(*simulate_args(Path("x.csv"), "--mode", "a\nb" + "z" * 10**5))
    line = one_error(run.stderr)
    assert line.startswith("error: --mode 'a\\nbzzz") and len(line) < 300


# -- streams, signals, bugs ---------------------------------------------------------------------


def test_an_output_encoding_that_cannot_say_a_name(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    robot = tmp_path / "robot.yaml"
    robot.write_text(ROBOT.read_text().replace("name: plrcm", "name: plrcm-\u00f6", 1))
    run = ccmc("simulate", TASK, "--robot", robot, "--out", tmp_path / "r.csv", "--steps", "2", charset="ascii")
    assert run.code == EXIT_OK and run.stderr == ""  # the text is escaped or replaced, never a failure
    # an encoder that refuses anyway (a stream ccmc did not set up) is one line and EXIT_IO
    problem = UnicodeEncodeError("ascii", "plrcm-\u00f6", 6, 7, "ordinal not in range(128)")
    assert report(problem) == EXIT_IO
    assert one_error(capsys.readouterr().err) == (
        "error: cannot write 'ö' in the output's encoding (ascii); set PYTHONIOENCODING=utf-8 or a UTF-8 locale"
    )


def test_an_internal_error_is_one_line_and_debug_shows_the_traceback(monkeypatch: pytest.MonkeyPatch) -> None:
    def bug(*args: Any, **kwargs: Any) -> None:
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr("ccmc.cli.fk.format_row", bug)
    run = ccmc("fk", ROBOT, "--q", HOME)
    assert run.code == EXIT_INTERNAL
    assert one_error(run.stderr) == (
        "error: internal error: ZeroDivisionError: float division by zero (please report; CCMC_DEBUG=1 shows the traceback)"
    )
    monkeypatch.setenv("CCMC_DEBUG", "1")
    run = ccmc("fk", ROBOT, "--q", HOME)
    assert run.code == EXIT_INTERNAL
    assert run.stderr.startswith("Traceback (most recent call last):") and "ZeroDivisionError" in run.stderr
    assert (
        run.stderr.splitlines()[-1]
        == "error: internal error: ZeroDivisionError: float division by zero (please report)"
    )


def test_ctrl_c_during_a_run_leaves_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from ccmc import simulate as module

    real = module.simulate

    def interrupted(*args: Any, **kwargs: Any) -> Any:
        def on_step(step: int, *rest: Any) -> None:
            if step == 2:
                raise KeyboardInterrupt

        return real(*args, **{**kwargs, "on_step": on_step})

    monkeypatch.setattr(module, "simulate", interrupted)
    out = tmp_path / "run.csv"
    run = ccmc(*simulate_args(out, "--log", tmp_path / "run.jsonl", "--plot", tmp_path / "run.png"))
    assert run.code == EXIT_INTERRUPTED
    assert one_error(run.stderr) == "error: interrupted"
    assert list(tmp_path.iterdir()) == []


def test_strict_json() -> None:
    assert strict_json({"a": [math.nan, math.inf, -math.inf, 1.5]}, indent=None) == '{"a": [null, null, null, 1.5]}'
    assert strict_json({"name": "\u00f6"}, indent=None) == '{"name": "\\u00f6"}'
    run = ccmc("schema")
    json.loads(run.stdout, parse_constant=lambda token: pytest.fail(f"not JSON: {token}"))


def test_outputs_class_keeps_targets_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "a.txt"
    target.write_text("good")
    with pytest.raises(RuntimeError), Outputs() as outs:
        outs.add(target)
        outs.write_text(target, "half")
        raise RuntimeError("stop before the commit")
    assert target.read_text() == "good" and not temporaries(tmp_path)
    with Outputs() as outs:
        outs.add(target)
        outs.write_text(target, "new")
        assert target.read_text() == "good"  # nothing is visible before the commit
        outs.commit()
    assert target.read_text() == "new" and not temporaries(tmp_path)
    target.chmod(0o640)
    with Outputs() as outs:
        outs.write_text(target, "newer")
        outs.commit()
    assert target.stat().st_mode & 0o777 == 0o640  # the replaced file's permissions
    with pytest.raises(OutputError, match="it is a directory"), Outputs() as outs:
        outs.add(tmp_path)


@contextmanager
def file_size_limit(size: int) -> Iterator[None]:
    """Writes past ``size`` bytes fail as on a full disk (EFBIG, RLIMIT_FSIZE), in this process."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    previous = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (size, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        signal.signal(signal.SIGXFSZ, previous)


@contextmanager
def within(seconds: int) -> Iterator[None]:
    """Fail (instead of hanging the suite) if the block blocks on a FIFO or reads without end."""

    def expire(signum: int, frame: Any) -> None:
        raise TimeoutError(f"blocked for {seconds} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


@pytest.fixture(scope="module")
def warm(tmp_path_factory: pytest.TempPathFactory) -> None:
    """One run first, so that numba has nothing to compile (or cache) under a file size limit."""
    folder = tmp_path_factory.mktemp("warm")
    assert ccmc(*simulate_args(folder / "w.csv", "--plot", folder / "w.png")).code == EXIT_OK


@pytest.mark.parametrize("option", ["--out", "--log", "--plot"])
def test_a_full_disk_keeps_the_previous_files(option: str, tmp_path: Path, warm: None) -> None:
    previous = {"run.csv": "a good run\n", "run.json": "{}\n", "run.jsonl": "{}\n", "run.png": "png\n"}
    for name, text in previous.items():
        (tmp_path / name).write_text(text)
    args = simulate_args(tmp_path / "run.csv", "--steps", "40")
    if option != "--out":
        args += [option, tmp_path / ("run.jsonl" if option == "--log" else "run.png")]
    # the CSV of 40 steps is 17 KB, the log 30 KB, the plot 60 KB: each fails past its limit
    with file_size_limit({"--out": 8000, "--log": 20000, "--plot": 30000}[option]):
        run = ccmc(*args)
    assert run.code == EXIT_IO
    assert (
        one_error(run.stderr)
        == f"error: cannot write {option} {args[-1] if option != '--out' else tmp_path / 'run.csv'}: File too large"
    )
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == previous
    assert not temporaries(tmp_path)


def test_a_full_disk_while_writing_schemas_or_a_reproduction(tmp_path: Path, warm: None) -> None:
    (tmp_path / "schemas").mkdir()
    (tmp_path / "schemas" / "task.schema.json").write_text("{}\n")
    with file_size_limit(3000):
        run = ccmc("schema", "--out", tmp_path / "schemas")
    assert run.code == EXIT_IO and run.stdout == ""
    assert one_error(run.stderr).endswith(".schema.json: File too large")
    assert [p.name for p in (tmp_path / "schemas").iterdir()] == ["task.schema.json"]
    assert (tmp_path / "schemas" / "task.schema.json").read_text() == "{}\n"
    # reproduce: its report is the largest file, written last: none of the 44 files appears
    with file_size_limit(5000):
        run = ccmc("reproduce", "--out", tmp_path / "runs", "--steps", "1", "--no-plot", "--root", ROOT, "-q")
    assert run.code == EXIT_IO
    assert one_error(run.stderr) == f"error: cannot write report.md {tmp_path / 'runs' / 'report.md'}: File too large"
    assert [p for p in (tmp_path / "runs").rglob("*") if p.is_file()] == []


@pytest.mark.parametrize(
    "args",
    [
        ["validate", "-q", "{fifo}", "/dev/zero", "/dev/stdin"],
        ["simulate", "{fifo}", "--robot", ROBOT, "--out", "x.csv"],
        ["simulate", TASK, "--robot", "/dev/zero", "--out", "x.csv"],
        ["fk", "{fifo}", "--q", "0"],
        ["fk", "/dev/urandom", "--q", "0"],
        ["bench", "--task", "{fifo}"],
        ["validate", "-q", TASK, "--robot", "{fifo}"],
    ],
)
def test_fifos_and_devices_are_refused_unopened(
    args: list[str | Path], fifo: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    with within(20):
        run = ccmc(*[str(a).replace("{fifo}", str(fifo)) for a in args])
    assert run.code == EXIT_SPEC
    lines = (run.stdout if args[0] == "validate" else run.stderr).splitlines()
    assert lines and all(re.fullmatch(r"\S+: is a (FIFO|device), not a regular file; give a file", ln) for ln in lines)
    assert not (tmp_path / "x.csv").exists()


# -- in real processes --------------------------------------------------------------------------


@dataclass
class Scenario:
    args: list[str]
    env: dict[str, str] = field(default_factory=dict)
    closed_stdout: bool = False
    process: subprocess.Popen[str] | None = None
    result: Run | None = None


@pytest.fixture(scope="module")
def processes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Scenario, Path]]:
    """The subprocess cases, started together (a few seconds of start-up each) and awaited."""
    folder = tmp_path_factory.mktemp("processes")
    (folder / "broken.yaml").write_text("bad: [\n")
    (folder / "uni.yaml").write_text(ROBOT.read_text().replace("name: plrcm", "name: plrcm-\u00f6", 1))
    bug = "import ccmc.cli.fk as m; m.format_row = lambda *a: 1 / 0; from ccmc.cli.main import main; main()"
    scenarios = {
        "closed stdout fk --json": Scenario(["fk", str(ROBOT), "--q", HOME, "--json"], closed_stdout=True),
        "closed stdout schema": Scenario(["schema"], closed_stdout=True),
        "closed stdout validate": Scenario(["validate", str(folder / "broken.yaml"), "-q"], closed_stdout=True),
        "ascii output": Scenario(
            [
                "simulate",
                str(TASK),
                "--robot",
                str(folder / "uni.yaml"),
                "--steps",
                "2",
                "--out",
                str(folder / "u.csv"),
            ],
            env={"PYTHONIOENCODING": "ascii", "LC_ALL": "C"},
        ),
        "internal error": Scenario(["-c", bug, "fk", str(ROBOT), "--q", HOME]),
    }
    for scenario in scenarios.values():
        prefix = [] if scenario.args[0] == "-c" else ["-m", "ccmc.cli.main"]
        write_end = None
        if scenario.closed_stdout:
            read_end, write_end = os.pipe()
            os.close(read_end)  # nobody will read: the first write fails with EPIPE
        scenario.process = subprocess.Popen(
            [sys.executable, *prefix, *scenario.args],
            cwd=folder,
            stdin=subprocess.DEVNULL,
            stdout=write_end if write_end is not None else subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, **scenario.env},
        )
        if write_end is not None:
            os.close(write_end)
    for scenario in scenarios.values():
        assert scenario.process is not None
        try:
            out, err = scenario.process.communicate(timeout=300)
        except subprocess.TimeoutExpired:
            scenario.process.kill()
            out, err = scenario.process.communicate()
            err += "\n(timed out: killed)"
        scenario.result = Run(scenario.process.returncode, out or "", err)
    return {name: (s, folder) for name, s in scenarios.items()}


def _result(processes: dict[str, tuple[Scenario, Path]], name: str) -> tuple[Run, Path]:
    scenario, folder = processes[name]
    assert scenario.result is not None
    return scenario.result, folder


@pytest.mark.slow
@pytest.mark.parametrize("name", ["closed stdout fk --json", "closed stdout schema", "closed stdout validate"])
def test_a_closed_stdout_pipe(processes: dict[str, tuple[Scenario, Path]], name: str) -> None:
    # validate's findings are its output: the pipe fails before the file's error is reported
    run, _ = _result(processes, name)
    assert run.code == EXIT_IO
    assert one_error(run.stderr) == "error: cannot write to standard output: the reading end of the pipe was closed"


@pytest.mark.slow
def test_an_ascii_terminal_gets_the_run_and_escapes(processes: dict[str, tuple[Scenario, Path]]) -> None:
    run, folder = _result(processes, "ascii output")
    assert run.code == EXIT_OK, run.stderr
    assert "translate-gaze on plrcm-" in run.stdout and run.stderr == ""
    assert json.loads((folder / "u.json").read_text())["robot"] == "plrcm-\u00f6"


@pytest.mark.slow
def test_an_internal_error_in_a_real_process(processes: dict[str, tuple[Scenario, Path]]) -> None:
    run, _ = _result(processes, "internal error")
    assert run.code == EXIT_INTERNAL
    assert one_error(run.stderr) == (
        "error: internal error: ZeroDivisionError: division by zero (please report; CCMC_DEBUG=1 shows the traceback)"
    )


@pytest.mark.slow
def test_sigint_during_a_run(tmp_path: Path) -> None:
    out = tmp_path / "run.csv"
    args = ["simulate", str(TASK), "--robot", str(ROBOT), "--out", str(out), "--steps", str(MAX_STEPS)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "ccmc.cli.main", *args, "--controller", "pinv", "-q"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while not temporaries(tmp_path) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)  # the outputs are opened (checked) just before the run starts
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == EXIT_INTERRUPTED
    assert one_error(err) == "error: interrupted"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_a_sample_of_the_hostile_campaign() -> None:
    # benchmarks/cli_hostile.py: random hostile command lines for every command; a sample here
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import cli_hostile
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    tally = cli_hostile.campaign(150, seed_value=7)
    assert sum(tally.cases.values()) == 150 and len(tally.cases) == 6
    assert tally.failures == []
    assert {EXIT_OK, EXIT_USAGE, EXIT_SPEC, EXIT_IO} <= set(tally.codes)
