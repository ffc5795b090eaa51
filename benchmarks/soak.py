"""Soak run of the exact-or-nothing property: many random robots, tasks, starts and commands.

The same scenarios and independent checks as tests/test_properties.py (random 3-12 joint
robots, valid tasks with interval, norm, polygon, linear and joint-limit constraints, starts
inside, on and outside the limits, small / large / zero / non-finite commands), for as many
steps as asked. A run that breaks the property is counted and reported, and the soak goes on.

    .venv/bin/python benchmarks/soak.py --steps 100000 --seed 1

prints the steps run, the violations found (moving steps that break a constraint or a joint
limit, held steps with dq != 0, statuses outside ccmc.STATUSES, exceptions), the statuses
histogram and the time. Exit status 1 when anything was found.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

import test_properties as props  # noqa: E402
from hypothesis import HealthCheck, Phase, given, seed, settings  # noqa: E402


def soak(steps: int, seed_value: int, backend: str | None, per_run: int) -> tuple[props.Tally, list[Any], int]:
    """Run ``ceil(steps / per_run)`` random scenarios; returns (tally, findings, runs)."""
    tally = props.Tally()
    findings: list[tuple[str, str, Any]] = []
    runs = math.ceil(steps / per_run)

    @seed(seed_value)
    @settings(
        max_examples=runs,
        deadline=None,
        database=None,
        phases=[Phase.generate],  # a soak counts findings; it does not stop to shrink them
        suppress_health_check=list(HealthCheck),
    )
    @given(scenario=props.scenarios(steps=per_run, cones=backend != "daqp"))
    def one(scenario: props.Scenario) -> None:
        try:
            props.run_and_check(scenario, backend=backend, tally=tally)
        except AssertionError as exc:
            findings.append(("violation", str(exc), scenario))
        except Exception as exc:  # an exception from building or stepping the controller
            findings.append(("exception", f"{type(exc).__name__}: {exc}", scenario))

    one()
    return tally, findings, runs


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=100_000, help="control steps in all (default 100000)")
    parser.add_argument("--seed", type=int, default=1, help="hypothesis seed (default 1)")
    parser.add_argument("--backend", default=None, help="solver backend (default: ccmc's default)")
    parser.add_argument("--steps-per-run", type=int, default=props.STEPS_PER_RUN, help="steps of each random run")
    parser.add_argument("--show", type=int, default=3, help="findings to print in full")
    args = parser.parse_args()
    if args.steps < 1 or args.steps_per_run < 2:
        parser.error("--steps must be >= 1 and --steps-per-run >= 2")

    from ccmc.backends import DEFAULT_BACKEND

    backend = args.backend or DEFAULT_BACKEND
    t0 = time.perf_counter()
    tally, findings, runs = soak(args.steps, args.seed, args.backend, args.steps_per_run)
    elapsed = time.perf_counter() - t0
    per_step = 1e3 * elapsed / max(tally.steps, 1)
    print(
        f"soak: {tally.steps} steps in {runs} random runs of {args.steps_per_run} "
        f"(seed {args.seed}, backend {backend}): {elapsed:.1f} s, {per_step:.2f} ms a step with generation and checks"
    )
    print(f"moving steps checked: {tally.moved}; held steps (dq == 0 checked): {tally.steps - tally.moved}")
    print("statuses: " + ", ".join(f"{s} {n}" for s, n in tally.statuses.most_common()))
    print(
        f"runtime edits: {', '.join(f'{k} {n}' for k, n in tally.edits.most_common()) or 'none'}; "
        f"steps in threaded runs: {tally.threaded}; steps with input to refuse: {tally.refused}"
    )
    kinds = {k: sum(1 for f in findings if f[0] == k) for k in ("violation", "exception")}
    print(f"violations found: {kinds['violation']}; exceptions: {kinds['exception']}")
    for kind, text, scenario in findings[: args.show]:
        print(f"\n{kind}: {text}\nscenario: {scenario!r}")
    return 1 if findings else 0


if __name__ == "__main__":
    sys.exit(main())
