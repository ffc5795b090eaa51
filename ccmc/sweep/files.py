"""The robot and task files of a sweep, carried to the workers as bytes.

Workers on another machine may not see the driver's files, and a file changed on disk during
a sweep must not change its runs: the driver reads each robot file (with the files it
``extend``s) and each task file once, and every worker builds its robots and tasks from those
bytes. A robot's files are written into a private temporary folder of the worker, in the same
layout (an ``extend`` names a file in its folder or below), and loaded from there. So are the
mesh files a task's regions name (``region: {mesh: {file: ...}}``, in the task file's folder
or below), unless the worker finds the very same bytes at the task file's own place.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ccmc.limits import MAX_SPEC_BYTES
from ccmc.robot import Robot
from ccmc.spec.files import UnreadableFileError, read_bounded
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
    """A task file as the sweep read it: its path, bytes, the mesh files it names, a hash of them."""

    path: str
    data: bytes
    sha256: str = field(default="")
    meshes: tuple[ShippedFile, ...] = ()
    """Mesh files of its regions, relative to the task file's folder."""

    @classmethod
    def read(cls, path: str | Path) -> TaskFile:
        from ccmc.spec.loader import load_source

        source = load_source(path)  # a located SpecError for a file that cannot be read as YAML
        data = read_bounded(path, MAX_SPEC_BYTES)
        meshes = tuple(_read_meshes(Path(path).parent, source.data))
        digest = hashlib.sha256(data)
        for mesh in meshes:  # a task without meshes keeps the plain hash of its bytes
            digest.update(b"\0" + mesh.relative.encode() + b"\0" + hashlib.sha256(mesh.data).digest())
        return cls(str(path), data, digest.hexdigest(), meshes)

    def source(self) -> Source:
        """The file's data with positions, parsed from the shipped bytes (errors name the original
        path; with meshes, the path of a copy where the original's meshes are not these bytes)."""
        return parse_source(self.data, str(self.location()))

    def location(self) -> Path:
        """Where this process reads the task from: its own path, or a private copy beside its meshes."""
        if not self.meshes:
            return Path(self.path)
        found = _FOLDERS.get(self.sha256 + self.path)
        if found is None:
            found = Path(self.path) if self._original_is_same() else self.write_copy(Path(tempfile.mkdtemp(
                prefix="ccmc-sweep-task-")))  # fmt: skip
            _FOLDERS[self.sha256 + self.path] = found
        return found

    def _original_is_same(self) -> bool:
        folder = Path(self.path).parent
        try:
            return all(read_bounded(folder / m.relative, len(m.data)) == m.data for m in self.meshes)
        except (OSError, ValueError, UnreadableFileError):
            return False

    def write_copy(self, folder: Path, data: bytes | None = None) -> Path:
        """Write the task file (or ``data`` in its place) and its meshes into ``folder``; its path."""
        target = folder / Path(self.path).name
        _write_new(target, self.data if data is None else data)
        for mesh in self.meshes:
            _write_new(folder / mesh.relative, mesh.data)
        return target


def _mesh_names(data: Any) -> Iterator[str]:
    """Every ``mesh: {file: NAME}`` in a task file's data (constraints, stages)."""
    if isinstance(data, dict):
        mesh = data.get("mesh")
        if isinstance(mesh, dict) and isinstance(mesh.get("file"), str):
            yield mesh["file"]
        for value in data.values():
            yield from _mesh_names(value)
    elif isinstance(data, list):
        for value in data:
            yield from _mesh_names(value)


def _read_meshes(folder: Path, data: Any) -> Iterator[ShippedFile]:
    """The mesh files a task names that are readable files in its folder or below (anything
    else is left to the task's own checks, which report it where it is written)."""
    from ccmc.envelope.mesh import MAX_MESH_BYTES

    seen: set[str] = set()
    base = folder.resolve()
    for name in _mesh_names(data):
        try:
            file = (base / name).resolve()
            if "\0" in name or Path(name).is_absolute() or not file.is_relative_to(base) or not file.is_file():
                continue
            relative = file.relative_to(base).as_posix()
            if relative in seen:
                continue
            seen.add(relative)
            yield ShippedFile(relative, read_bounded(file, MAX_MESH_BYTES))
        except (OSError, ValueError, RuntimeError, UnreadableFileError):
            continue


def _write_new(target: Path, data: bytes) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(target, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)


_FOLDERS: dict[str, Path] = {}
"""Per process: the folder each shipped robot (by hash) was written into, and the path each
task with meshes (by hash and path) is read from."""


def load_shipped_robot(robot: RobotFile) -> Robot:
    """Write the robot's files into a temporary folder of this process (once) and load it from there."""
    from ccmc.robot_file import load_robot

    folder = _FOLDERS.get(robot.sha256)
    if folder is None:
        folder = Path(tempfile.mkdtemp(prefix="ccmc-sweep-robot-"))
        for shipped in robot.files:
            _write_new(folder / shipped.relative, shipped.data)
        _FOLDERS[robot.sha256] = folder
    return load_robot(folder / robot.files[0].relative)
