"""Benchmark: how long the quick ccmc commands take, against a bare Python that imports the CLI stack.

Run from the repository root::

    python benchmarks/cli_startup.py [--runs 9]

Each round runs, one after the other, the baseline ``python -c "import pydantic, yaml, typer"``
and each command below as a fresh process (the ``ccmc`` script of this interpreter's
environment); the figures are medians over ``--runs`` rounds and their ratios to the
baseline's medians measured in the same rounds, so machine load affects both alike: wall
time, and CPU time (user + system), which varies less on a busy machine. One run of each
command comes first, untimed, and the commands run with bytecode caching on (``ENV``) and
ccmc's cache (ccmc/cache.py) in a fresh folder of this run, so that the timed ``validate
robots tasks`` and ``schema`` runs reuse the untimed run's answer, as a user's second run does.

The target: ``ccmc --help``, ``ccmc schema`` and ``ccmc validate robots tasks`` each at most 3x
the baseline. Also reported (no target): ``schema --no-cache`` (generated from the models) and
``validate --no-cache`` (every file checked, as in the first run on new files) of the shipped
files, of them without the two tasks with a mesh region (ccmc reads a mesh with its own
reader, importing neither trimesh nor coal), and with ``--robot``; and whether a command
imported cvxpy, scipy, numba, trimesh or coal (``-X importtime`` on one extra run). A script,
not a timed test; ``tests/test_first_hour.py``
checks that ``--help`` imports none of them.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = Path(sys.executable).with_name("ccmc")
BASELINE = [sys.executable, "-c", "import pydantic, yaml, typer"]
MESH_TASKS = ("envelope-organ.yaml", "envelope-cavity.yaml")
"""The shipped tasks with a mesh region: validating them reads and checks the mesh file."""
NO_MESH = sorted(f"tasks/{p.name}" for p in (ROOT / "tasks").glob("*.yaml") if p.name not in MESH_TASKS)
COMMANDS: dict[str, list[str]] = {
    "ccmc --help": ["--help"],
    "ccmc schema": ["schema"],
    "ccmc schema --no-cache": ["schema", "--no-cache"],
    "ccmc validate robots tasks": ["validate", "robots", "tasks"],
    "ccmc validate --no-cache robots tasks": ["validate", "--no-cache", "robots", "tasks"],
    "ccmc validate --no-cache robots <the tasks without a mesh region>": ["validate", "--no-cache", "robots", *NO_MESH],
    "ccmc validate --no-cache --robot robots/panda-laparoscope.yaml tasks": [
        "validate", "--no-cache", "--robot", "robots/panda-laparoscope.yaml", "tasks"
    ],
}
TARGETS = ("ccmc --help", "ccmc schema", "ccmc validate robots tasks")
TARGET_RATIO = 3.0
HEAVY = ("cvxpy", "scipy", "numba", "trimesh", "coal")


ENV = {k: v for k, v in os.environ.items() if k not in ("PYTHONDONTWRITEBYTECODE", "CCMC_NO_CACHE")}
ENV["CCMC_CACHE_DIR"] = tempfile.mkdtemp(prefix="ccmc-cli-startup-")
"""The commands' environment: bytecode caching on, as on a user's machine (with
PYTHONDONTWRITEBYTECODE=1 every process would compile ccmc's modules from source again,
while the baseline's packages come precompiled from site-packages), and validate's cache in a
folder of this run's own."""


def run(argv: list[str]) -> tuple[float, float]:
    """Wall time and CPU time (user + system) of one fresh process running ``argv``, in seconds."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(argv, cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def heavy_imports(args: list[str]) -> list[str]:
    """The heavy packages the command imports (one run under ``-X importtime``)."""
    code = f"import sys; sys.argv = ['ccmc', *{args!r}]; from ccmc.cli.main import main; main()"
    out = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", code], cwd=ROOT, env=ENV, capture_output=True, text=True,
        check=False,
    )
    names = {line.rsplit("|", 1)[-1].strip() for line in out.stderr.splitlines() if line.startswith("import time:")}
    return [h for h in HEAVY if h in names]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=9, help="rounds (default 9)")
    args = parser.parse_args()
    if not SCRIPT.exists():
        sys.exit(f"no ccmc script beside {sys.executable}: pip install -e . first")
    times: dict[str, list[tuple[float, float]]] = {"baseline": [], **{name: [] for name in COMMANDS}}
    where = subprocess.run([sys.executable, "-c", "import ccmc; print(ccmc.__file__)"], cwd="/", env=ENV,
                           capture_output=True, text=True, check=False).stdout.strip()  # fmt: skip
    print(f"ccmc from {where or '(not importable)'}; python {sys.version.split()[0]}; {os.cpu_count()} cores")
    run(BASELINE)  # the first process of a run pays for cold file caches
    for argv in COMMANDS.values():  # ... and writes the bytecode cache of what it imports
        run([str(SCRIPT), *argv])
    for _ in range(args.runs):
        times["baseline"].append(run(BASELINE))
        for name, argv in COMMANDS.items():
            times[name].append(run([str(SCRIPT), *argv]))

    def medians(name: str) -> tuple[float, float]:
        return statistics.median(t[0] for t in times[name]), statistics.median(t[1] for t in times[name])

    base_wall, base_cpu = medians("baseline")
    print(
        f"baseline {' '.join(BASELINE[1:])!r}: median {1000 * base_wall:.0f} ms wall, {1000 * base_cpu:.0f} ms CPU "
        f"over {args.runs} runs"
    )
    worst = worst_cpu = 0.0
    for name, argv in COMMANDS.items():
        wall, cpu = medians(name)
        ratio, cpu_ratio = wall / base_wall, cpu / base_cpu
        if name in TARGETS:
            worst, worst_cpu = max(worst, ratio), max(worst_cpu, cpu_ratio)
        heavy = heavy_imports(argv)
        target = f" (target <= {TARGET_RATIO:g}x)" if name in TARGETS else ""
        print(
            f"{name}: {1000 * wall:.0f} ms wall, {ratio:.2f}x{target}; {1000 * cpu:.0f} ms CPU, {cpu_ratio:.2f}x; "
            f"imports {', '.join(heavy) if heavy else 'none of ' + ', '.join(HEAVY)}"
        )
    verdict = "met" if worst <= TARGET_RATIO else "NOT met"
    print(f"worst target ratio: {worst:.2f}x wall ({verdict}), {worst_cpu:.2f}x CPU")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    if load > 0.5 * (os.cpu_count() or 1):
        print(f"note: load average {load:.1f} on {os.cpu_count()} cores: other work inflates these times")


if __name__ == "__main__":
    main()
