"""Step logs and their replay: what a controller saw and did, one JSON line per step.

A log (format 2) is JSON lines: a header (format, ccmc version, backend, how the lines are
chained, controller settings, objectives, joints, the robot and task files with their
SHA-256), one line per control step, and a closing record written when the log is closed::

    {"format":"ccmc-steplog","format_version":2,"hash":"sha256",...,"prev":"000...","chain":"<C1>"}
    {"step":1,"q":[...],"command":[...],"weights":{objective:[...]},"status":"ok",
     "message":"","dq":[...],"fingerprint":"<sha256>","prev":"<C1>","chain":"<C2>"}
    ...
    {"closed":true,"steps":100,"prev":"<C101>","chain":"<C102>"}

Each line's ``chain`` is the SHA-256 (with a key: HMAC-SHA256) of the line without its
``chain``, which holds ``prev``, the chain of the line before (:mod:`ccmc.steplog.chain`); the
closing record counts the steps. So a log proves its own order and completeness: a changed,
deleted, inserted, duplicated or moved line, a truncated file and a missing closing record are
each found (:mod:`ccmc.steplog.reader`). Without a key this is an integrity check, not a
signature: whoever rewrites a log and recomputes the chain from the changed line on is not
detected.

Floats are written by ``repr`` (exact) and as ``"nan"``, ``"inf"``, ``"-inf"`` when not finite
(:mod:`ccmc.steplog.encoding`). ``weights`` are the objectives' effective weights
(importance x dimensional scale, eq. 21) in effect for the step; ``fingerprint`` is the
SHA-256 of the problem data the solver saw (:func:`fingerprint`).

:func:`replay` rebuilds the controller from the header and re-runs every step from its
logged inputs: with the same backend and ccmc version, dq must come out bit-identical.
"""

from ccmc.steplog.chain import Chain
from ccmc.steplog.encoding import decode, encode
from ccmc.steplog.files import UnusableFileError, file_hash
from ccmc.steplog.fingerprint import fingerprint
from ccmc.steplog.reader import LoggedSteps, LogIntegrityError, read_log
from ccmc.steplog.records import FORMAT, FORMAT_VERSION, LoggedStep, LogHeader
from ccmc.steplog.replay import ReplayReport, StepDifference, replay
from ccmc.steplog.writer import StepLine, StepLog

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "Chain",
    "LogHeader",
    "LogIntegrityError",
    "LoggedStep",
    "LoggedSteps",
    "ReplayReport",
    "StepDifference",
    "StepLine",
    "StepLog",
    "UnusableFileError",
    "decode",
    "encode",
    "file_hash",
    "fingerprint",
    "read_log",
    "replay",
]
