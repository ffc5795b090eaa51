"""Documented size limits on everything ccmc reads, checked before the expensive work.

A robot has at most a few dozen joints and its files a few kilobytes; these limits sit far
above any real robot, task or log, and far below what would exhaust memory or time on a
laptop. Each is checked where the input is read, and exceeding one is a located error that
names the limit (docs/reliability.md lists them).
"""

from __future__ import annotations

MAX_SPEC_BYTES = 1024 * 1024
"""Largest robot, task (or other ccmc YAML) file: 1 MiB (the shipped ones are 1-3 KB)."""

MAX_JOINTS = 256
"""Most joints in a robot (a robot file, a URDF chain): 256."""

MAX_LIST_ITEMS = 4096
"""Longest list in a spec file (a chain, a frame's offset, a weight vector): 4096 entries."""

MAX_URDF_BYTES = 16 * 1024 * 1024
"""Largest URDF file: 16 MiB."""

MAX_LOG_LINE_BYTES = 1024 * 1024
"""Longest line of a step log: 1 MiB (a 256-joint step is about 20 KB)."""

MAX_MESSAGE_BYTES = 65536
"""Longest teleoperation message line or datagram: 64 KiB."""

MAX_WEIGHT = 1e6
"""Largest objective importance (a file's weight or ``Controller.set_weights``); 1 is ``H``.
Squared in the objective, larger weights overflow the solvers' data."""

MAX_SPEC_VALUES = 20_000
"""Most values (mapping keys, scalars, lists and mappings, aliases expanded) in a robot or task
file; for a robot file, in it and the files it ``extend``s together (the shipped files have 11
to 222, a 256-joint robot about 2 000, a 4096-transform chain about 12 300)."""

MAX_SPEC_DEPTH = 64
"""Deepest nesting of lists and mappings in a spec file: 64 levels (the shipped files use 5)."""

MAX_EXTEND_DEPTH = 16
"""Longest ``extend`` chain of robot files: a file and at most 16 files it extends, in turn."""

MAX_FRAMES = 64
"""Most named frames in a robot: 64 (each costs kinematics memory and time per joint; a
256-joint robot with 64 frames builds in about 0.2 s)."""

MAX_SPEC_NUMBER = 1e300
"""Largest magnitude of a number in a spec file, after units ('1e300 deg' is fine, '1e301' is
not); larger ones are refused, so that no arithmetic of the loader overflows to inf."""

MAX_NUMBER_CHARS = 400
"""Longest number written in a spec file (digits, sign, point, exponent): 400 characters."""

MAX_QUANTITY_CHARS = 100
"""Longest text read as a number with a unit ('-165.464 mm' is 11); longer text is not a number."""
