"""Explicit state: what may change after a robot is built or a task compiled, and who hears of it.

A controller lays a robot's limits and its terms' weights and bounds out once (the fast
path's matrices) and must never step with stale ones. So every value that may change at run
time is a :class:`Watched` attribute: assigning it validates the new value (the owner's
``_check_<name>``, which returns what is stored: an owned, read-only array, a checked bound)
and bumps the owner's :class:`Revision`, a counter the controller compares before each step.
Arrays handed out are read-only, so an in-place write (``robot.upper[0] = 5``) raises instead
of going unseen, and :class:`Sealed` objects refuse the assignment of anything else a caller
could reach (``robot.n = 3``), which the controller could not follow.
"""

from __future__ import annotations

from typing import Any, ClassVar


class Revision:
    """A count of changes to the state of one robot, or of the terms of one compiled task."""

    __slots__ = ("count",)

    def __init__(self) -> None:
        self.count = 0

    def bump(self) -> None:
        self.count += 1


class Watched:
    """A data attribute whose assignment is validated and bumps the owner's ``revision``.

    The owner may define ``_check_<name>(value) -> stored value`` (raising
    :class:`~ccmc.errors.InputError` for a bad one); the owner's ``revision`` attribute, when
    it has one, is bumped after the value is stored.
    """

    def __set_name__(self, owner: type, name: str) -> None:
        self.slot = f"_watched_{name}"
        self.public = name
        self.check = f"_check_{name}"

    def __get__(self, obj: Any, objtype: type | None = None) -> Any:
        if obj is None:
            return self
        try:
            return obj.__dict__[self.slot]
        except KeyError:
            raise AttributeError(self.public) from None

    def __set__(self, obj: Any, value: Any) -> None:
        check = getattr(obj, self.check, None)
        if check is not None:
            value = check(value)
        obj.__dict__[self.slot] = value
        revision = obj.__dict__.get("revision")
        if revision is not None:
            revision.bump()


class Sealed:
    """After :meth:`seal`, the public attributes in ``FIXED`` can no longer be reassigned.

    They describe structure that a compiled problem was built from (a robot's joints, a term's
    rows); changing one means building anew, and the error says so. Every assignment to such an
    object passes the check, so state that changes every step lives in a plain object of its own
    (``PortRows._now``, say).
    """

    FIXED: ClassVar[frozenset[str]] = frozenset()
    REBUILD: ClassVar[str] = "build a new one"
    """What to do instead, for the error message."""
    _sealed = False

    def seal(self) -> None:
        object.__setattr__(self, "_sealed", True)

    def __setattr__(self, name: str, value: Any) -> None:
        if name in self.FIXED and self._sealed:
            raise AttributeError(f"{type(self).__name__}.{name} is fixed once built; {self.REBUILD} to change it")
        object.__setattr__(self, name, value)
