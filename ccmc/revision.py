"""A counter of changes to what the fast path reads from terms and robots.

:class:`~ccmc.fused.FusedTask` lays the terms' weights and bounds and the robot's joint
limits out into constant matrices once. Those attributes are :class:`Watched`: assigning one
(``set_weights``, a stage's new bound, ``robot.upper = ...``) bumps :func:`revision`, and a
fused task whose recorded revision is behind checks its own terms and lays them out again
before its next step. Changing an array in place (``robot.upper[0] = 5``) is not seen: assign
a new array.
"""

from __future__ import annotations

from typing import Any

_count = 0


def revision() -> int:
    """How many Watched attributes have been assigned, anywhere, so far."""
    return _count


class Watched:
    """A data attribute whose assignment bumps :func:`revision` (a descriptor)."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.slot = f"_watched_{name}"
        self.public = name

    def __get__(self, obj: Any, objtype: type | None = None) -> Any:
        if obj is None:
            return self
        try:
            return obj.__dict__[self.slot]
        except KeyError:
            raise AttributeError(self.public) from None

    def __set__(self, obj: Any, value: Any) -> None:
        global _count
        obj.__dict__[self.slot] = value
        _count += 1
