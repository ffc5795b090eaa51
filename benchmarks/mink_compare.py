"""ccmc side by side with mink (differential IK on MuJoCo) on the deficient translate-gaze problem.

The PLRCM is written as MJCF from robots/plrcm.yaml (one body per joint, the constant
transform before the joint as the body's pos/quat, the joint along its local axis; frames as
sites; millimetres kept, as MuJoCo's kinematics have no unit), checked to give ccmc's poses
and body Jacobians to 1e-9 at random configurations. Then translate-gaze on plrcm-distal
(5 free axes, so Table I's Cartesian constraints do not apply: gaze objective, joint
objective, joint limits, the XYZ lock of +-1e-4 mm) runs its Section V protocol in ccmc; at
each step mink solves the same QP from the same q:

* gaze objective ``||W_g (J_g dq - dx)||^2``: a mink task with error ``-dx`` and the gaze
  site's body Jacobian (mink's FrameTask would add the SE(3) log Jacobian of a finite target,
  a different problem); weights from ccmc's compiled task;
* joint objective ``||W_j dq||^2``: mink's PostureTask with the current q as target;
* joint limits: ConfigurationLimit (gain 1), the lock: VelocityLimit with dt = 1.

Both dq must agree to 1e-6 (relative to max(1, |dq|)); the script prints the median step
times and the ratio ccmc / mink (each timed around what a user calls per step). Needs the
optional extra: ``pip install 'ccmc[bench]'`` (mink, mujoco).

    .venv/bin/python benchmarks/mink_compare.py [--repeats 20] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ccmc.controller import Controller
from ccmc.kinematics.transforms import Array, elementary
from ccmc.robot import Robot
from ccmc.robot_file import load_robot
from ccmc.spec.loader import load_source, validate
from ccmc.spec.quantity import parse_quantity
from ccmc.spec.robot import RobotSpec
from ccmc.task_file import load_task

ROOT = Path(__file__).resolve().parent.parent
TOL_KINEMATICS = 1e-9
TOL_DQ = 1e-6


def chain_of(path: Path) -> tuple[list[tuple[Array, str, str]], dict[str, tuple[int, Array]], RobotSpec]:
    """The robot file's chain: (constant transform before, axis kind, joint) per joint, and the
    frames as (index of the joint they follow, -1 for the base, offset). Read from the spec, the
    way ``build_robot`` reads it (a file without ``extend``)."""
    spec = validate(RobotSpec, load_source(path))
    constants = spec.constants

    def value(raw: float | str, kind: str) -> float:
        ref = constants.get(raw.strip(), raw) if isinstance(raw, str) else raw
        return parse_quantity(ref, "length" if kind[0] == "t" else "angle")

    elements: list[tuple[Array, str, str]] = []
    before = np.eye(4)
    for entry in spec.chain:
        ((kind, raw),) = entry.items()
        if isinstance(raw, str) and raw.strip() in spec.joints:
            elements.append((before, kind, raw.strip()))
            before = np.eye(4)
        else:
            before = before @ elementary(kind, value(raw, kind))
    tail = before
    index = {name: i for i, (_, _, name) in enumerate(elements)}
    mounts: dict[str, tuple[int, Array]] = {}
    for fname, fspec in spec.frames.items():
        offset = np.eye(4)
        for item in fspec.offset:
            ((kind, raw),) = item.items()
            offset = offset @ elementary(kind, value(raw, kind))
        if fspec.after == "base":
            mounts[fname] = (-1, offset)
        elif fspec.after == "end":
            mounts[fname] = (len(elements) - 1, tail @ offset)
        else:
            mounts[fname] = (index[fspec.after], offset)
    return elements, mounts, spec


def _pos_quat(T: Array) -> str:
    import mujoco

    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(T[:3, :3]).ravel())
    p = " ".join(f"{v:.17g}" for v in T[:3, 3])
    return f'pos="{p}" quat="{" ".join(f"{v:.17g}" for v in quat)}"'


def mjcf(path: Path, robot: Robot) -> str:
    """MJCF of the robot file's chain (mm, rad); joint ranges from ``robot``."""
    elements, mounts, spec = chain_of(path)
    sites: dict[int, list[str]] = {}
    for fname, (segment, offset) in mounts.items():
        sites.setdefault(segment, []).append(f'<site name="{fname}" {_pos_quat(offset)}/>')
    lines = [f'<mujoco model="{spec.name or path.stem}">', '  <compiler angle="radian" autolimits="true"/>']
    lines.append("  <worldbody>")
    lines += ["    " + s for s in sites.get(-1, [])]
    indent = "    "
    for i, (before, kind, name) in enumerate(elements):
        j = robot.joint_names.index(name)
        axis = {"x": "1 0 0", "y": "0 1 0", "z": "0 0 1"}[kind[1]]
        jtype = "slide" if kind[0] == "t" else "hinge"
        lines.append(f'{indent}<body name="link_{name}" {_pos_quat(before)}>')
        lines.append(f'{indent}  <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>')
        rng = f"{robot.lower[j]:.17g} {robot.upper[j]:.17g}"
        lines.append(f'{indent}  <joint name="{name}" type="{jtype}" axis="{axis}" range="{rng}"/>')
        lines += [f"{indent}  {s}" for s in sites.get(i, [])]
        indent += "  "
    for _ in elements:
        indent = indent[:-2]
        lines.append(f"{indent}</body>")
    lines += ["  </worldbody>", "</mujoco>"]
    return "\n".join(lines)


def check_kinematics(robot: Robot, configuration: Any, frames: tuple[str, ...], samples: int = 20) -> dict[str, float]:
    """Largest |ccmc - mink| of poses (mm, rotation entries) and body Jacobians at random q."""
    rng = np.random.default_rng(3)
    worst = {"pose": 0.0, "jacobian": 0.0}
    for _ in range(samples):
        q = rng.uniform(robot.lower, robot.upper)
        configuration.update(q)
        kin = robot.kinematics(q, frames)
        for f in frames:
            T = configuration.get_transform_frame_to_world(f, "site").as_matrix()
            J = configuration.get_frame_jacobian(f, "site")
            worst["pose"] = max(worst["pose"], float(np.abs(T - kin[f].pose).max()))
            worst["jacobian"] = max(worst["jacobian"], float(np.abs(J - kin[f].jacobian).max()))
    return worst


def compare(repeats: int = 20) -> dict[str, Any]:
    import mink
    import mujoco

    robot_file = ROOT / "robots" / "plrcm.yaml"
    robot = load_robot(ROOT / "robots" / "plrcm-distal.yaml")  # the same chain, the XYZ stage locked
    task = load_task(ROOT / "tasks" / "translate-gaze.yaml")
    assert task.spec.protocol is not None
    xml = mjcf(robot_file, robot)
    model = mujoco.MjModel.from_xml_string(xml)
    configuration = mink.Configuration(model)
    kinematics = check_kinematics(robot, configuration, robot.frames)

    results: dict[str, Any] = {"kinematics": kinematics}
    cmd = np.asarray(task.spec.protocol.command, dtype=float)
    steps = task.spec.protocol.steps
    ctrl = Controller(robot, task, backend="daqp")
    lean = Controller(robot, task, backend="daqp", singular_tol=None, nonlinear_check=False)
    compiled = ctrl.compiled
    if [c.name for c in compiled.constraints if c.frame != "joints"]:
        raise SystemExit("translate-gaze on plrcm-distal should have no Cartesian hard constraints")
    gaze = next(o for o in compiled.objectives if o.rows.frame == "gaze")
    joints = next(o for o in compiled.objectives if o.rows.frame == "joints")

    class BodyTwistTask(mink.Task):  # type: ignore[misc]
        """``||W (J_body dq - dx)||^2`` of a site: mink's J dq = -e with e = -dx."""

        def __init__(self, site: str, cost: Array) -> None:
            super().__init__(cost=cost, gain=1.0, lm_damping=0.0)
            self.site = site
            self.dx = np.zeros(6)

        def compute_error(self, configuration: Any) -> Array:
            return -self.dx

        def compute_jacobian(self, configuration: Any) -> Array:
            return configuration.get_frame_jacobian(self.site, "site")

    twist = BodyTwistTask("gaze", gaze.weights.copy())
    twist.dx = cmd
    posture = mink.PostureTask(model, cost=joints.weights.copy())
    limits = [
        mink.ConfigurationLimit(model, gain=1.0),
        mink.VelocityLimit(model, {name: band for name, band in robot.lock.items()}),
    ]

    def mink_step(q: Array) -> Array:
        configuration.update(q)
        posture.set_target(q)
        return mink.solve_ik(configuration, [twist, posture], 1.0, "daqp", damping=0.0, limits=limits, primal_tol=1e-9)

    # agreement along ccmc's own trajectory
    q = np.zeros(robot.n)
    worst = 0.0
    trajectory = []
    for _ in range(steps):
        result = ctrl.step(q, cmd)
        assert result.ok, result.message
        dq_mink = mink_step(q)
        worst = max(worst, float(np.abs(result.dq - dq_mink).max()) / max(1.0, float(np.linalg.norm(result.dq))))
        trajectory.append(q)
        q = q + result.dq
    results["max_dq_difference"] = worst

    # timing: the whole protocol, `repeats` times, each step timed around the user's calls
    def timed(fn: Any) -> float:
        times = []
        for _ in range(repeats):
            for qk in trajectory:
                t0 = time.perf_counter()
                fn(qk)
                times.append(time.perf_counter() - t0)
        return float(np.median(times))

    for qk in trajectory[:10]:  # warm-up
        ctrl.step(qk, cmd)
        lean.step(qk, cmd)
        mink_step(qk)
    t_mink = timed(mink_step)
    t_ccmc = timed(lambda qk: ctrl.step(qk, cmd))
    t_lean = timed(lambda qk: lean.step(qk, cmd))
    results.update(
        steps=steps * repeats,
        mink_median=t_mink,
        ccmc_median=t_ccmc,
        ccmc_lean_median=t_lean,
        ratio=t_ccmc / t_mink,
        ratio_lean=t_lean / t_mink,
        mink_version=getattr(mink, "__version__", "1.3"),
        mujoco_version=mujoco.__version__,
    )
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20, help="protocol repetitions timed (100 steps each)")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--mjcf", action="store_true", help="print the generated MJCF and stop")
    args = parser.parse_args(argv)
    try:
        import mink  # noqa: F401
        import mujoco  # noqa: F401
    except ImportError as exc:
        print(f"needs the bench extra: pip install 'ccmc[bench]' ({exc})", file=sys.stderr)
        return 2
    if args.mjcf:
        print(mjcf(ROOT / "robots" / "plrcm.yaml", load_robot(ROOT / "robots" / "plrcm.yaml")))
        return 0
    r = compare(args.repeats)
    ok = r["kinematics"]["pose"] <= TOL_KINEMATICS and r["kinematics"]["jacobian"] <= TOL_KINEMATICS
    ok = ok and r["max_dq_difference"] <= TOL_DQ
    if args.json:
        print(json.dumps(r, indent=2))
    else:
        k = r["kinematics"]
        print(f"mink {r['mink_version']}, mujoco {r['mujoco_version']}; PLRCM as MJCF from robots/plrcm.yaml")
        print(f"FK and body Jacobian vs ccmc, 20 random q: |dT| {k['pose']:.1e}, |dJ| {k['jacobian']:.1e} (<= 1e-9)")
        dq = r["max_dq_difference"]
        print(f"translate-gaze on plrcm-distal, 100 protocol steps: max |dq_ccmc - dq_mink| {dq:.1e}")
        print(f"median step over {r['steps']} steps: mink {r['mink_median'] * 1e6:.1f} us, ccmc (daqp) "
              f"{r['ccmc_median'] * 1e6:.1f} us, ccmc --lean {r['ccmc_lean_median'] * 1e6:.1f} us")
        print(f"ratio ccmc / mink: {r['ratio']:.2f} (lean: {r['ratio_lean']:.2f})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
