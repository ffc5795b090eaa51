"""What the CLI keeps between runs: entries keyed by everything they were computed from.

``ccmc validate`` keeps its reports (:mod:`ccmc.validate_cache`) and ``ccmc schema`` the JSON
Schemas it generates from the pydantic models (:mod:`ccmc.cli.schema`), both answers that
take a fraction of a second to compute and are asked for again and again (pre-commit hooks,
editors). An entry is one JSON file named by the SHA-256 of its key, in a folder of its kind:
``$CCMC_CACHE_DIR/KIND``, else ``$XDG_CACHE_HOME/ccmc/KIND``, else ``~/.cache/ccmc/KIND``.
``CCMC_NO_CACHE=1`` turns every kind off. Entries are written atomically (a temporary file,
then a rename), read through :func:`ccmc.spec.files.read_bounded` (a regular file of at most
:data:`MAX_ENTRY_BYTES`: a FIFO or device put in its place is refused, not opened), and at most
:data:`MAX_ENTRIES` are kept per kind (the oldest quarter goes when there are more). Anything
wrong with an entry or the folder (missing, damaged, edited, unwritable) is a miss, never an
error: the answer is computed as if there were no cache. The folder is trusted as the user's
home is: an entry that is well formed is believed (a key that matches says only that the
inputs are the same).

:func:`code_fingerprint` is the part of every key that says which code computed the entry:
the entries' format, ccmc's version and each of its modules (size and modification time), the
Python version, and where the packages an answer may depend on are installed (the place,
size and modification time of each one's ``__init__``; absent counts).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from contextlib import suppress
from importlib.util import find_spec
from pathlib import Path
from typing import Any

from ccmc.spec.files import UnreadableFileError, read_bounded

CACHE_VERSION = 1
"""The entries' format; a change makes every earlier entry a miss."""
MAX_ENTRIES = 256
"""The most entries kept of each kind; storing one more removes the oldest quarter."""
MAX_ENTRY_BYTES = 8 * 1024 * 1024
"""The largest entry stored or read (an answer larger than that is computed each time)."""
PACKAGES = ("pydantic", "pydantic_core", "yaml", "numpy", "coal")
"""The installed packages an answer may depend on (their absence too: a mesh region needs coal)."""


def cache_folder(kind: str) -> Path | None:
    """Where entries of ``kind`` are kept, or None when the cache is off (``CCMC_NO_CACHE``)."""
    if os.environ.get("CCMC_NO_CACHE", "") not in ("", "0"):
        return None
    given = os.environ.get("CCMC_CACHE_DIR", "")
    if given:
        return Path(given) / kind
    base = os.environ.get("XDG_CACHE_HOME", "") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ccmc" / kind


def code_fingerprint() -> list[Any]:
    """The code an entry was computed by (see the module doc): about 1 ms for ccmc's ~200 modules."""
    import ccmc

    root = Path(ccmc.__file__).parent
    modules = []
    for folder, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for name in sorted(files):
            if name.endswith(".py"):
                st = os.stat(os.path.join(folder, name))
                modules.append((os.path.relpath(os.path.join(folder, name), root), st.st_size, st.st_mtime_ns))
    packages: list[tuple[str, str | None, int, int]] = []
    for name in PACKAGES:
        try:
            spec = find_spec(name)
        except (ImportError, ValueError):
            spec = None
        origin = spec.origin if spec is not None else None
        if origin and os.path.isfile(origin):
            st = os.stat(origin)
            packages.append((name, origin, st.st_size, st.st_mtime_ns))
        else:
            packages.append((name, None, 0, 0))
    return [CACHE_VERSION, ccmc.__version__, str(root), modules, sys.version, packages]


def key_of(inputs: Any) -> str:
    """The SHA-256 (hex) of ``inputs`` as JSON; ValueError if they are not JSON data."""
    return hashlib.sha256(json.dumps(inputs, ensure_ascii=True, separators=(",", ":")).encode()).hexdigest()


def read_entry(folder: Path, key: str) -> dict[str, Any] | None:
    """The entry stored under ``key`` (its data), or None: missing, unreadable, damaged, another key's."""
    try:
        data = json.loads(read_bounded(folder / f"{key}.json", MAX_ENTRY_BYTES))
    except (UnreadableFileError, ValueError, RecursionError, OSError):
        return None
    if not isinstance(data, dict) or data.get("version") != CACHE_VERSION or data.get("key") != key:
        return None
    return data


def write_entry(folder: Path, key: str, data: dict[str, Any]) -> None:
    """Store ``data`` under ``key`` (with the format and key, for :func:`read_entry`); nothing on any failure."""
    try:
        text = json.dumps({**data, "version": CACHE_VERSION, "key": key}, ensure_ascii=True, separators=(",", ":"))
    except (ValueError, TypeError):
        return
    if len(text) > MAX_ENTRY_BYTES:
        return
    import tempfile

    try:
        folder.mkdir(parents=True, exist_ok=True, mode=0o700)
        fd, temp = tempfile.mkstemp(prefix=".entry-", suffix=".tmp", dir=folder)
        try:
            with os.fdopen(fd, "w", encoding="ascii") as fh:
                fh.write(text)
            os.replace(temp, folder / f"{key}.json")
        except BaseException:
            with suppress(OSError):
                os.unlink(temp)
            raise
        _prune(folder)
    except OSError:
        return


def _prune(folder: Path) -> None:
    entries = []
    for item in os.scandir(folder):
        if item.name.endswith(".json") and item.is_file(follow_symlinks=False):
            entries.append((item.stat(follow_symlinks=False).st_mtime_ns, item.path))
    if len(entries) <= MAX_ENTRIES:
        return
    entries.sort()
    for _, path in entries[: len(entries) - (MAX_ENTRIES * 3) // 4]:
        with suppress(OSError):  # another run removed it first
            os.unlink(path)
