"""Control rate with safety envelopes: each analytic region kind, and a 100,000-triangle mesh.

The task is the shipped envelope-organ (translate-gaze on the PLRCM, the camera tip kept 2 mm
out of a region, 100 steps of the Section V command, then again from the start) with its
region replaced:

- ``none``: the same task without its keep-out (the baseline of this run);
- one row per analytic kind (half-space, sphere, box, cylinder, cone, polytope), placed across
  the tip's path so that its rows are active for most of the run (tests/envelope_scenarios.py
  makes the regions);
- ``mesh 100k``: the organ surface of examples/make_meshes.py at 100,320 triangles (the shipped
  one has 2,944), the tip sliding over its bump.

Each row: the median and 99th percentile of the whole ``Controller.step`` (default backend,
compiled loops when numba is installed), the rate (1 / median), the ratio to ``none`` measured
in the same run, the statuses, and for the mesh the share of the step spent in its
closest-feature queries (coal's BVH distance and the faces around the nearest one).

    python benchmarks/envelope_speed.py                 # 3000 timed steps a row
    python benchmarks/envelope_speed.py --steps 1000 --kinds sphere,mesh
"""

from __future__ import annotations

import argparse
import functools
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "examples"))

import envelope_scenarios as scenarios  # noqa: E402 (the regions of the property campaign)

import ccmc  # noqa: E402
from ccmc.bench import machine, time_controller  # noqa: E402

ANALYTIC = scenarios.ANALYTIC
MESH_FACES = (265, 191)  # grid of the organ surface: 2 x 264 x 190 = 100,320 triangles


class QueryTimer:
    """Wall time spent in a mesh region's queries while it is installed."""

    METHODS = ("planes_for", "clearance")

    def __init__(self) -> None:
        self.seconds = 0.0
        self.calls = 0
        self._saved: dict[str, Any] = {}

    def install(self) -> None:
        from ccmc.envelope.mesh import MeshRegion

        for name in self.METHODS:
            original = getattr(MeshRegion, name)
            self._saved[name] = original

            @functools.wraps(original)
            def timed(*args: Any, _f: Any = original, **kwargs: Any) -> Any:
                t0 = time.perf_counter()
                try:
                    return _f(*args, **kwargs)
                finally:
                    self.seconds += time.perf_counter() - t0
                    self.calls += 1

            setattr(MeshRegion, name, timed)

    def remove(self) -> None:
        from ccmc.envelope.mesh import MeshRegion

        for name, original in self._saved.items():
            setattr(MeshRegion, name, original)


def base_spec() -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load((ROOT / "tasks" / "envelope-organ.yaml").read_text())
    return data


def analytic_spec(kind: str, robot: ccmc.Robot) -> dict[str, Any]:
    """envelope-organ with a keep-out region of ``kind`` across the tip's path, 4 mm ahead."""
    spec = base_spec()
    q0 = robot.home.copy()
    tip = robot.fk(q0, "camera")[:3, 3]
    gaze = robot.fk(q0, "gaze")[:3, :3]
    d = gaze[:, 0]  # the command moves the gaze point along gaze x: the tip moves that way too
    rng = np.random.default_rng(7)
    params = scenarios.region_near(kind, "out", tip, d / np.linalg.norm(d), 4.0, rng)
    spec["constraints"][-1]["region"] = {kind: {k: v for k, v in params.items() if k != "axes"}}
    return spec


def mesh_task(folder: Path) -> ccmc.Task:
    import make_meshes

    surface = make_meshes.organ(*MESH_FACES)
    (folder / "meshes").mkdir()
    surface.export(folder / "meshes" / "organ.stl")
    spec = base_spec()
    (folder / "task.yaml").write_text(yaml.safe_dump(spec))
    return ccmc.load_task(folder / "task.yaml")


def measure(robot: ccmc.Robot, task: Any, steps: int, protocol: Any, timer: QueryTimer | None = None) -> dict[str, Any]:
    ctrl = ccmc.Controller(robot, task)
    ctrl.step(np.zeros(robot.n), protocol["command"])  # builds the solver
    if timer is not None:
        timer.install()
    try:
        times, _, statuses = time_controller(ctrl, protocol["command"], protocol["steps"], steps, warmup=20)
    finally:
        if timer is not None:
            timer.remove()
    out: dict[str, Any] = {
        "median": float(np.median(times)),
        "p99": float(np.percentile(times, 99)),
        "total": float(np.sum(times)),
        "statuses": Counter(statuses),
        "path": "compiled" if ctrl.problem.compiled_loops else "numpy",
    }
    if timer is not None:
        out["query_share"] = timer.seconds / out["total"] if out["total"] > 0 else 0.0
        out["query_us"] = timer.seconds / max(timer.calls, 1) * 1e6
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="timed steps a row (after 20 warm-up steps)")
    parser.add_argument("--kinds", default=",".join([*ANALYTIC, "mesh"]), help="comma-separated: analytic kinds, mesh")
    args = parser.parse_args()
    kinds = [k for k in args.kinds.split(",") if k]
    for k in kinds:
        if k not in (*ANALYTIC, "mesh"):
            parser.error(f"unknown kind '{k}'; kinds: {', '.join([*ANALYTIC, 'mesh'])}")
    robot = ccmc.load_robot(ROOT / "robots" / "plrcm.yaml")
    spec = base_spec()
    protocol = spec["protocol"]
    info = machine()
    print(f"machine: {info['cpu']}, {info['cores']} cores, Python {info['python']}, numpy {info['numpy']}")
    print(f"task: envelope-organ on plrcm, default backend, {args.steps} timed steps a row")
    rows: list[tuple[str, dict[str, Any]]] = []
    baseline_spec = base_spec()
    baseline_spec["constraints"] = [c for c in baseline_spec["constraints"] if c["kind"] != "keep-out"]
    rows.append(("none", measure(robot, ccmc.TaskSpec.model_validate(baseline_spec), args.steps, protocol)))
    for kind in kinds:
        if kind == "mesh":
            with tempfile.TemporaryDirectory() as folder:
                task = mesh_task(Path(folder))
                rows.append(("mesh 100k", measure(robot, task, args.steps, protocol, QueryTimer())))
        else:
            task_spec = ccmc.TaskSpec.model_validate(analytic_spec(kind, robot))
            rows.append((kind, measure(robot, task_spec, args.steps, protocol)))
    base = rows[0][1]["median"]
    print(f"{'region':<11} {'rate (Hz)':>10} {'median (us)':>12} {'p99 (us)':>9} {'/ none':>7} {'query share':>12}"
          "  path      statuses")  # fmt: skip
    for name, r in rows:
        share = f"{r['query_share']:.0%} ({r['query_us']:.0f} us)" if "query_share" in r else ""
        statuses = ", ".join(f"{k} {v}" for k, v in sorted(r["statuses"].items()))
        print(f"{name:<11} {1 / r['median']:>10.0f} {r['median'] * 1e6:>12.1f} {r['p99'] * 1e6:>9.1f} "
              f"{r['median'] / base:>7.2f} {share:>12}  {r['path']:<9} {statuses}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
