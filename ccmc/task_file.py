"""Tasks as data: load a task file into a :class:`Task` (spec plus where it came from)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ccmc.spec.loader import Source, load_source, validate
from ccmc.spec.task import TaskSpec


@dataclass
class Task:
    """A validated task spec, with its source file for error locations (None if built in Python)."""

    spec: TaskSpec
    source: Source | None = None

    @property
    def name(self) -> str:
        if self.spec.name:
            return self.spec.name
        return Path(self.source.file).stem if self.source else "task"

    @classmethod
    def from_spec(cls, spec: TaskSpec) -> Task:
        return cls(spec=spec, source=None)


def load_task(path: str | Path) -> Task:
    """Read and validate a task file; raises :class:`SpecError` with file:line:col."""
    source = load_source(path)
    spec = validate(TaskSpec, source)
    return Task(spec=spec, source=source)


def new_task(command: str, name: str | None = None, description: str | None = None) -> TaskSpec:
    """Start a task in Python; add terms with ``add_objective`` / ``add_constraint``."""
    return TaskSpec(name=name, description=description, command=command)
