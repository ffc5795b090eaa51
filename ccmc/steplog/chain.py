"""The hash chain of a step log: every line seals its content and the line before it.

A line of a format-2 log is one JSON object that ends with ``"prev":"<P>","chain":"<C>"}``:
``P`` is the previous line's ``C`` (64 zeros for the header) and ``C`` is the SHA-256, or
with a key the HMAC-SHA256, of the line's text up to ``,"chain":`` closed by ``}``, that is
of the record with its ``prev`` and without its ``chain``, as UTF-8 bytes. Changing a byte
of a line breaks its own ``C``; deleting, inserting, duplicating or moving a line breaks the
``P`` of the line after it. The closing record is chained like every other line.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import re
from typing import Any

GENESIS = "0" * 64
"""The ``prev`` of a log's header: no line comes before it."""

PLAIN = "sha256"
KEYED = "hmac-sha256"
HASHES = (PLAIN, KEYED)
"""The values of the header's ``hash`` field: how ``chain`` is computed."""

MIN_KEY_BYTES = 16

_TAIL = re.compile(rb',"chain":"([0-9a-f]{64})"\}')
_TAIL_BYTES = 76


class Chain:
    """Computes the ``chain`` of a line's content: SHA-256, or HMAC-SHA256 with ``key``."""

    def __init__(self, key: bytes | None = None) -> None:
        if key is not None and len(key) < MIN_KEY_BYTES:
            raise ValueError(f"a log key needs at least {MIN_KEY_BYTES} bytes, got {len(key)}")
        self._key = key

    @property
    def name(self) -> str:
        return KEYED if self._key is not None else PLAIN

    def digest(self, content: bytes) -> str:
        if self._key is None:
            return hashlib.sha256(content).hexdigest()
        return hmac.new(self._key, content, hashlib.sha256).hexdigest()

    def matches(self, content: bytes, chain: str) -> bool:
        return hmac.compare_digest(self.digest(content), chain)

    def seal(self, record: dict[str, Any], prev: str) -> tuple[str, str]:
        """The line (with its newline) for ``record`` after a line whose chain is ``prev``; its chain."""
        content = json.dumps({**record, "prev": prev}, allow_nan=False, separators=(",", ":"))
        chain = self.digest(content.encode())
        return f'{content[:-1]},"chain":"{chain}"}}\n', chain


def unseal(line: bytes) -> tuple[bytes, str] | None:
    """A sealed line's content (the bytes its chain covers) and its chain; None if not sealed.

    ``line`` is without its newline.
    """
    tail = _TAIL.fullmatch(line[-_TAIL_BYTES:])
    if tail is None or len(line) <= _TAIL_BYTES:
        return None
    return line[:-_TAIL_BYTES] + b"}", tail.group(1).decode()
