"""Hostile command lines for every command of ccmc/cli that reads or writes files (a campaign).

Each case is one random command line: ``fk``, ``simulate``, ``schema``, ``validate``,
``bench`` and ``reproduce`` with paths drawn from hostile classes (missing, a directory, a
parent that is a file, a FIFO nobody reads or writes, /dev/full, /dev/zero, /dev/null, an
unwritable folder, a dangling or looping symlink, names with control characters, bytes that
are not UTF-8, 300-character names), numbers (negative, 0, nan, inf, 1e400, 400 digits,
Arabic digits, hex), vectors (wrong lengths, non-finite or non-numeric entries) and choices
(near misses, unicode, 10 kB strings). A case passes when the command exits with a code of
the table (docs/cli.md) other than EXIT_INTERNAL, prints no traceback, reports a failure as
exactly one ``error:`` line or located spec lines, and leaves no temporary file and no
partial output (a previous good output file is either intact or replaced by a whole run).

    .venv/bin/python benchmarks/cli_hostile.py --cases 10000 --seed 1

prints the cases run per command and per exit code, the failures found (with their command
line), the slowest case and the peak memory. Exit status 1 when a case failed. The test
suite runs a seeded sample (tests/test_cli_errors.py::test_a_sample_of_the_hostile_campaign).
"""

from __future__ import annotations

import argparse
import os
import random
import resource
import shutil
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TASK = ROOT / "tasks" / "translate-gaze.yaml"
ROBOT = ROOT / "robots" / "plrcm.yaml"
GOOD = "a good previous run\n"

NUMBERS = [
    "-3",
    "0",
    "1",
    "2",
    "3",
    "nan",
    "inf",
    "-inf",
    "1e400",
    "1" + "0" * 400,
    "",
    " ",
    "2.5",
    "1e3",
    "0x10",
    "٣",
    "1_0",
    "9" * 5000,
]
TOKENS = [
    "0",
    "1",
    "-1",
    "0.5",
    "nan",
    "inf",
    "-inf",
    "1e400",
    "1e-400",
    "x",
    "",
    "  ",
    "١",
    "1;2",
    "0" * 500,
    "+",
    "--1",
]
CHOICES = {
    "--mode": ["incremental", "closed-loop", "closedloop", "Incremental", "", "incremental\n", "é" * 3, "x" * 10_000],
    "--controller": ["ccmc", "pinv", "pinv2", "CCMC", "", "\x1b[31m"],
    "--backend": ["clarabel", "cvxpy", "daqp", "clarabl", "all", "", "ümlaut", "-" * 200],
    "--frame": ["gaze", "tool", "gaez", "", "joints", "\udcff"],
}


@dataclass
class Tally:
    cases: Counter[str] = field(default_factory=Counter)
    codes: Counter[int] = field(default_factory=Counter)
    failures: list[tuple[str, list[str]]] = field(default_factory=list)
    slowest: tuple[float, list[str]] = (0.0, [])


class Scratch:
    """A folder of hostile path targets, rebuilt for every case (some cases write into it)."""

    def __init__(self, base: Path) -> None:
        self.base = base

    def reset(self) -> Path:
        d = self.base / "case"
        if d.exists():
            for p in d.rglob("*"):
                if p.is_dir() and not p.is_symlink():
                    p.chmod(0o700)
            shutil.rmtree(d)
        d.mkdir()
        (d / "a-file").write_text("x")
        (d / "good.csv").write_text(GOOD)
        (d / "dir").mkdir()
        (d / "dir" / "bad.yaml").write_text("bad: [\n")
        os.mkfifo(d / "fifo")
        (d / "dangling").symlink_to(d / "nowhere" / "x.csv")
        (d / "loop").symlink_to(d / "loop")
        (d / "locked").mkdir()
        (d / "locked").chmod(0o500)
        (d / "not-utf8.yaml").write_bytes(b"name: \xff\xfe\n")
        (d / "robot.yaml").write_text(ROBOT.read_text())
        return d

    def output(self, rng: random.Random, d: Path, suffix: str) -> str:
        choices = [
            str(d / f"out{suffix}"),
            str(d / "good.csv") if suffix == ".csv" else str(d / f"good{suffix}"),
            str(d / "dir"),
            str(d / "a-file" / f"x{suffix}"),
            str(d / "fifo"),
            "/dev/full",
            "/dev/null",
            "/dev/full/x",
            str(d / "locked" / f"x{suffix}") if os.geteuid() != 0 else f"/proc/x{suffix}",
            str(d / "dangling"),
            str(d / "loop"),
            str(d / f"new\n\x1b[2J{suffix}"),
            os.fsdecode(bytes(d / "x") + b"\xff" + suffix.encode()),
            str(d / ("n" * 300 + suffix)),
            str(d / "deep" / "er" / f"x{suffix}"),
            str(TASK),
            "",
        ]
        return rng.choice(choices)

    def input(self, rng: random.Random, d: Path, good: Path) -> str:
        return rng.choice(
            [
                str(good),
                str(good),
                str(good),
                str(d / "missing.yaml"),
                str(d / "dir"),
                str(d / "fifo"),
                "/dev/zero",
                "/dev/null",
                str(d / "a-file" / "x.yaml"),
                str(d / "not-utf8.yaml"),
                str(d / "loop"),
                str(d / "dir" / "bad.yaml"),
                "/etc/passwd",
                os.fsdecode(b"\xff.yaml"),
            ]
        )


def _vector(rng: random.Random, n: int) -> str:
    if rng.random() < 0.3:
        return ",".join(rng.choice(["0", "1", "0.5"]) for _ in range(n))
    size = rng.choice([0, 1, n - 1, n, n, n + 1, 5000])
    return ",".join(rng.choice(TOKENS) for _ in range(size))


def _choice(rng: random.Random, option: str) -> str:
    return rng.choice(CHOICES[option])


def command_line(rng: random.Random, scratch: Scratch, d: Path) -> tuple[str, list[str]]:
    """One random hostile command line (the command's name, its arguments)."""
    kind = rng.choice(["fk", "simulate", "simulate", "simulate", "schema", "validate", "bench", "reproduce"])
    if kind == "fk":
        args = ["fk", scratch.input(rng, d, ROBOT), "--q", _vector(rng, 8)]
        if rng.random() < 0.3:
            args += ["--frame", _choice(rng, "--frame")]
        if rng.random() < 0.5:
            args.append("--json")
        return kind, args
    if kind == "simulate":
        args = ["simulate", scratch.input(rng, d, TASK), "--robot", scratch.input(rng, d, d / "robot.yaml")]
        args += ["--out", scratch.output(rng, d, ".csv")]
        args += ["--steps", rng.choice([*NUMBERS, *["1", "2", "3"] * 3])]  # valid ones are at most 10 steps
        if rng.random() < 0.4:
            args += ["--command", _vector(rng, 6)]
        for option in ("--mode", "--controller", "--backend"):
            if rng.random() < 0.3:
                args += [option, _choice(rng, option)]
        if rng.random() < 0.3:
            args += ["--log", scratch.output(rng, d, ".jsonl")]
        if rng.random() < 0.15:
            args += ["--plot", scratch.output(rng, d, rng.choice([".png", ".svg", ".xyz", ""]))]
        if rng.random() < 0.1:
            args += ["--plot-frame", _choice(rng, "--frame")]
        return kind, [*args, "-q"]
    if kind == "schema":
        return kind, ["schema", "--out", scratch.output(rng, d, "")] if rng.random() < 0.8 else ["schema"]
    if kind == "validate":
        paths = [scratch.input(rng, d, rng.choice([TASK, ROBOT])) for _ in range(rng.randint(1, 3))]
        robot = ["--robot", scratch.input(rng, d, ROBOT)] if rng.random() < 0.4 else []
        return kind, ["validate", *paths, *robot, "-q"]
    if kind == "bench":  # always one bad value: a valid command line would time a full table
        bad = rng.choice(["--steps", "--backend", "--task", "--robot"])
        args = ["bench"]
        args += ["--steps", rng.choice(["-3", "0", "nan", "1e400", "1" + "0" * 400, ""])] if bad == "--steps" else []
        args += ["--backend", rng.choice(["clarabl", "", "x" * 5000, "\x00"])] if bad == "--backend" else []
        args += ["--task", scratch.input(rng, d, Path("translate-gaz"))] if bad == "--task" else []
        args += (
            ["--robot", rng.choice(["plrcn", str(d / "fifo"), "/dev/zero", str(d / "dir")])] if bad == "--robot" else []
        )
        return kind, args
    bad_steps = rng.choice(["-3", "0", "nan", "1e400", "1" + "0" * 400, "", "٣٣"])
    out = scratch.output(rng, d, "")
    return kind, ["reproduce", "--out", out, "--steps", bad_steps, "--no-plot", "--root", str(ROOT)]


def check(
    args: list[str], d: Path, invoke: Callable[[list[str]], tuple[int, str, str, BaseException | None]]
) -> tuple[int, str]:
    """Run one case; (exit code, '' or what is wrong)."""
    from ccmc.cli.app import EXIT_CODES, EXIT_INTERNAL, EXIT_OK

    code, out, err, exc = invoke(args)
    if exc is not None and not isinstance(exc, SystemExit):
        return -1, f"exception escaped: {exc!r}"
    if "Traceback" in err or "Traceback" in out:
        return code, "a traceback"
    if code not in EXIT_CODES.values():
        return code, f"exit code {code} is not in the table"
    if code == EXIT_INTERNAL:
        return code, f"internal error: {err.strip()}"
    if code != EXIT_OK:
        lines = err.splitlines()
        report = out.splitlines() if args[0] == "validate" and not lines else lines
        errors = [ln for ln in report if ln.startswith("error: ")]
        located = [ln for ln in report if not ln.startswith("error: ")]
        if not report or (errors and (len(errors) != 1 or located)):
            return code, f"not one error line: {err!r}"
    left = [p for p in d.rglob(".*") if ".tmp" in p.name]
    if left:
        return code, f"temporary files left: {left}"
    good = (d / "good.csv").read_text()
    if good != GOOD and not good.startswith("step,status,"):
        return code, "good.csv is neither the previous file nor a whole run"
    return code, ""


def campaign(cases: int, seed_value: int, progress: Callable[[str], None] | None = None) -> Tally:
    """Run ``cases`` random hostile command lines in this process (through the typer app)."""
    from typer.testing import CliRunner

    from ccmc.cli.main import app

    runner = CliRunner()

    def invoke(args: list[str]) -> tuple[int, str, str, BaseException | None]:
        result = runner.invoke(app, args)
        return result.exit_code, result.stdout, result.stderr, result.exception

    rng = random.Random(seed_value)
    tally = Tally()
    here = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="ccmc-hostile-") as base:
        scratch = Scratch(Path(base))
        try:
            for i in range(cases):
                d = scratch.reset()
                os.chdir(d)
                kind, args = command_line(rng, scratch, d)
                start = time.perf_counter()
                code, problem = check(args, d, invoke)
                took = time.perf_counter() - start
                tally.cases[kind] += 1
                tally.codes[code] += 1
                if took > tally.slowest[0]:
                    tally.slowest = (took, args)
                if problem:
                    tally.failures.append((problem, args))
                if progress and (i + 1) % 500 == 0:
                    progress(f"{i + 1} cases, {len(tally.failures)} failures")
        finally:
            os.chdir(here)
            scratch.reset()
    return tally


def _short(args: list[str]) -> str:
    return " ".join(a if len(a) <= 60 else a[:40] + f"...({len(a)} chars)" for a in map(repr, args))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=1)
    opts = parser.parse_args()
    start = time.perf_counter()
    tally = campaign(opts.cases, opts.seed, progress=lambda s: print(s, file=sys.stderr))
    wall = time.perf_counter() - start
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"{sum(tally.cases.values())} cases in {wall:.0f} s (seed {opts.seed})")
    print("per command: " + ", ".join(f"{k} {v}" for k, v in sorted(tally.cases.items())))
    print("per exit code: " + ", ".join(f"{k}: {v}" for k, v in sorted(tally.codes.items())))
    print(f"failures: {len(tally.failures)}")
    for problem, args in tally.failures[:20]:
        print(f"  {problem}: ccmc {_short(args)}")
    print(f"slowest case: {tally.slowest[0]:.2f} s: ccmc {_short(tally.slowest[1])}")
    print(f"peak memory (max RSS): {peak_mb:.0f} MB")
    return 1 if tally.failures else 0


if __name__ == "__main__":
    sys.exit(main())
