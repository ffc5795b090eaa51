"""What every objective and constraint entry of a task file has: ``name`` and ``when``."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from ccmc.spec.base import Spec

When = Literal["always", "redundant", "deficient"]
"""Table I's r,d column: the entry applies to redundant robots, deficient ones, or always."""


class TermSpec(Spec):
    """The fields every objective and constraint entry has: ``name`` and ``when`` (a kind of
    one's own derives from this, or from :class:`~ccmc.spec.task.FrameTermSpec`; see
    docs/extending.md)."""

    name: str | None = Field(None, description="name used in results and messages (default: derived)")
    when: When = Field("always", description="Table I's r,d column: redundant, deficient or always")
