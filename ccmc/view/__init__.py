"""``ccmc view``: a run as one self-contained HTML page that animates it in a browser.

:func:`write_html` writes the view of a :class:`~ccmc.simulate.Trajectory`;
:func:`~ccmc.view.run_file.scene_from_run` builds the scene of a run's CSV and JSON sidecar
(what ``ccmc view RUN.csv`` draws), :func:`scene_from_log` that of a step log, with the scene
poses and envelopes each step recorded (``ccmc view LOG.jsonl``); :func:`write_scene` writes a
scene's page. Every pose on the page is computed here by the robot's
kinematics; the page (three.js, vendored) only draws them. docs/view.md says what it shows.
"""

from ccmc.view.envelopes import DrawnEnvelope, DrawnPart, task_envelopes, task_regions
from ccmc.view.html import render_html, write_html, write_scene
from ccmc.view.log_file import scene_from_log
from ccmc.view.regions import REGION_KINDS, Region
from ccmc.view.scene import Port, Scene, scene_from_trajectory, task_ports

__all__ = [
    "REGION_KINDS",
    "DrawnEnvelope",
    "DrawnPart",
    "Port",
    "Region",
    "Scene",
    "render_html",
    "scene_from_log",
    "scene_from_trajectory",
    "task_envelopes",
    "task_ports",
    "task_regions",
    "write_html",
    "write_scene",
]
