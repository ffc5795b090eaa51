"""The typer application object, the exit codes, and the one place CLI errors are printed.

Every failure of a command is one line on stderr, ``error: <what happened and how to fix it>``
(a spec error: one ``file:line:col: field: message`` line per problem), and an exit code from
the table below (docs/cli.md). Nothing else reaches the user: an unexpected exception prints
``error: internal error: <type>: <message> (please report)``; ``CCMC_DEBUG=1`` also prints its
traceback.
"""

from __future__ import annotations

import io
import os
import sys
import traceback
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import typer
from typer.core import TyperArgument, TyperGroup

from ccmc.errors import CcmcError, CompileError, InputError, SpecError, SpecIssue, did_you_mean
from ccmc.limits import MAX_SPEC_BYTES

try:  # typer >= 0.28 carries its own copy of click
    from typer._click import exceptions as _click_exceptions
except ImportError:  # older typer, on click itself
    from click import exceptions as _click_exceptions  # type: ignore[no-redef,import-not-found,unused-ignore]

UsageError = _click_exceptions.UsageError
ClickException = _click_exceptions.ClickException
NoArgsIsHelpError: type[Exception] | None = getattr(_click_exceptions, "NoArgsIsHelpError", None)

EXIT_OK = 0
"""The command did what was asked."""
EXIT_USAGE = 1
"""The command line is wrong: an unknown command or option, a missing argument, a value that is
not a number, out of range or not one of the choices (``InputError``)."""
EXIT_SPEC = 2
"""An input file (robot, task, step log, URDF) is missing, unreadable or invalid, or a task does
not compile on the robot (``SpecError``, ``CompileError``); ``validate``: some file is invalid."""
EXIT_FAILED = 3
"""The command ran and its answer is no: ``replay`` found a step that differs; ``replay`` or
``view`` found a step log that is not whole."""
EXIT_IO = 4
"""An output cannot be written: a path that is a directory or under a file, permission denied,
disk full, a FIFO nobody reads, standard output closed."""
EXIT_ERROR = 5
"""Another ccmc error while running (a solver failure, a plot without matplotlib)."""
EXIT_INTERNAL = 70
"""A bug in ccmc: an unexpected exception (``error: internal error: ... (please report)``)."""
EXIT_INTERRUPTED = 130
"""Interrupted (Ctrl-C, SIGINT): 128 + 2, as shells report it."""

EXIT_CODES: dict[str, int] = {
    "EXIT_OK": EXIT_OK,
    "EXIT_USAGE": EXIT_USAGE,
    "EXIT_SPEC": EXIT_SPEC,
    "EXIT_FAILED": EXIT_FAILED,
    "EXIT_IO": EXIT_IO,
    "EXIT_ERROR": EXIT_ERROR,
    "EXIT_INTERNAL": EXIT_INTERNAL,
    "EXIT_INTERRUPTED": EXIT_INTERRUPTED,
}
"""Every exit code by name (docs/cli.md's table lists the same)."""

DEBUG_ENV = "CCMC_DEBUG"
"""Set to 1 to print the traceback of any error before its one line."""

MAX_ERROR_CHARS = 2000
"""An error line longer than this is cut (a 10 MB option value is not echoed back)."""


def debugging() -> bool:
    return os.environ.get(DEBUG_ENV, "") not in ("", "0")


def one_line(text: str, limit: int = MAX_ERROR_CHARS) -> str:
    """``text`` as one printable line: control characters escaped, invalid Unicode escaped, cut at ``limit``."""
    clean = text.encode("utf-8", "backslashreplace").decode("utf-8")
    clean = "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in clean)
    return clean if len(clean) <= limit else clean[: limit - 30] + f"... ({len(clean)} characters)"


def shorten(value: str, limit: int = 60) -> str:
    """A user's value for a message: repr, cut to ``limit`` characters."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 5] + "...'"


def _say(line: str) -> None:
    """Print one line on stderr; a closed or broken stderr is ignored (there is nowhere to say it)."""
    with suppress(OSError, ValueError, UnicodeError):
        typer.echo(line, err=True)


def _silence_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so the interpreter's final flush cannot fail."""
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
        os.close(fd)
    except (OSError, ValueError, AttributeError, io.UnsupportedOperation):
        pass


def _oserror_text(exc: OSError) -> str:
    what = exc.strerror or str(exc) or type(exc).__name__
    name = getattr(exc, "filename", None)
    return f"{name}: {what}" if name else what


def report(exc: BaseException) -> int:
    """Print ``exc`` as the user should see it (one line, or spec lines); return its exit code."""
    if debugging():
        _say("".join(traceback.format_exception(exc)).rstrip())
    if isinstance(exc, SpecError):
        for issue in exc.issues or (SpecIssue("", 0, 0, "", "invalid file"),):
            _say(one_line(str(issue)))
        return EXIT_SPEC
    if isinstance(exc, CompileError):
        _say(one_line(f"error: {exc}"))
        return EXIT_SPEC
    if isinstance(exc, InputError):
        _say(one_line(f"error: {exc}"))
        return EXIT_USAGE
    from ccmc.output import OutputError

    if isinstance(exc, OutputError):
        _say(one_line(f"error: {exc}"))
        return EXIT_IO
    if isinstance(exc, CcmcError):
        _say(one_line(f"error: {exc}"))
        return EXIT_ERROR
    if isinstance(exc, KeyboardInterrupt):
        _say("error: interrupted")
        return EXIT_INTERRUPTED
    if isinstance(exc, BrokenPipeError):
        _silence_stdout()
        _say("error: cannot write to standard output: the reading end of the pipe was closed")
        return EXIT_IO
    if isinstance(exc, UnicodeEncodeError):
        _say(
            one_line(
                f"error: cannot write {exc.object[exc.start : exc.end]!r} in the output's encoding ({exc.encoding}); "
                "set PYTHONIOENCODING=utf-8 or a UTF-8 locale"
            )
        )
        return EXIT_IO
    if isinstance(exc, OSError):
        _say(one_line(f"error: {_oserror_text(exc)}"))
        return EXIT_IO
    name = type(exc).__name__
    hint = "" if debugging() else f"; {DEBUG_ENV}=1 shows the traceback"
    _say(one_line(f"error: internal error: {name}: {exc} (please report{hint})"))
    return EXIT_INTERNAL


_PASS_THROUGH = (typer.Exit, ClickException, typer.Abort, SystemExit, GeneratorExit)


@contextmanager
def cli_errors() -> Iterator[None]:
    """Turn any exception in the block into its message on stderr and an exit code (see :func:`report`).

    ccmc errors, OSError (a file or stream), UnicodeEncodeError, KeyboardInterrupt and, as a
    last resort, any other exception: never a traceback (unless CCMC_DEBUG=1).
    """
    try:
        yield
    except _PASS_THROUGH:
        raise
    except BaseException as exc:
        raise typer.Exit(report(exc)) from None


@contextmanager
def failed_on(kind: type[Exception]) -> Iterator[None]:
    """An exception of ``kind`` (a step log that is not whole) is the answer no: its line and EXIT_FAILED."""
    try:
        yield
    except kind as exc:
        _say(one_line(f"error: {exc}"))
        raise typer.Exit(EXIT_FAILED) from None


MAX_KEY_BYTES = 4096
"""Largest key file of a keyed step log (``--key-file``)."""


def read_key(path: Path) -> bytes:
    """The key in ``path`` (a regular file of 16 to 4096 bytes; a final newline is not part of it)."""
    from ccmc.steplog import UnusableFileError
    from ccmc.steplog.files import read_regular

    try:
        key = read_regular(path, MAX_KEY_BYTES)
    except UnusableFileError as exc:
        raise InputError(f"cannot read the key file {path}: {exc}") from None
    return key[:-1] if key.endswith(b"\n") else key


def usage_line(exc: Any) -> str:
    """A click usage error as one line, with where to get help."""
    message = exc.format_message().replace("\n", " ").strip()
    where = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
    return one_line(f"error: {message}{where}")


BACKEND_CHOICES = ("cvxpy", "clarabel", "daqp")
"""The shipped backends (``ccmc.backends.BACKENDS``) for help texts, written out so that ``--help``
does not import the backends; the options check their value against ``BACKENDS`` itself, and a
test checks that the two agree."""


DEFAULT_BACKEND_CHOICE = "clarabel"
"""``ccmc.backends.DEFAULT_BACKEND``, for defaults in help texts (a test checks that they agree)."""
MODE_CHOICES = ("incremental", "closed-loop")
"""``ccmc.simulate.MODES``, for help texts (a test checks that they agree)."""
CONTROLLER_CHOICES = ("ccmc", "pinv")
"""``ccmc.simulate.CONTROLLERS``, for help texts (a test checks that they agree)."""


def choices(values: Iterable[str]) -> str:
    """A metavar that lists the choices: ``incremental|closed-loop``."""
    return "|".join(values)


_TYPE_METAVARS = {int: "N", float: "X", Path: "PATH", str: "TEXT"}


class _Argument(TyperArgument):
    """An argument shown as click shows one: ``TASK`` in the usage line, ``PATHS...`` for many,
    ``[NAME]`` when optional, and no ``<str>`` type after it (its help says what it is)."""

    def _shown(self) -> str:
        return str(self.metavar or self.name.upper()) + ("..." if self.nargs != 1 else "")

    def _usage_display_name(self) -> str:
        return self._shown() if self.required else f"[{self._shown()}]"

    def _rich_display_name(self) -> str:
        return self._shown()

    def display_type_rich(self, ctx: Any) -> str | None:
        return None


def tidy_help(command: Any) -> None:
    """Metavars for the parameters that have none: an argument's name in capitals, an option's by
    type (N, X, PATH, TEXT), never typer's ``<str>`` or ``{task}``; commands set their own where a
    better one exists (FILE, incremental|closed-loop, X,Y,Z,RX,RY,RZ)."""
    for param in getattr(command, "params", ()):
        if param.param_type_name == "argument" and type(param) is TyperArgument:
            param.__class__ = _Argument
        if param.metavar is not None or getattr(param, "is_flag", False) or param.param_type_name == "argument":
            continue
        annotation = getattr(getattr(param, "type_descriptor", None), "annotation", str)
        param.metavar = _TYPE_METAVARS.get(annotation, "TEXT")
    for sub in getattr(command, "commands", {}).values():
        tidy_help(sub)


class CcmcGroup(TyperGroup):
    """The ``ccmc`` command group: every error of every command, and of parsing, is reported once."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        tidy_help(self)

    def invoke(self, ctx: Any) -> Any:
        with cli_errors():
            return super().invoke(ctx)

    def main(  # type: ignore[override]
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        **extra: Any,
    ) -> Any:
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        _tolerant_streams()
        try:
            result = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
            code = result if isinstance(result, int) and not isinstance(result, bool) else EXIT_OK
        except UsageError as exc:
            if NoArgsIsHelpError is not None and isinstance(exc, NoArgsIsHelpError):
                _say(exc.format_message())  # `ccmc` alone: the help
            else:
                _say(usage_line(exc))
            code = EXIT_USAGE
        except ClickException as exc:
            _say(one_line(f"error: {exc.format_message()}"))
            code = EXIT_USAGE
        except typer.Exit as exc:
            code = exc.exit_code
        except typer.Abort:
            _say("error: interrupted")
            code = EXIT_INTERRUPTED
        except SystemExit:
            raise
        except BaseException as exc:
            code = report(exc)
        sys.exit(code)


def _tolerant_streams() -> None:
    """Never fail on a character the terminal cannot show: escape it (``\\xb5``) on stdout and stderr.

    Machine-readable output (JSON) is ASCII, so only human text is affected.
    """
    for stream in (sys.stdout, sys.stderr):
        if isinstance(stream, io.TextIOWrapper):
            with suppress(ValueError, OSError):
                stream.reconfigure(errors="backslashreplace")


app = typer.Typer(
    name="ccmc",
    help="Constrained Cartesian motion control: robots and tasks as YAML, one QP per control step.",
    epilog="Exit codes (every command): 0 ok, 1 usage, 2 an input file, 3 the answer is no, 4 an output, "
    "5 another error, 70 a bug, 130 interrupted. Details: docs/cli.md.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    cls=CcmcGroup,
)


# -- checks shared by the commands -------------------------------------------------------------


def size_text(value: int) -> str:
    """A whole number for a message: itself, or its order of magnitude when it is huge."""
    digits = int(abs(value).bit_length() * 0.30103)
    return str(value) if digits < 18 else f"about 10^{digits}"


def check_choice(option: str, value: str, choices: Iterable[str]) -> str:
    """``value`` if it is one of ``choices``; else InputError with the closest and every choice."""
    valid = list(choices)
    if value in valid:
        return value
    raise InputError(
        f"{option} {shorten(value)} does not exist{did_you_mean(value, valid)}; choices: {', '.join(valid)}"
    )


def check_count(option: str, value: int | None, *, at_least: int = 1, at_most: int | None = None) -> int | None:
    """A whole-number option within bounds (None passes); InputError naming the bounds otherwise."""
    if value is None:
        return None
    if value < at_least:
        raise InputError(f"{option} must be at least {at_least}, got {value}")
    if at_most is not None and value > at_most:
        raise InputError(f"{option} must be at most {at_most}, got {size_text(value)}")
    return value


def input_file_problem(
    path: str | Path, *, directory_ok: bool = False, max_bytes: int | None = MAX_SPEC_BYTES
) -> str | None:
    """Why ``path`` cannot be read as a ccmc file (missing, a directory, a FIFO or device, too big); None if it can.

    Checked before the file is opened, so a FIFO without a writer or /dev/zero cannot hang or
    exhaust memory; a regular file's size is compared with ``max_bytes`` (a spec file's
    MAX_SPEC_BYTES by default; a URDF's MAX_URDF_BYTES; None for a step log).
    """
    import stat

    try:
        st = os.stat(path)
    except FileNotFoundError:
        return "file not found"
    except ValueError:
        return "not a valid path (it contains a NUL byte)"
    except OSError as exc:
        return f"cannot read file: {exc.strerror or exc}"
    if stat.S_ISDIR(st.st_mode):
        return None if directory_ok else "is a directory; give a file"
    if not stat.S_ISREG(st.st_mode):
        kind = "a FIFO" if stat.S_ISFIFO(st.st_mode) else "a device" if stat.S_ISCHR(st.st_mode) else "not a file"
        return f"is {kind}, not a regular file; give a file"
    if max_bytes is not None and st.st_size > max_bytes:
        return f"is {st.st_size} bytes, more than ccmc reads from such a file ({max_bytes}, see ccmc.limits)"
    if not os.access(path, os.R_OK):
        return "cannot read file: permission denied"
    return None


def check_input_file(path: str | Path) -> None:
    """SpecError (``path: problem``) if ``path`` cannot be read as a ccmc file (see :func:`input_file_problem`)."""
    problem = input_file_problem(path)
    if problem is not None:
        raise SpecError([SpecIssue(str(path), 0, 0, "", problem)])


@app.callback()
def _root() -> None:
    """Constrained Cartesian motion control: robots and tasks as YAML, one QP per control step."""
