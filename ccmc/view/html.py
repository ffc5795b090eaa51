"""A :class:`~ccmc.view.scene.Scene` as one self-contained HTML page (the ``ccmc view`` file).

The page inlines everything it uses: three.js (``assets/three.min.js``, vendored from npm with
its licence, see ``tools/three/build.sh``), the viewer script and style, and the scene's data
as JSON in which every array is little-endian binary in base64 (poses as float32, joint values
as float64). It fetches nothing, so it opens offline from a file. Text from the run (names,
messages) is JSON-escaped so that it cannot end the script element, and the viewer only sets it
as text.
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
from functools import cache
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ccmc.errors import InputError
from ccmc.result import STATUSES
from ccmc.view.envelopes import AT_MARGIN
from ccmc.view.scene import Geometry, Scene

if TYPE_CHECKING:
    from ccmc.controller import Controller
    from ccmc.output import Outputs
    from ccmc.simulate import Trajectory
    from ccmc.view.regions import Region

FORMAT = 1
"""Version of the data the page embeds (``format`` in it)."""

_PLACEHOLDER = re.compile(r"\{\{(\w+)\}\}")
_UNSAFE_IN_SCRIPT = re.compile(r"</script|<!--", re.IGNORECASE)


@cache
def asset(name: str) -> str:
    """The text of ``ccmc/view/assets/<name>`` (package data)."""
    return resources.files("ccmc.view").joinpath("assets", name).read_text(encoding="utf-8")


def _b64(values: Any, dtype: str) -> str:
    return base64.b64encode(np.ascontiguousarray(values, dtype=dtype).tobytes()).decode("ascii")


def _number(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def grid_step(radius: float) -> float:
    """A round grid square (1, 2 or 5 times a power of ten, mm) of about a fifth of ``radius``."""
    target = max(radius / 5.0, 1e-6)
    power = 10.0 ** math.floor(math.log10(target))
    return next(m * power for m in (1.0, 2.0, 5.0, 10.0) if m * power >= target)


def page_data(scene: Scene, geometry: Geometry | None = None) -> dict[str, Any]:
    """The JSON the page embeds: everything it draws and lists, per state and per step."""
    from ccmc import __version__

    g = geometry or scene.geometry()
    robot = scene.robot
    joints = []
    elements = robot.chain.elements
    for i, e in enumerate(elements):
        j = e.joint
        joints.append(
            {
                "name": robot.joint_names[j],
                "type": "prismatic" if robot.prismatic[j] else "revolute",
                "axis": e.kind[1],
                "locked": bool(robot.locked[j]),
                "lock": _number(robot.lock.get(robot.joint_names[j], 0.0)),
                "passive": bool(robot.passive[j]),
                "lower": _number(float(robot.lower[j])),
                "upper": _number(float(robot.upper[j])),
                "unit": "mm" if robot.prismatic[j] else "rad",
                "index": j,
                "before": 2 * i,
                "after": 2 * i + 1,
            }
        )
    order = [e.joint for e in elements]  # the table and the plot list joints in chain order
    frames = [
        {"name": f, "slot": g.frame_slot[f], "mount": g.frame_mount[f], "command": f == scene.command_frame}
        for f in robot.frames
    ]
    regions = []
    notes = list(scene.notes)
    for region, slot in zip(scene.regions, g.region_slot, strict=True):
        entry: dict[str, Any] = {
            "name": region.name,
            "kind": region.kind,
            "keep": region.keep,
            "margin": region.margin,
            "size": list(region.size),
            "slot": slot,
            "bounded": region.bounded,
            "closed": region.closed,
            "scene": region.scene,
            "enabled": region.enabled,
            # per drawn state, when the envelope changes during the run (else null: the two above)
            "margins": None if region.margins is None else _b64(region.margins, "<f4"),
            "enabled_states": None if region.enabled_states is None else _b64(region.enabled_states, "u1"),
        }
        if region.kind in ("polytope", "mesh"):
            try:
                vertices, faces = region.mesh(clip=_view_cube(g, slot))
            except InputError as exc:  # an unbounded polytope that does not reach the view
                notes.append(f"region '{region.name}' is not drawn: {exc} (cut to the view's extent)")
                vertices, faces = np.zeros((0, 3)), np.zeros((0, 3))
            entry["vertices"] = _b64(vertices, "<f4")
            entry["faces"] = _b64(faces, "<u4")
        regions.append(entry)
    slots = g.frame_slot
    parts = [
        {"name": p.name, "frame": p.frame, "slot": slots[p.frame], "points": p.points.tolist(), "radius": p.radius}
        for p in scene.parts
    ]
    envelopes = [
        {
            "name": e.name,
            "keep": e.keep,
            "part": e.part,
            "region": e.region,
            "margin": e.margin,
            "clearance": _b64(e.clearance, "<f4") if len(e.clearance) else None,
            "at_margin": AT_MARGIN,
        }
        for e in scene.envelopes
    ]
    info = [["task", scene.task], ["robot", robot.name], ["steps", str(scene.steps)]]
    info += [[k, v] for k, v in scene.info.items()]
    info.append(["view by ccmc", __version__])
    return {
        "format": FORMAT,
        "title": scene.title,
        "info": info,
        "units": "mm",
        "states": scene.states,
        "steps": scene.steps,
        "slots": int(g.poses.shape[1]),
        "poses": _b64(g.poses, "<f4"),
        "joints": joints,
        "q": _b64(scene.q[:, order], "<f8"),  # in the joints' (chain) order
        "frames": frames,
        "status": list(scene.status),
        "message": [_message(m) for m in scene.message],
        "blocking": [list(b) for b in scene.blocking],
        "blocking_step": list(scene.blocking_step),
        "meanings": dict(STATUSES),
        "commanded": _b64(scene.commanded, "<f4"),
        "achieved": _b64(scene.achieved, "<f4"),
        "camera": None if scene.camera_frame is None else {"slot": g.frame_slot[scene.camera_frame]},
        "gaze": None if scene.gaze_frame is None else {"slot": g.frame_slot[scene.gaze_frame]},
        "view_length": _b64(g.view_length, "<f4"),
        "ports": [
            {
                "name": p.name,
                "frame": p.frame,
                "position": [float(v) for v in p.position],
                "bound": p.bound,
                "shaft": _b64(g.shafts[:, i], "<f4"),
                "distance": _b64(g.port_distance[:, i], "<f4"),
            }
            for i, p in enumerate(scene.ports)
        ],
        "regions": regions,
        "parts": parts,
        "envelopes": envelopes,
        "center": [float(v) for v in g.center],
        "radius": g.radius,
        "grid": grid_step(g.radius),
        "notes": notes,
    }


def _view_cube(g: Geometry, slot: int) -> tuple[Any, float]:
    """The cube around the view's extent in the frame of the region at ``slot`` (at the start):
    where an unbounded polytope is cut."""
    R, p = g.poses[0, slot, :, :3], g.poses[0, slot, :, 3]
    return R.T @ (g.center - p), 1.2 * g.radius


def _message(message: str) -> str:
    """A step's message without its blocking rows (the page lists those itself)."""
    return message.split("; blocking: ")[0]


def _json_for_script(data: Any) -> str:
    """JSON that is safe inside a ``<script>`` element: no ``<``, ``>`` or ``&`` (escaped as \\u00xx)."""
    text = json.dumps(data, ensure_ascii=True, allow_nan=False, separators=(",", ":"))
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def _script(name: str) -> str:
    text = asset(name)
    if _UNSAFE_IN_SCRIPT.search(text):  # a packaging mistake, not a user's: say so plainly
        raise RuntimeError(f"ccmc/view/assets/{name} contains '</script' or '<!--' and cannot be inlined")
    return text


def render_html(scene: Scene) -> str:
    """The page of ``scene`` as text (UTF-8 when written)."""
    from ccmc import __version__

    values = {
        "title": html.escape(f"{scene.title} - ccmc view"),
        "version": html.escape(__version__),
        "style": asset("viewer.css"),
        "data": _json_for_script(page_data(scene)),
        "three": _script("three.min.js"),
        "app": _script("viewer.js"),
    }
    # one pass: a value is never searched for placeholders again
    return _PLACEHOLDER.sub(lambda m: values[m.group(1)], asset("page.html"))


def write_scene(scene: Scene, path: str | Path, *, outputs: Outputs | None = None) -> Path:
    """Write the page of ``scene`` to ``path``, whole or not at all (:class:`ccmc.output.Outputs`).

    With ``outputs`` the file joins that set (added if it is not yet) and is renamed into place
    by its ``commit``; otherwise it is committed here. Returns ``path``.
    """
    from ccmc.output import Outputs

    target = Path(path)
    if outputs is None:
        with Outputs() as own:
            write_scene(scene, target, outputs=own)
            own.commit()
        return target
    if target not in outputs:
        outputs.add(target, "the view")
    outputs.write_text(target, render_html(scene))
    return target


def write_html(
    run: Trajectory,
    path: str | Path,
    *,
    outputs: Outputs | None = None,
    controller: Controller | None = None,
    regions: list[Region] | None = None,
    camera_frame: str | None = "camera",
    gaze_frame: str | None = "gaze",
) -> Path:
    """Write the view of a simulated run (:func:`ccmc.simulate.simulate`) to ``path``.

    One self-contained HTML file that opens offline in a browser and animates the run. Its
    ports and safety envelopes are the task's as ``controller`` has them (a
    :class:`ccmc.Controller` for the run's robot and task: give the run's own to draw the scene
    poses set on it; else one is built); ``regions`` adds keep-in / keep-out regions.
    ``camera_frame`` and ``gaze_frame`` name the frames drawn with a view cone and as the gaze
    point (by default ``camera`` and ``gaze``, when the robot has them; None: not drawn).
    """
    from ccmc.view.scene import scene_from_trajectory

    scene = scene_from_trajectory(
        run, controller=controller, regions=regions, camera_frame=camera_frame, gaze_frame=gaze_frame
    )
    return write_scene(scene, path, outputs=outputs)
