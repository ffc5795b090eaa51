"""Where the loop's records go: JSON lines on a text stream (stdout), errors also as text."""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable
from typing import Any, TextIO

from ccmc.errors import CcmcError
from ccmc.teleop.sources import CommandSource

Record = dict[str, Any]
Sink = Callable[[Record], None]
"""Receives each record (a dict), in the loop's thread."""


class OutputClosedError(CcmcError):
    """The output cannot be written any more (the reader went away, the disk is full)."""


class JsonLinesSink:
    """Write each record as one JSON line (flushed); error records also as text to ``errors``.

    With a source that can reply (UDP), every line after ``ready`` is also sent back to
    the sender of the last message. A failed write raises :class:`OutputClosedError`; a
    failure to write ``errors`` (stderr) is ignored.
    """

    def __init__(self, stream: TextIO, source: CommandSource | None = None, errors: TextIO | None = None) -> None:
        self.stream = stream
        self.source = source
        self.errors = errors

    def __call__(self, record: Record) -> None:
        try:
            line = json.dumps(record, separators=(",", ":"), allow_nan=False)
        except (TypeError, ValueError) as exc:  # a bug, not a closed output: the loop ends as an internal error
            raise RuntimeError(f"a {record.get('type')} record cannot be written as JSON: {exc}") from None
        try:
            self.stream.write(line + "\n")
            self.stream.flush()
        except (OSError, ValueError) as exc:  # ValueError: a closed file
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            raise OutputClosedError(reason) from None
        if self.errors is not None and record["type"] == "error":
            where = f"line {record['line']}: " if record.get("line") is not None else ""
            with contextlib.suppress(OSError, ValueError):
                self.errors.write(f"teleop: {where}{record['error']}\n")
                self.errors.flush()
        if self.source is not None and record["type"] != "ready":
            self.source.reply(line + "\n")
