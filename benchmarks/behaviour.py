"""A snapshot of what the controller does, to compare two versions of ccmc step by step.

Records every step's status and dq (exact floats) of

- every shipped task on every shipped robot it compiles for, along its protocol from home
  (staged tasks through ``StagedController``), incremental and closed-loop, on the default
  backend and on ``daqp`` where it applies;
- seeded random scenarios of the property test (tests/test_properties.py: random robots,
  tasks, starts, commands, runtime edits, hostile inputs; single-threaded runs only, so that
  the order of steps is fixed).

    .venv/bin/python benchmarks/behaviour.py --out after.json --scenarios s.pickle   # writes s.pickle
    PYTHONPATH=/path/to/old/checkout python benchmarks/behaviour.py --out before.json --scenarios s.pickle
    .venv/bin/python benchmarks/behaviour.py --out after.json --scenarios s.pickle --compare before.json

(run the old version from outside its checkout's parent so that PYTHONPATH decides which ccmc
is imported). The scenarios are drawn by the newer test file; both versions run the same ones.

With ``--compare`` it prints, per group, the runs compared, the steps whose status differs and
the largest |dq difference| over the steps of the same status.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import pickle
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

import ccmc  # noqa: E402
from ccmc.simulate import simulate  # noqa: E402
from ccmc.stages import StagedController  # noqa: E402

Run = dict[str, Any]


def shipped() -> dict[str, Run]:
    runs: dict[str, Run] = {}
    robots = {p.stem: ccmc.load_robot(p) for p in sorted((ROOT / "robots").glob("*.yaml"))}
    for path in sorted((ROOT / "tasks").glob("*.yaml")):
        task = ccmc.load_task(path)
        for rname, robot in robots.items():
            for backend in ("clarabel", "daqp"):
                if task.spec.stages:
                    try:
                        staged = StagedController(robot, task, backend=backend)
                    except ccmc.CcmcError:
                        continue
                    run = staged.run(max_steps=1000)
                    runs[f"{path.stem}|{rname}|{backend}|staged"] = {
                        "status": [s.result.status for s in run.steps],
                        "dq": [s.result.dq.tolist() for s in run.steps],
                    }
                    continue
                if task.spec.protocol is None:
                    continue
                for mode in ("incremental", "closed-loop"):
                    try:
                        trajectory = simulate(robot, task, mode=mode, backend=backend)
                    except ccmc.CcmcError:
                        break
                    runs[f"{path.stem}|{rname}|{backend}|{mode}"] = {
                        "status": trajectory.statuses,
                        "dq": trajectory.dq.tolist(),
                    }
    return runs


def _scenario_key(scenario: Any) -> str:
    """A hash of what a scenario runs (robot, task, start, commands, edits): the same key in two
    versions of ccmc for the same scenario, whatever else the draws produced."""
    parts = (scenario.robot, scenario.task, scenario.q0.tolist(), scenario.commands, scenario.reweigh,
             scenario.edits, scenario.q_forms, scenario.diagnose)  # fmt: skip
    text = re.sub(r" at 0x[0-9a-f]+", "", repr(parts))  # functions in edits: not their address
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def random_scenarios(count: int, seed_value: int) -> list[Any]:
    """The property test's scenarios of one seed (single-threaded ones only)."""
    import test_properties as props
    from hypothesis import HealthCheck, Phase, given, seed, settings

    out: list[Any] = []

    @seed(seed_value)
    @settings(max_examples=count, deadline=None, database=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))  # fmt: skip
    @given(scenario=props.scenarios())
    def one(scenario: props.Scenario) -> None:
        if scenario.threads == 1:
            out.append(scenario)

    one()
    return out


def random_runs(scenarios: list[Any]) -> dict[str, Run]:
    import test_properties as props

    runs: dict[str, Run] = {}
    for scenario in scenarios:
        key = "random|" + _scenario_key(scenario)
        record: Run = {"status": [], "dq": []}
        runs[key] = record
        robot = props.build_robot(props.RobotSpec.model_validate(scenario.robot))
        try:
            controller = ccmc.Controller(robot, props.TaskSpec.model_validate(scenario.task),
                                         diagnose_infeasible=scenario.diagnose)  # fmt: skip
        except ccmc.CcmcError as exc:
            record["status"].append(f"compile: {type(exc).__name__}")
            record["dq"].append([])
            continue
        q = scenario.q0.copy()
        for k, command in enumerate(scenario.commands):
            if k in scenario.reweigh:
                i, w = scenario.reweigh[k]
                names = controller.objective_names
                controller.set_weights(names[i % len(names)], w)
            try:
                if k in scenario.edits:
                    props._apply(scenario.edits[k], robot, scenario.task, controller)
            except BaseException:
                pass
            result = controller.step(props._dressed_q(q, scenario.q_forms[k]), command)
            record["status"].append(result.status)
            record["dq"].append(result.dq.tolist())
            if result.moved:
                q = q + result.dq
    return runs


def compare(before: dict[str, Run], after: dict[str, Run]) -> None:
    groups: dict[str, list[float]] = {}
    for key in sorted(set(before) | set(after)):
        group = "random" if key.startswith("random") else key.split("|")[0]
        stats = groups.setdefault(group, [0, 0, 0, 0.0, 0])
        if key not in before or key not in after:
            stats[4] += 1
            continue
        a, b = before[key], after[key]
        stats[0] += 1
        for sa, sb, da, db in zip(a["status"], b["status"], a["dq"], b["dq"], strict=False):
            stats[1] += 1
            if sa != sb:
                stats[2] += 1
            elif len(da) == len(db):
                stats[3] = max(stats[3], float(np.max(np.abs(np.subtract(da, db)))) if da else 0.0)
            else:  # not the same robot: the key is shared by chance (should not happen)
                stats[2] += 1
        if len(a["status"]) != len(b["status"]):
            stats[2] += abs(len(a["status"]) - len(b["status"]))
    print("| runs of | runs | steps | other status | max abs ddq | only in one |")
    print("|---|---|---|---|---|---|")
    for group, (runs, steps, other, ddq, lone) in groups.items():
        print(f"| {group} | {runs} | {steps} | {other} | {ddq:.3g} | {lone} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--compare", default=None)
    parser.add_argument("--random", type=int, default=200, help="random scenarios (default 200)")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--scenarios", default=None, help="pickle of the random scenarios: written when "
                        "missing, read when present (so that two versions run the same ones)")  # fmt: skip
    args = parser.parse_args()
    if args.scenarios and Path(args.scenarios).exists():
        scenarios = pickle.loads(Path(args.scenarios).read_bytes())
    else:
        scenarios = random_scenarios(args.random, args.seed)
        if args.scenarios:
            Path(args.scenarios).write_bytes(pickle.dumps(scenarios))
    runs = {**shipped(), **random_runs(scenarios)}
    Path(args.out).write_text(json.dumps(runs))
    print(f"{len(runs)} runs, {sum(len(r['status']) for r in runs.values())} steps -> {args.out}")
    if args.compare:
        compare(json.loads(Path(args.compare).read_text()), runs)


if __name__ == "__main__":
    main()
