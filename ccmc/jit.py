"""numba's ``njit``, imported on first use (``pip install 'ccmc[fast]'``), else a no-op.

The compiled loops (:mod:`ccmc.kernels`, :mod:`ccmc.kinematics.compiled`,
:mod:`ccmc.backends.kkt`, ...) are plain Python under the no-op, and their callers take the
numpy forms when ``AVAILABLE`` is False.

**Lazy.** Importing numba takes about half a second, so a decorated function is a
:class:`Lazy` stand-in until one of them is first called: then numba is imported, every
function decorated so far gets its numba dispatcher, and the stand-ins in the decorating
modules' globals are replaced by the dispatchers (so compiled code calling compiled code sees
numba functions, and later calls through a module attribute go straight to numba). A command
that never steps a controller (``ccmc validate``, ``ccmc --help``) never imports numba. After
that first call ``njit`` is numba's own.

**Compiling.** numba compiles each loop once per machine and caches it on disk
(``NUMBA_CACHE_DIR``, else ``__pycache__`` beside the module); a real compile (not a cache
load) takes ~20 s for the whole set. When one starts, one line says so on stderr, once per
process; a terminal also sees the elapsed time live; when the compiling stops, one line says
how many loops took how long (:class:`CompileReport`).
"""

from __future__ import annotations

import atexit
import importlib.util
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, TextIO

AVAILABLE: bool = importlib.util.find_spec("numba") is not None
"""numba is installed (it is imported on the first call of a compiled loop)."""

COMPILE_SECONDS = 20
"""About how long compiling every loop takes (measured on the project's 2-core machine: 18-20 s)."""

IDLE_SECONDS = 0.3
"""A compile burst has ended when no loop has been compiling for this long."""

_numba_njit: Callable[..., Any] | None = None
"""numba's ``njit`` once numba is imported."""
_pending: list[Lazy] = []
_lock = threading.Lock()


class Lazy:
    """A function decorated with :func:`njit` before numba was imported: the first call of any
    such function compiles (or loads from the cache) through numba, see the module doc."""

    def __init__(self, py_func: Callable[..., Any], args: tuple[Any, ...], options: dict[str, Any]) -> None:
        self.py_func = py_func
        self.args = args
        self.options = options
        self.dispatcher: Callable[..., Any] | None = None
        self.__name__ = getattr(py_func, "__name__", "loop")
        self.__qualname__ = getattr(py_func, "__qualname__", self.__name__)
        self.__doc__ = py_func.__doc__
        self.__wrapped__ = py_func

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        target = self.dispatcher
        if target is None:
            _materialize()
            target = self.dispatcher
            assert target is not None
        return target(*args, **kwargs)

    def __repr__(self) -> str:
        state = "compiled" if self.dispatcher is not None else "not yet compiled"
        return f"<ccmc.jit.Lazy {self.__qualname__} ({state})>"


def njit(*args: Any, **kwargs: Any) -> Any:
    """``@njit`` / ``@njit(cache=True, ...)``: numba's, lazily (see the module doc)."""
    if args and callable(args[0]) and len(args) == 1 and not kwargs:
        return njit()(args[0])
    if not AVAILABLE:

        def plain(fn: Any) -> Any:
            return fn

        return plain
    if _numba_njit is not None:
        return _numba_njit(*args, **kwargs)

    def wrap(fn: Any) -> Any:
        with _lock:
            if _numba_njit is not None:  # imported meanwhile
                return _numba_njit(*args, **kwargs)(fn)
            lazy = Lazy(fn, args, kwargs)
            _pending.append(lazy)
            return lazy

    return wrap


def _plain_njit(*_args: Any, **_kwargs: Any) -> Callable[[Any], Any]:
    """The stand-in for numba's ``njit`` when numba does not import: the function itself."""
    return lambda fn: fn


def _materialize() -> None:
    """Import numba; give every pending :class:`Lazy` its dispatcher; swap them into their modules."""
    global _numba_njit
    with _lock:
        if _numba_njit is None:
            try:
                import numba
            except Exception as exc:  # installed but broken (e.g. built for another numpy)
                _say(
                    f"ccmc: numba is installed but does not import ({type(exc).__name__}: {exc}); the compiled "
                    "loops run as plain Python (slow): reinstall numba, or uninstall it for the numpy path"
                )
                _numba_njit = _plain_njit
            else:
                _install_report()
                _numba_njit = numba.njit
        pending, _pending[:] = list(_pending), []
        for lazy in pending:
            lazy.dispatcher = _numba_njit(*lazy.args, **lazy.options)(lazy.py_func)
        namespaces = {id(g): g for g in (getattr(lazy.py_func, "__globals__", None) for lazy in pending) if g}
        for namespace in namespaces.values():
            for key, value in list(namespace.items()):
                if isinstance(value, Lazy) and value.dispatcher is not None:
                    namespace[key] = value.dispatcher


# -- saying that numba compiles ----------------------------------------------------------------


def _say(line: str, stream: TextIO | None = None) -> None:
    out = stream if stream is not None else sys.stderr
    try:
        out.write(line + "\n")
        out.flush()
    except (OSError, ValueError, AttributeError):  # a closed or missing stderr: nowhere to say it
        pass


class CompileReport:
    """What the user sees while numba compiles: a line when the first compile of the process
    starts, the elapsed time live on a terminal, and a line when a burst of compiles ends.

    ``started`` / ``finished`` are called for each outermost compile (a loop calling another
    compiles both inside one outermost compile); a watcher thread ends a burst after
    ``IDLE_SECONDS`` without one, and the process's exit ends the last.
    """

    def __init__(self, stream: TextIO | None = None, clock: Callable[[], float] = time.perf_counter) -> None:
        self.stream = stream
        self.clock = clock
        self.announced = False
        self.active = 0
        self.loops = 0
        self.burst_start: float | None = None
        self.last_end = 0.0
        self.live = False
        self._cond = threading.Condition()
        self._watcher: threading.Thread | None = None

    @property
    def out(self) -> TextIO:
        return self.stream if self.stream is not None else sys.stderr

    def _terminal(self) -> bool:
        try:
            return bool(self.out.isatty())
        except (OSError, ValueError, AttributeError):
            return False

    def started(self, name: str) -> None:
        with self._cond:
            if self.burst_start is None:
                self.burst_start = self.clock()
                self.loops = 0
                if not self.announced:
                    self.announced = True
                    self._line(
                        f"ccmc: compiling the numba loops for this machine, once (about {COMPILE_SECONDS} s; "
                        "later runs load them from numba's cache)"
                    )
                self._watch()
            self.active += 1
            self._cond.notify_all()

    def finished(self) -> None:
        with self._cond:
            self.active = max(0, self.active - 1)
            self.loops += 1
            self.last_end = self.clock()
            self._cond.notify_all()

    def end_burst(self) -> None:
        """Say how long the burst took (once per burst); called by the watcher and at exit."""
        with self._cond:
            if self.burst_start is None:
                return
            elapsed = self.clock() - self.burst_start if self.active else self.last_end - self.burst_start
            loops = f"{self.loops} loop{'s' if self.loops != 1 else ''}"
            self.burst_start = None
            self._line(f"ccmc: compiled {loops} in {elapsed:.1f} s (cached for the next runs)")

    def progress(self) -> None:
        """On a terminal: the elapsed time of the burst, rewritten in place."""
        with self._cond:
            if self.burst_start is None or not self._terminal():
                return
            if self.stream is None and sys.stderr is not sys.__stderr__:
                return  # a progress bar (rich) holds stderr: the lines go above it, the live time would not
            elapsed = self.clock() - self.burst_start
            self._write(
                f"\rccmc: compiling... {elapsed:4.0f} s, {self.loops} loop{'s' if self.loops != 1 else ''} done"
            )
            self.live = True

    def _line(self, text: str) -> None:
        if self.live:
            self._write("\r\x1b[2K")
            self.live = False
        _say(text, self.out)

    def _write(self, text: str) -> None:
        try:
            self.out.write(text)
            self.out.flush()
        except (OSError, ValueError, AttributeError):
            pass

    def _watch(self) -> None:
        if self._watcher is not None and self._watcher.is_alive():
            return
        self._watcher = threading.Thread(target=self._run, name="ccmc-compile-report", daemon=True)
        self._watcher.start()

    def _run(self) -> None:
        while True:
            with self._cond:
                if self.burst_start is None:
                    return
                idle = self.active == 0 and self.clock() - self.last_end >= IDLE_SECONDS and self.loops > 0
                if not idle:
                    self._cond.wait(0.25)
                    idle = False
            if idle:
                self.end_burst()
                return
            self.progress()


_report: CompileReport | None = None


def _install_report() -> None:
    """Listen to numba's compile events (fired on a real compile only, never on a cache load)."""
    global _report
    try:
        from numba.core import event
    except ImportError:  # pragma: no cover - a numba without the event API: compile silently
        return
    report = CompileReport()

    class _Listener(event.Listener):
        depth = 0

        def on_start(self, ev: Any) -> None:
            if self.depth == 0:
                report.started(getattr(getattr(ev.data.get("dispatcher"), "py_func", None), "__name__", "loop"))
            self.depth += 1

        def on_end(self, ev: Any) -> None:
            self.depth = max(0, self.depth - 1)
            if self.depth == 0:
                report.finished()

    event.register("numba:compile", _Listener())
    atexit.register(report.end_burst)
    _report = report


__all__ = ["AVAILABLE", "CompileReport", "Lazy", "njit"]
