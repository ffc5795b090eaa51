"""The robot and task files of a sweep, carried to the workers as bytes.

Workers on another machine may not see the driver's files, and a file changed on disk during
a sweep must not change its runs: the driver reads each robot file (with the files it
``extend``s) and each task file once, and every worker builds its robots and tasks from those
bytes. A robot's files are written into a private temporary folder of the worker, in the same
layout (an ``extend`` names a file in its folder or below), and loaded from there.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from ccmc.limits import MAX_SPEC_BYTES
from ccmc.robot import Robot
from ccmc.spec.files import read_bounded
from ccmc.spec.loader import Source, parse_source


@dataclass(frozen=True)
class ShippedFile:
    """One file's bytes, under its path relative to the folder of the first file of its group."""

    relative: str
    data: bytes


@dataclass(frozen=True)
class RobotFile:
    """A robot file as the sweep read it: its path, the files of its extend chain, a hash of them."""

    path: str
    files: tuple[ShippedFile, ...]
    sha256: str

    @classmethod
    def read(cls, path: str | Path) -> RobotFile:
        from ccmc.robot_file import robot_files

        chain = robot_files(path)  # SpecError for a file that is not a robot file, or a bad extend
        top = chain[0].parent
        shipped = []
        digest = hashlib.sha256()
        for file in chain:
            data = read_bounded(file, MAX_SPEC_BYTES)
            relative = file.relative_to(top).as_posix() if file.is_relative_to(top) else file.name
            shipped.append(ShippedFile(relative, data))
            digest.update(relative.encode() + b"\0" + hashlib.sha256(data).digest())
        return cls(str(path), tuple(shipped), digest.hexdigest())

    def load(self) -> Robot:
        """The robot, built from the shipped bytes (once per worker and file: see :func:`load_shipped_robot`)."""
        return load_shipped_robot(self)


@dataclass(frozen=True)
class TaskFile:
    """A task file as the sweep read it: its path, bytes and their hash."""

    path: str
    data: bytes
    sha256: str = field(default="")

    @classmethod
    def read(cls, path: str | Path) -> TaskFile:
        from ccmc.spec.loader import load_source

        load_source(path)  # a located SpecError for a file that cannot be read as YAML
        data = read_bounded(path, MAX_SPEC_BYTES)
        return cls(str(path), data, hashlib.sha256(data).hexdigest())

    def source(self) -> Source:
        """The file's data with positions, parsed from the shipped bytes (errors name the original path)."""
        return parse_source(self.data, self.path)


_FOLDERS: dict[str, Path] = {}
"""Per process: the folder each shipped robot (by hash) was written into."""


def load_shipped_robot(robot: RobotFile) -> Robot:
    """Write the robot's files into a temporary folder of this process (once) and load it from there."""
    from ccmc.robot_file import load_robot

    folder = _FOLDERS.get(robot.sha256)
    if folder is None:
        folder = Path(tempfile.mkdtemp(prefix="ccmc-sweep-robot-"))
        for shipped in robot.files:
            target = folder / shipped.relative
            target.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(target, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "wb") as fh:
                fh.write(shipped.data)
        _FOLDERS[robot.sha256] = folder
    return load_robot(folder / robot.files[0].relative)
