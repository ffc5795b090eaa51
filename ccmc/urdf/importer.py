"""``import_urdf``: read a URDF, convert one chain, check the robot file reads back as that robot, write it.

Three checks stand between the URDF and the file written:

1. the text is parsed, validated and compared with the robot that was built (the same
   name, joints, limits, homes, chain, frames and offsets, floats bit for bit, no lock,
   no constant, nothing else): no name, however it is spelled, can change what the file
   says;
2. the robot it builds has the URDF's own forward kinematics at the home and at random
   configurations, for every frame;
3. the file on disk (a temporary file next to ``out``) is read back and must hold exactly
   the text checked in 1; only then is it renamed over ``out``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ccmc.errors import CcmcError, InputError, SpecError
from ccmc.kinematics.transforms import Array
from ccmc.limits import MAX_SPEC_BYTES
from ccmc.robot import Robot
from ccmc.robot_file import build_robot
from ccmc.spec.loader import parse_source, validate
from ccmc.spec.robot import RobotSpec
from ccmc.urdf.convert import CONTINUOUS_LIMIT, Conversion, convert
from ccmc.urdf.model import UrdfJoint, UrdfModel
from ccmc.urdf.output import OutputError, write_atomically
from ccmc.urdf.reader import read_urdf
from ccmc.urdf.writer import robot_yaml

_CONFIGURATIONS = 3
"""Random configurations (besides the home) at which the FK is compared."""


@dataclass(frozen=True)
class ImportedRobot:
    """The result of :func:`import_urdf`: the robot file's text and the robot it builds."""

    text: str
    robot: Robot
    joint_names: dict[str, str]
    """ccmc joint name -> URDF joint name"""
    frames: dict[str, str]
    """ccmc frame name -> URDF link"""
    notes: tuple[str, ...] = ()
    """What the import chose without being asked (a renamed tip frame)."""
    warnings: tuple[str, ...] = ()
    """Why the home may be a poor start: a joint at a limit, a singular tip Jacobian (:func:`home_warnings`)."""

    def home_text(self) -> str:
        """``home: j1 = 0 rad, d2 = 5 mm, ...`` (the home written to the robot file)."""
        r = self.robot
        values = ", ".join(
            f"{n} = {v:.6g} {'mm' if p else 'rad'}" for n, v, p in zip(r.joint_names, r.home, r.prismatic, strict=True)
        )
        return f"home: {values}"


SINGULAR_RATIO = 1e-6
"""The home is singular when the tip Jacobian's smallest singular value (of min(6, n)) is below this
fraction of its largest, translation rows scaled by pi/180 per mm (1 mm weighs like 1 deg, as in eq. 21)."""


def home_warnings(robot: Robot, tip_frame: str) -> list[str]:
    """Why ``robot.home`` is a poor place to start: joints at a limit, a singular Jacobian of ``tip_frame``."""
    out = []
    for j, name in enumerate(robot.joint_names):
        lo, hi, h = robot.lower[j], robot.upper[j], robot.home[j]
        side = "lower" if h == lo else "upper" if h == hi else None
        if side is not None and lo < hi:
            unit = "mm" if robot.prismatic[j] else "rad"
            out.append(
                f"the home of joint '{name}' ({h:.6g} {unit}) is at its {side} limit [{lo:.6g}, {hi:.6g}]: it can move "
                "one way only from there; give --home (e.g. --home mid, or one value per joint)"
            )
    J = np.array(robot.jacobian(robot.home, tip_frame), dtype=float)
    J[:3] *= np.pi / 180.0
    sv = np.linalg.svd(J, compute_uv=False)
    rank = min(6, robot.n)
    if sv.size and sv[0] > 0 and sv[rank - 1] < SINGULAR_RATIO * sv[0]:
        out.append(
            f"the home is a singular configuration: the Jacobian of frame '{tip_frame}' has smallest singular value "
            f"{sv[rank - 1]:.2g} (largest {sv[0]:.3g}; 1 mm as 1 deg), so some tip motions need huge joint motions "
            "there; give --home with a bent configuration"
        )
    return out


def import_urdf(
    path: str | Path,
    base: str | None,
    tip: str,
    frames: Mapping[str, str] | None = None,
    *,
    name: str | None = None,
    out: str | Path | None = None,
    continuous_limit: float = CONTINUOUS_LIMIT,
    home: str | Sequence[float] | None = None,
) -> ImportedRobot:
    """Convert the chain ``base`` -> ``tip`` of a URDF file into a ccmc robot (file).

    ``base`` None means the root link above ``tip``. The text is read back and compared with
    the robot built, its FK compared with the URDF's, and the file is written to ``out``
    (atomically, read back and compared) only when every check passes. Raises
    :class:`SpecError` (located in the URDF, or naming the option), :class:`InputError` for
    arguments of the wrong type, ``OutputError`` when ``out`` cannot be written. ``home``: see
    :func:`ccmc.urdf.convert.convert`; the result's ``warnings`` say when the home is at a joint
    limit or singular for the tip frame.
    """
    _check_types(path, base, tip, frames, name, out, continuous_limit, home)
    model = read_urdf(path)
    model.check_link(tip, "--tip")
    if base is not None:
        model.check_link(base, "--base")
    base_link = base if base is not None else model.root_of(tip)
    conversion = convert(model, base_link, tip, frames, name=name, continuous_limit=float(continuous_limit), home=home)
    text = robot_yaml(conversion.draft)
    label = str(out) if out is not None else "<generated>"
    robot = _read_back(model, text, conversion, label)
    _check_fk(model, robot, conversion)
    if out is not None:
        data = text.encode("utf-8")
        write_atomically(out, data, lambda written: _check_written(written, data))
    tip_frame = next(f for f, link in conversion.frames.items() if link == tip)
    warnings = tuple(home_warnings(robot, tip_frame))
    return ImportedRobot(text, robot, conversion.joint_names, conversion.frames, conversion.notes, warnings)


def _check_types(
    path: object, base: object, tip: object, frames: object, name: object, out: object, limit: object, home: object
) -> None:
    def fail(arg: str, what: str, value: object) -> InputError:
        return InputError(f"{arg} must be {what}, got {type(value).__name__}")

    if not isinstance(path, str | Path):
        raise fail("path", "a file name (str or Path)", path)
    if base is not None and not isinstance(base, str):
        raise fail("base", "a link name (str) or None", base)
    if not isinstance(tip, str):
        raise fail("tip", "a link name (str)", tip)
    if frames is not None and not isinstance(frames, Mapping):
        raise fail("frames", "a mapping of frame names to link names", frames)
    if name is not None and not isinstance(name, str):
        raise fail("name", "a robot name (str) or None", name)
    if out is not None and not isinstance(out, str | Path):
        raise fail("out", "a file name (str or Path) or None", out)
    if isinstance(limit, bool) or not isinstance(limit, int | float):
        raise fail("continuous_limit", "a number of rad", limit)
    if home is not None and not isinstance(home, str | Sequence):
        raise fail("home", "'zero', 'mid' or a sequence of numbers (mm, rad)", home)


def _internal(message: str) -> CcmcError:
    return CcmcError(f"internal error: {message}; please report this with the URDF")


def _canonical(value: Any) -> str:
    """Plain data as JSON: equal texts mean equal data, keys in order, floats bit for bit (by repr), types too."""
    return json.dumps(value, ensure_ascii=True, allow_nan=True)


def _read_back(model: UrdfModel, text: str, conversion: Conversion, label: str) -> Robot:
    """The robot ``text`` builds, after checking it says exactly what the conversion built."""
    size = len(text.encode("utf-8"))
    if size > MAX_SPEC_BYTES:
        raise SpecError(
            [
                model.issue(
                    None,
                    "--frame",
                    f"the robot file would be {size} bytes, more than ccmc reads ({MAX_SPEC_BYTES}, "
                    "ccmc.limits.MAX_SPEC_BYTES); import fewer frames",
                )
            ]
        )
    try:
        expected = RobotSpec.model_validate(conversion.draft.spec_data())
        source = parse_source(text, label)
        spec = validate(RobotSpec, source)
        if _canonical(spec.model_dump()) != _canonical(expected.model_dump()):
            raise _internal("the generated robot file does not read back as the robot that was built")
        return build_robot(spec, source, Path(label).stem)
    except SpecError as exc:
        raise _internal(f"the generated robot file is refused ({exc.issues[0]})") from None


def _pose_of(model: UrdfModel, link: str, poses: dict[str, Array], q: Mapping[str, float]) -> Array:
    chain: list[UrdfJoint] = []
    at = link
    while at not in poses:
        joint = model.parent_joint[at]
        chain.append(joint)
        at = joint.parent
    T = poses[at]
    for j in reversed(chain):
        T = T @ j.origin()
        if j.movable:
            T = T @ j.motion(q[j.name])
        poses[j.child] = T
    return T


def _check_fk(model: UrdfModel, robot: Robot, conversion: Conversion) -> None:
    """The robot's FK must equal the URDF's; a mismatch is a bug in this converter."""
    rng = np.random.default_rng(0)
    configurations = [robot.home] + [rng.uniform(robot.lower, robot.upper) for _ in range(_CONFIGURATIONS)]
    # positions are compared to 1e-9 of the longest reach: every origin and prismatic stroke used
    scale = 1.0
    for link in _links_used(model, conversion):
        j = model.parent_joint[link]
        scale += sum(abs(v) for v in j.xyz) + (max(abs(j.lower), abs(j.upper)) if j.type == "prismatic" else 0.0)
    for q in configurations:
        q_urdf = {conversion.joint_names[n]: float(v) for n, v in zip(robot.joint_names, q, strict=True)}
        poses: dict[str, Array] = {conversion.base: np.eye(4)}
        for fname, link in conversion.frames.items():
            T_urdf = _pose_of(model, link, poses, q_urdf)
            T_ccmc = robot.fk(q, fname)
            rotation_ok = np.allclose(T_urdf[:3, :3], T_ccmc[:3, :3], rtol=0.0, atol=1e-9)
            position_ok = np.allclose(T_urdf[:3, 3], T_ccmc[:3, 3], rtol=0.0, atol=1e-9 * scale)
            if not (rotation_ok and position_ok):
                raise _internal(f"the converted FK of frame '{fname}' differs from the URDF's at q = {q.tolist()}")


def _links_used(model: UrdfModel, conversion: Conversion) -> set[str]:
    """Every link between the base and a frame's link (the base excluded)."""
    used: set[str] = set()
    for link in conversion.frames.values():
        at = link
        while at != conversion.base and at not in used:
            used.add(at)
            at = model.parent_joint[at].parent
    return used


def _check_written(path: Path, data: bytes) -> None:
    """The file at ``path`` must hold exactly ``data``: the text read back and checked above."""
    try:
        written = path.read_bytes()
    except OSError as exc:
        raise OutputError(f"--out: cannot read back the file written: {exc.strerror or exc}") from None
    if written != data:
        raise OutputError("--out: the file written does not read back as the text that was checked")
