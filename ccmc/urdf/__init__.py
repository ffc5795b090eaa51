"""URDF import: one serial chain of a URDF (base link to tip link) as a ccmc robot file.

- :mod:`ccmc.urdf.safe_xml`: a bounded read of a regular file, expat with DOCTYPE and
  entities refused, UTF-8 only, element, depth and attribute limits, located errors;
- :mod:`ccmc.urdf.names`, :mod:`ccmc.urdf.numbers`: which names and numbers are accepted;
- :mod:`ccmc.urdf.model`, :mod:`ccmc.urdf.reader`: links, joints, the tree and the chain
  from a base link to a tip (at most :data:`ccmc.limits.MAX_JOINTS` joints);
- :mod:`ccmc.urdf.convert`: the chain as elementary transforms (a :class:`RobotDraft`);
- :mod:`ccmc.urdf.writer`, :mod:`ccmc.urdf.output`: the robot file text, every value
  quoted or written exactly, and its atomic write;
- :mod:`ccmc.urdf.importer`: :func:`import_urdf`, which checks that the file reads back as
  exactly the robot built and has the URDF's FK before writing it.
"""

from __future__ import annotations

from ccmc.limits import MAX_URDF_BYTES as MAX_BYTES
from ccmc.limits import MAX_URDF_DEPTH as MAX_DEPTH
from ccmc.limits import MAX_URDF_ELEMENTS as MAX_ELEMENTS
from ccmc.urdf.convert import CONTINUOUS_LIMIT, Conversion, convert
from ccmc.urdf.draft import DraftFrame, DraftJoint, Element, RobotDraft
from ccmc.urdf.importer import ImportedRobot, import_urdf
from ccmc.urdf.model import SUPPORTED, URDF_JOINT_TYPES, UrdfJoint, UrdfModel
from ccmc.urdf.output import OutputError
from ccmc.urdf.reader import parse_urdf, read_urdf
from ccmc.urdf.safe_xml import XmlElement, parse_xml
from ccmc.urdf.writer import robot_yaml


def urdf_to_robot_text(
    model: UrdfModel,
    base: str,
    tip: str,
    frames: dict[str, str] | None = None,
    *,
    name: str | None = None,
    continuous_limit: float = CONTINUOUS_LIMIT,
) -> tuple[str, dict[str, str], dict[str, str]]:
    """The robot file text of the chain base -> tip, its joint-name map (ccmc -> URDF) and frame map."""
    conversion = convert(model, base, tip, frames, name=name, continuous_limit=continuous_limit)
    return robot_yaml(conversion.draft), conversion.joint_names, conversion.frames


__all__ = [
    "CONTINUOUS_LIMIT",
    "MAX_BYTES",
    "MAX_DEPTH",
    "MAX_ELEMENTS",
    "SUPPORTED",
    "URDF_JOINT_TYPES",
    "Conversion",
    "DraftFrame",
    "DraftJoint",
    "Element",
    "ImportedRobot",
    "OutputError",
    "RobotDraft",
    "UrdfJoint",
    "UrdfModel",
    "XmlElement",
    "convert",
    "import_urdf",
    "parse_urdf",
    "parse_xml",
    "read_urdf",
    "robot_yaml",
    "urdf_to_robot_text",
]
