"""Benchmark: how long the quick ccmc commands take, against a bare Python that imports the CLI stack.

Run from the repository root::

    python benchmarks/cli_startup.py [--runs 9]

Each round runs, one after the other, the baseline ``python -c "import pydantic, yaml, typer"``
and each command below as a fresh process (the ``ccmc`` script of this interpreter's
environment); the figures are medians over ``--runs`` rounds and their ratios to the
baseline's medians measured in the same rounds, so machine load affects both alike: wall
time, and CPU time (user + system), which varies less on a busy machine. The target:
``ccmc --help``, ``ccmc schema`` and ``ccmc validate robots tasks`` each at most 3x the
baseline. Also reported (no target): ``validate`` with ``--robot``, and whether a command
imported cvxpy, scipy or numba (``-X importtime`` on one extra run). A script, not a timed
test; ``tests/test_first_hour.py`` checks that ``--help`` imports none of them.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = Path(sys.executable).with_name("ccmc")
BASELINE = [sys.executable, "-c", "import pydantic, yaml, typer"]
COMMANDS: dict[str, list[str]] = {
    "ccmc --help": ["--help"],
    "ccmc schema": ["schema"],
    "ccmc validate robots tasks": ["validate", "robots", "tasks"],
    "ccmc validate --robot robots/plrcm.yaml tasks": ["validate", "--robot", "robots/plrcm.yaml", "tasks"],
}
TARGETS = ("ccmc --help", "ccmc schema", "ccmc validate robots tasks")
TARGET_RATIO = 3.0
HEAVY = ("cvxpy", "scipy", "numba")


def run(argv: list[str]) -> tuple[float, float]:
    """Wall time and CPU time (user + system) of one fresh process running ``argv``, in seconds."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def heavy_imports(args: list[str]) -> list[str]:
    """The heavy packages the command imports (one run under ``-X importtime``)."""
    code = f"import sys; sys.argv = ['ccmc', *{args!r}]; from ccmc.cli.main import main; main()"
    out = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", code], cwd=ROOT, capture_output=True, text=True, check=False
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
    run(BASELINE)  # the first process of a run pays for cold file caches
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
            f"imports {', '.join(heavy) if heavy else 'none of cvxpy, scipy, numba'}"
        )
    verdict = "met" if worst <= TARGET_RATIO else "NOT met"
    print(f"worst target ratio: {worst:.2f}x wall ({verdict}), {worst_cpu:.2f}x CPU")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    if load > 0.5 * (os.cpu_count() or 1):
        print(f"note: load average {load:.1f} on {os.cpu_count()} cores: other work inflates these times")


if __name__ == "__main__":
    main()
