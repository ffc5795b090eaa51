"""What a view of a run shows, as data: :class:`Scene`, and its poses from ccmc's own kinematics.

A scene has one *state* per drawn instant: the start (q0), then the joints after each step.
Every pose the page draws is computed here, by the robot's :class:`~ccmc.kinematics.Chain`
(never in the browser): each joint's frame before and after its own transform (a prismatic
joint slides between the two, a revolute one turns about its axis there), every named frame,
the instrument shaft of each ``rcm`` constraint, and each region (the safety envelopes' regions
and parts: :mod:`ccmc.view.envelopes`). :meth:`Scene.geometry` returns them as one (states,
slots, 3, 4) array, which :mod:`ccmc.view.html` embeds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ccmc.errors import InputError
from ccmc.kinematics.chain import Chain, FrameMount
from ccmc.kinematics.transforms import Array
from ccmc.limits import MAX_VALUE, MAX_VIEW_POSES, MAX_VIEW_STEPS
from ccmc.robot import Robot
from ccmc.view.envelopes import (
    DrawnEnvelope,
    DrawnPart,
    Envelopes,
    check_envelopes,
    task_envelopes,
    task_regions,
)
from ccmc.view.regions import Region, check_regions

if TYPE_CHECKING:
    from ccmc.compiler import CompiledTask
    from ccmc.controller import Controller
    from ccmc.simulate import Trajectory

__all__ = ["Geometry", "Port", "Region", "Scene", "scene_from_trajectory", "task_ports", "task_regions"]

CAMERA_FRAME = "camera"
"""The frame drawn with a view cone by default (its z-axis is the view direction), if the robot has it."""
GAZE_FRAME = "gaze"
"""The frame whose origin is drawn as the gaze point by default, if the robot has it."""


@dataclass(frozen=True)
class Port:
    """A port (remote centre of motion) of an ``rcm`` constraint: the shaft, ``frame``'s z-axis,
    must pass within ``bound`` mm of ``position`` (base coordinates, mm)."""

    name: str
    frame: str
    position: Array
    bound: float


def task_ports(compiled: CompiledTask) -> list[Port]:
    """The ports of a compiled task's ``rcm`` constraints (:mod:`ccmc.terms.rcm`), in task order."""
    from ccmc.terms.rcm import RcmConstraint

    return [
        Port(c.name, c.rows.frame, np.array(c.port, dtype=float), float(c.eps))
        for c in compiled.constraints
        if isinstance(c, RcmConstraint)
    ]


@dataclass(frozen=True)
class Geometry:
    """Every pose the page draws: ``poses[state, slot]`` is a 3x4 ``[R | p]`` (base coordinates, mm).

    Slots ``2 i`` and ``2 i + 1`` are joint element ``i``'s frame before and after its transform
    (chain order); then the named frames (``frame_slot``), then the regions (``region_slot``).
    """

    poses: Array
    frame_slot: dict[str, int]
    frame_mount: dict[str, int]
    """The slot of the joint frame each named frame is mounted on (-1: the base)."""
    region_slot: list[int]
    shafts: Array
    """(states, ports, 2, 3): the two ends of each port's drawn shaft (mm)."""
    port_distance: Array
    """(states, ports): distance of each port from its shaft's axis (mm)."""
    view_length: Array
    """(states,): length of the camera's drawn view cone (mm): to the gaze point, if there is one."""
    center: Array
    radius: float

    @property
    def states(self) -> int:
        return int(self.poses.shape[0])


@dataclass
class Scene:
    """A run to draw: the robot's joints per state and each step's outcome (mm, rad).

    ``q[0]`` is the start and ``q[k]`` the joints after step k; ``status``, ``message`` and
    ``blocking`` have one entry per step. ``commanded`` and ``achieved`` are the positions of
    the command frame (states, 3). Build one with :func:`scene_from_trajectory`, from a run's
    files (:func:`ccmc.view.run_file.scene_from_run`) or from a step log
    (:func:`ccmc.view.log_file.scene_from_log`).
    """

    robot: Robot
    task: str
    command_frame: str
    q: Array
    status: list[str]
    message: list[str]
    blocking: list[tuple[str, ...]]
    commanded: Array
    achieved: Array
    ports: list[Port] = field(default_factory=list)
    regions: list[Region] = field(default_factory=list)
    parts: list[DrawnPart] = field(default_factory=list)
    """The robot parts the envelopes keep in or out, drawn at their frames' poses."""
    envelopes: list[DrawnEnvelope] = field(default_factory=list)
    """Which part each envelope keeps in or out of which region, and its clearance per state."""
    camera_frame: str | None = CAMERA_FRAME
    gaze_frame: str | None = GAZE_FRAME
    info: dict[str, str] = field(default_factory=dict)
    """What the page lists about the run (mode, controller, backend, files, ccmc version)."""
    notes: list[str] = field(default_factory=list)
    """Warnings the page shows (and the CLI prints): what the view could not check or had to assume."""
    blocking_step: list[int] = field(default_factory=list)
    """Per step, the step whose diagnosis ``blocking`` shows (0: none); filled by :meth:`check`."""

    @property
    def steps(self) -> int:
        return len(self.status)

    @property
    def states(self) -> int:
        return self.steps + 1

    @property
    def title(self) -> str:
        return f"{self.task} on {self.robot.name}"

    def check(self) -> Scene:
        """Check the sizes and values (InputError naming the first problem); fill ``blocking_step``."""
        robot, n, steps = self.robot, self.robot.n, self.steps
        if steps < 1:
            raise InputError("a view needs a run of at least one step")
        if steps > MAX_VIEW_STEPS:
            raise InputError(
                f"the run has {steps} steps; a view draws at most {MAX_VIEW_STEPS} (ccmc.limits.MAX_VIEW_STEPS): "
                "simulate fewer steps"
            )
        drawn = 2 * len(robot.chain.elements) + len(robot.frames) + len(self.regions)
        if self.states * drawn > MAX_VIEW_POSES:
            raise InputError(
                f"the view would hold {self.states} states x {drawn} drawn frames, more than {MAX_VIEW_POSES} poses "
                "(ccmc.limits.MAX_VIEW_POSES): simulate fewer steps"
            )
        q = np.asarray(self.q, dtype=float)
        if q.shape != (self.states, n):
            raise InputError(f"q must have one row per state (the start and each step: {self.states}) of {n} joints")
        for k in range(self.states):
            robot.check_q(q[k])
        self.q = q
        for name, arr in (("commanded", self.commanded), ("achieved", self.achieved)):
            a = np.asarray(arr, dtype=float)
            if a.shape != (self.states, 3) or not np.all(np.isfinite(a)) or np.any(np.abs(a) > MAX_VALUE):
                raise InputError(f"{name} must be {self.states} finite positions (mm) within {MAX_VALUE:g}")
            setattr(self, name, a)
        if not (len(self.message) == len(self.blocking) == steps):
            raise InputError("status, message and blocking need one entry per step")
        robot.check_frame(self.command_frame)
        for frame in (self.camera_frame, self.gaze_frame):
            if frame is not None:
                robot.check_frame(frame)
        for port in self.ports:
            robot.check_frame(port.frame)
        self.regions = check_regions(self.regions, self.states)
        self.parts, self.envelopes = check_envelopes(self.parts, self.envelopes, self.regions, self.states)
        for part in self.parts:
            robot.check_frame(part.frame)
        self.blocking_step = _blocking_steps(self.status, self.blocking)
        return self

    def geometry(self) -> Geometry:
        """Every drawn pose, from the robot's kinematics at each state's q (see :class:`Geometry`)."""
        robot = self.robot
        chain, labels, frame_slot, frame_mount = _drawing_chain(robot)
        mounts = list(chain.mounts)
        n_regions = len(self.regions)
        slots = len(mounts) + n_regions
        poses = np.empty((self.states, slots, 3, 4))
        for k in range(self.states):
            chain.update(self.q[k])
            for s, name in enumerate(mounts):
                poses[k, s] = chain.frame_pose(name)[:3]
            for r, region in enumerate(self.regions):
                poses[k, len(mounts) + r] = region.pose_at(k)[:3]
            if not np.all(np.isfinite(poses[k])) or np.any(np.abs(poses[k]) > MAX_VALUE):
                broken = [s for s in range(len(mounts)) if not np.all(np.abs(poses[k, s]) <= MAX_VALUE)]
                bad = labels[broken[0]] if broken else "a region"
                when = "at the start" if k == 0 else f"after step {k}"
                raise InputError(
                    f"the pose of {bad} {when} is not finite or beyond {MAX_VALUE:g} mm: it cannot be drawn"
                )
        origins = poses[:, : len(mounts), :, 3]
        shafts, distance = self._shafts(poses, frame_slot)
        view = self._view_lengths(poses, frame_slot)
        points = [origins.reshape(-1, 3), self.commanded, self.achieved]
        points += [np.array([p.position for p in self.ports]).reshape(-1, 3), shafts.reshape(-1, 3)]
        for r, region in enumerate(self.regions):  # a bounded region's box at each of its poses
            corners = region.corners()
            if corners is not None:
                placed = poses[:, len(mounts) + r] if region.moves else poses[:1, len(mounts) + r]
                points.append(np.einsum("kij,cj->kci", placed[:, :, :3], corners).reshape(-1, 3)
                              + np.repeat(placed[:, :, 3], 8, axis=0))  # fmt: skip
        cloud = np.concatenate(points)
        lo, hi = cloud.min(axis=0), cloud.max(axis=0)
        center = (lo + hi) / 2
        radius = max(float(np.linalg.norm(hi - lo)) / 2, 10.0)
        for r, region in enumerate(self.regions):
            if region.kind == "half-space":  # drawn around the point of its plane nearest the centre
                at = poses[:, len(mounts) + r]
                normal = at[:, :, 2]
                depth = np.einsum("ki,ki->k", normal, center - at[:, :, 3])
                at[:, :, 3] = center - depth[:, None] * normal
        view = np.where(view > 0, view, 0.15 * radius)
        return Geometry(
            poses=poses,
            frame_slot=frame_slot,
            frame_mount=frame_mount,
            region_slot=list(range(len(mounts), slots)),
            shafts=shafts,
            port_distance=distance,
            view_length=view,
            center=center,
            radius=radius,
        )

    def _shafts(self, poses: Array, frame_slot: dict[str, int]) -> tuple[Array, Array]:
        """Each port's shaft from the instrument frame's origin along its z-axis to past the port."""
        from ccmc.terms.rcm import port_distance

        shafts = np.zeros((self.states, len(self.ports), 2, 3))
        distance = np.zeros((self.states, len(self.ports)))
        T = np.eye(4)
        for j, port in enumerate(self.ports):
            s = frame_slot[port.frame]
            for k in range(self.states):
                T[:3] = poses[k, s]
                p, z = T[:3, 3], T[:3, 2]
                t = float(z @ (port.position - p))  # where the port is along the shaft
                pad = max(0.25 * abs(t), 10.0)
                ends = (0.0, t + pad) if t >= 0 else (t - pad, 0.0)
                shafts[k, j] = [p + ends[0] * z, p + ends[1] * z]
                distance[k, j] = port_distance(T, port.position)
        return shafts, distance

    def _view_lengths(self, poses: Array, frame_slot: dict[str, int]) -> Array:
        """Length of the view cone per state: the gaze point's depth along the camera's z (0: none)."""
        view = np.zeros(self.states)
        if self.camera_frame is None or self.gaze_frame is None:
            return view
        cam, gaze = poses[:, frame_slot[self.camera_frame]], poses[:, frame_slot[self.gaze_frame]]
        return np.einsum("ki,ki->k", cam[:, :, 2], gaze[:, :, 3] - cam[:, :, 3])


def _drawing_chain(robot: Robot) -> tuple[Chain, list[str], dict[str, int], dict[str, int]]:
    """A copy of the robot's chain with a frame before and after every joint, and its named frames.

    Returns the chain (its frames in slot order), a label per slot (for messages), the slot of
    each named frame, and the slot of the joint frame each is mounted on (-1: the base).
    """
    elements = robot.chain.elements
    mounts: dict[str, FrameMount] = {}
    labels: list[str] = []
    for i, e in enumerate(elements):
        joint = robot.joint_names[e.joint]
        mounts[f"before {i}"] = FrameMount(i - 1, e.before)
        mounts[f"after {i}"] = FrameMount(i, np.eye(4))
        labels += [f"joint {joint!r} (before its transform)", f"joint {joint!r}"]
    frame_slot: dict[str, int] = {}
    frame_mount: dict[str, int] = {}
    for name, mount in robot.chain.mounts.items():
        frame_slot[name] = len(mounts)
        frame_mount[name] = -1 if mount.segment < 0 else 2 * mount.segment + 1
        mounts[f"frame {len(frame_slot)}"] = mount
        labels.append(f"frame {name!r}")
    return Chain(list(elements), mounts, robot.n), labels, frame_slot, frame_mount


def _blocking_steps(status: Sequence[str], blocking: Sequence[tuple[str, ...]]) -> list[int]:
    """Per step, the step whose blocking rows apply to it: its own, or, through a stretch of
    infeasible steps that were not diagnosed again (the same q and command), the first one's."""
    out: list[int] = []
    last = 0
    for k, (s, rows) in enumerate(zip(status, blocking, strict=True), start=1):
        if rows:
            last = k
        elif s != "infeasible" or k == 1 or status[k - 2] != "infeasible":
            last = 0
        out.append(last)
    return out


def scene_from_trajectory(
    run: Trajectory,
    *,
    controller: Controller | None = None,
    regions: Sequence[Region] | None = None,
    camera_frame: str | None = CAMERA_FRAME,
    gaze_frame: str | None = GAZE_FRAME,
) -> Scene:
    """The scene of a simulated run (:func:`ccmc.simulate.simulate`).

    The ports and the envelopes (regions, parts, clearances) come from ``controller`` (one for
    the run's robot and task: give the run's own to draw the scene poses and envelope changes
    set on it; else one is built here); ``regions`` adds more. A camera or gaze frame the robot
    does not have is not drawn (None: never).
    """
    from ccmc.controller import Controller

    robot = run.robot
    if controller is None:
        controller = Controller(robot, run.task)
    elif not isinstance(controller, Controller) or controller.robot.joint_names != robot.joint_names:
        raise InputError("controller must be a ccmc.Controller for the run's robot (the same joints)")
    start = robot.fk(run.q0, run.command_frame)[:3, 3]
    q = np.vstack([run.q0, run.q])
    envelopes = task_envelopes(controller, q)
    info: dict[str, Any] = {
        "mode": run.mode,
        "controller": run.controller,
        "backend": run.backend or "",
        "task file": run.task.source.file if run.task.source else "",
        "robot file": robot.source,
    }
    return drawn_scene(
        robot,
        controller,
        envelopes,
        task=run.task.name,
        command_frame=run.command_frame,
        q=q,
        status=[r.status for r in run.results],
        message=[r.message for r in run.results],
        blocking=[tuple(r.blocking) for r in run.results],
        commanded=np.vstack([start, run.desired[:, :3, 3]]),
        achieved=np.vstack([start, run.achieved[:, :3, 3]]),
        info=info,
        extra_regions=regions or (),
        camera_frame=camera_frame,
        gaze_frame=gaze_frame,
    )


def drawn_scene(
    robot: Robot,
    controller: Controller,
    envelopes: Envelopes,
    *,
    task: str,
    command_frame: str,
    q: Array,
    status: list[str],
    message: list[str],
    blocking: list[tuple[str, ...]],
    commanded: Array,
    achieved: Array,
    info: dict[str, Any],
    notes: Sequence[str] = (),
    extra_regions: Sequence[Region] = (),
    camera_frame: str | None = CAMERA_FRAME,
    gaze_frame: str | None = GAZE_FRAME,
) -> Scene:
    """A run's states and step outcomes with what ``controller`` draws around them (its ports,
    ``envelopes``: regions, parts, clearances), checked: the one place the three inputs of a
    view (a run in memory, a run's files, a step log) become a :class:`Scene`. ``info`` values
    that are empty are left out; ``notes`` come before the envelopes' own."""
    return Scene(
        robot=robot,
        task=task,
        command_frame=command_frame,
        q=q,
        status=status,
        message=message,
        blocking=blocking,
        commanded=commanded,
        achieved=achieved,
        ports=task_ports(controller.compiled),
        regions=[*envelopes.regions, *extra_regions],
        parts=envelopes.parts,
        envelopes=envelopes.envelopes,
        camera_frame=known_frame(robot, camera_frame),
        gaze_frame=known_frame(robot, gaze_frame),
        info={k: str(v) for k, v in info.items() if v},
        notes=[*notes, *envelopes.notes],
    ).check()


def known_frame(robot: Robot, frame: str | None) -> str | None:
    """``frame`` checked; a default name (``camera``, ``gaze``) the robot does not have is None."""
    if frame in (CAMERA_FRAME, GAZE_FRAME) and frame not in robot.chain.mounts:
        return None
    return None if frame is None else robot.check_frame(frame)
