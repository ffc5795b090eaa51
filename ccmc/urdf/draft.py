"""The robot an import builds, as data: what the writer emits and what the file must read back as."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True, slots=True)
class Element:
    """One elementary transform: ``kind`` (tx .. rz) by a constant (mm, rad) or a joint's name."""

    kind: str
    value: float | str
    comment: str = ""


@dataclass(frozen=True, slots=True)
class DraftJoint:
    """A joint of the robot file: limits and home (mm or rad)."""

    name: str
    lower: float
    upper: float
    home: float
    comment: str = ""


@dataclass(frozen=True, slots=True)
class DraftFrame:
    """A named frame: after a joint (or ``base`` / ``end``) times a fixed offset."""

    name: str
    after: str
    offset: tuple[Element, ...]
    description: str


@dataclass(frozen=True)
class RobotDraft:
    """A whole robot file: comment lines at the top, then name, joints, chain and frames."""

    header: tuple[str, ...]
    name: str
    description: str
    joints: tuple[DraftJoint, ...]
    chain: tuple[Element, ...]
    frames: tuple[DraftFrame, ...]

    def spec_data(self) -> dict[str, Any]:
        """The plain data a robot file with this content holds (what ``RobotSpec`` validates)."""

        def element(e: Element) -> dict[str, float | str]:
            return {e.kind: e.value}

        joints: dict[str, Any] = {}
        for j in self.joints:
            joints[j.name] = {"lower": j.lower, "upper": j.upper} | ({"home": j.home} if j.home != 0.0 else {})
        frames: dict[str, Any] = {}
        for f in self.frames:
            frames[f.name] = {"after": f.after, "description": f.description} | (
                {"offset": [element(e) for e in f.offset]} if f.offset else {}
            )
        return {
            "name": self.name,
            "description": self.description,
            "joints": joints,
            "chain": [element(e) for e in self.chain],
            "frames": frames,
        }
