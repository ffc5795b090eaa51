"""Values and names quoted in messages: cut short, so that no message grows with the input."""

from __future__ import annotations

from typing import Any

MAX_SHOWN = 60
"""Longest value (its repr) or name a message quotes; longer ones are cut with '...'."""


def cut(text: str, limit: int = MAX_SHOWN) -> str:
    """``text`` for a message, cut to ``limit`` characters with '...'."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


def shown(value: Any, limit: int = MAX_SHOWN) -> str:
    """``repr(value)`` for a message, cut to about ``limit`` characters."""
    if isinstance(value, str) and len(value) > limit:
        return repr(value[: limit - 3]) + "..."
    if isinstance(value, list | dict) and len(value) > limit:
        return f"<a {type(value).__name__} of {len(value)} entries>"
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
