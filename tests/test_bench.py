"""``ccmc bench`` and the benchmark helpers: they run and give the documented shape (no timings
are asserted: the machine is shared). The memory check fails on per-step growth."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest
import shipped
from shipped import ROOT
from typer.testing import CliRunner

from ccmc import kernels
from ccmc.bench import BenchCell, format_table, machine, resolve_backends, speedups, table_ii, to_json
from ccmc.cli.main import app
from ccmc.controller import Controller
from ccmc.errors import InputError

NEEDS_DAQP = pytest.mark.skipif(
    importlib.util.find_spec("daqp") is None, reason="these runs use backend 'daqp': pip install 'ccmc[fast]'"
)


def _load_benchmark(name: str):  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@NEEDS_DAQP
def test_bench_json_has_a_cell_per_task_robot_backend() -> None:
    result = CliRunner().invoke(
        app, ["bench", "--steps", "5", "--task", "translate-gaze", "--task", "aim-laser", "--backend", "all", "--json"]
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["reference"] == "cvxpy"
    assert {"cpu", "cores", "python", "numpy"} <= set(data["machine"])
    cells = data["cells"]
    keys = {(c["task"], c["robot"], c["backend"]) for c in cells}
    assert keys == {
        (t, r, b)
        for t in ("translate-gaze", "aim-laser")
        for r in ("plrcm-distal", "plrcm")
        for b in ("cvxpy", "clarabel", "daqp")
    }
    for c in cells:
        assert {"axes", "steps", "compile_time", "median", "p99", "solve_median", "rate_hz", "statuses", "error"} <= set(c)
        if c["task"] == "aim-laser" and c["backend"] == "daqp":
            assert "polygon" in c["error"] and c["rate_hz"] == 0.0  # a cone: daqp says what to use
            continue
        assert c["error"] == ""
        assert c["steps"] == 5 and sum(c["statuses"].values()) == 5
        assert 0 < c["median"] <= c["p99"] and c["rate_hz"] == pytest.approx(1 / c["median"])
        assert c["axes"] == (5 if c["robot"] == "plrcm-distal" else 8)
        assert c["speedup_vs_reference"] == pytest.approx(
            next(
                r["median"] for r in cells if (r["task"], r["robot"], r["backend"]) == (c["task"], c["robot"], "cvxpy")
            )
            / c["median"]
        )


@NEEDS_DAQP
def test_bench_table_and_lean_option() -> None:
    result = CliRunner().invoke(app, ["bench", "--steps", "3", "--task", "zoom-gaze", "--robot", "plrcm", "--backend", "daqp", "--lean"])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert lines[0].startswith("machine: ")
    assert any(line.startswith("zoom-gaze") and " daqp " in line for line in lines)
    assert "rate Hz" in result.output and "p99 us" in result.output and "compile ms" in result.output


@pytest.mark.parametrize(
    ("flags", "path"),
    [([], "compiled" if kernels.AVAILABLE else "numpy"), (["--numpy"], "numpy")],
)
def test_bench_reports_the_step_path(flags: list[str], path: str) -> None:
    args = ["bench", "--steps", "3", "--task", "translate-gaze", "--robot", "plrcm", "--backend", "clarabel", "--json"]
    result = CliRunner().invoke(app, [*args, *flags])
    assert result.exit_code == 0, result.output
    (cell,) = json.loads(result.output)["cells"]
    assert cell["path"] == path
    # the polish answers every step of this run
    assert cell["shortcut"] == pytest.approx(1.0)


def test_bench_rejects_unknown_backend_and_bad_steps() -> None:
    result = CliRunner().invoke(app, ["bench", "--backend", "fast"])
    assert result.exit_code == 1
    assert "backend 'fast' does not exist" in result.output and "all" in result.output
    result = CliRunner().invoke(app, ["bench", "--steps", "0"])
    assert result.exit_code == 1 and "--steps must be at least 1" in result.output
    with pytest.raises(InputError):
        resolve_backends(["daqp", "nope"])
    assert resolve_backends("all")[0] == "cvxpy"


def test_table_helpers_on_hand_made_cells() -> None:
    cells = [
        BenchCell("t", "r", 8, "cvxpy", steps=10, median=2e-3, p99=3e-3),
        BenchCell("t", "r", 8, "daqp", steps=10, median=1e-4, p99=2e-4),
        BenchCell("t", "r", 8, "clarabel", error="cannot"),
    ]
    assert speedups(cells) == {("t", "r", "cvxpy"): 1.0, ("t", "r", "daqp"): pytest.approx(20.0)}
    text = format_table(cells)
    assert "10000" in text and "20.0x" in text and "not run: cannot" in text
    assert to_json(cells)["cells"][1]["rate_hz"] == pytest.approx(1e4)
    assert isinstance(machine()["cores"], int)


@NEEDS_DAQP
def test_table_ii_runs_the_protocol_and_restarts_it() -> None:
    # aim-laser's protocol has 10 steps: 25 timed steps restart it from q = 0 twice
    (cell,) = table_ii("daqp", steps=25, tasks=["aim-laser-polygon"], robots=["plrcm"], warmup=0)
    assert cell.steps == 25 and cell.statuses == {"ok": 25}


@pytest.mark.parametrize("backend", ["clarabel", pytest.param("daqp", marks=NEEDS_DAQP)])
def test_no_memory_growth_per_step(backend: str) -> None:
    memory = _load_benchmark("memory")
    task = shipped.task("translate-gaze")
    ctrl = Controller(shipped.robot("plrcm"), task, backend=backend)
    steps = 1500
    grown = memory.growth(ctrl, np.array([1.0, 0, 0, 0, 0, 0]), 100, steps, warmup=2500)
    assert grown < 16 * steps, f"{grown} bytes more after {steps} steps: something is kept per step"


@NEEDS_DAQP
def test_memory_check_detects_a_leak() -> None:
    memory = _load_benchmark("memory")
    task = shipped.task("translate-gaze")
    ctrl = Controller(shipped.robot("plrcm"), task, backend="daqp")
    kept = []
    step = ctrl.step

    def leaky(q, command):  # type: ignore[no-untyped-def]
        result = step(q, command)
        kept.append(result.dq)  # the kind of leak the check exists for
        return result

    ctrl.step = leaky  # type: ignore[method-assign]
    steps = 300
    assert memory.growth(ctrl, np.array([1.0, 0, 0, 0, 0, 0]), 100, steps, warmup=300) >= 16 * steps


@NEEDS_DAQP
def test_mink_side_by_side_same_kinematics_and_dq() -> None:
    pytest.importorskip("mink", reason="the mink comparison needs the bench extra: pip install 'ccmc[bench]'")
    pytest.importorskip("mujoco", reason="the mink comparison needs the bench extra: pip install 'ccmc[bench]'")
    compare = _load_benchmark("mink_compare")
    result = compare.compare(repeats=1)
    assert result["kinematics"]["pose"] <= 1e-9 and result["kinematics"]["jacobian"] <= 1e-9
    assert result["max_dq_difference"] <= 1e-6
    assert result["steps"] == 100 and result["ratio"] > 0


@NEEDS_DAQP
def test_scaling_chain_builds_and_steps() -> None:
    scaling = _load_benchmark("scaling")
    row = scaling.run(16, "daqp", steps=5)
    assert row["axes"] == 16 and row["sides"] == 16 and sum(row["statuses"].values()) == 5
    assert row["statuses"].get("ok") == 5 and row["median"] > 0
