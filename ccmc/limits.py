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

MAX_VALUE = 1e9
"""Largest magnitude of a runtime value (a joint value, a command entry, a port coordinate;
mm or rad): beyond it the solvers' data overflow or lose all precision, so such input is
refused (``invalid-input``)."""

UNBOUNDED = 1e6
"""Joint limits and bounds act as at most this far (mm or rad) from where they bound: a limit
of 1e20 is a limit 1e6 mm away, which no step reaches, and keeps the solvers' data well scaled."""

MAX_STEPS = 100_000
"""Most steps of one simulated run (``--steps``, a protocol's ``steps``, ``ccmc bench --steps``):
100 000 (Section V's runs have 100). A run keeps every step's result in memory, about 2 KB a
step for the PLRCM."""

MAX_MESSAGE_NUMBER = 1e12
"""Largest magnitude of a number in a teleoperation message (``dx``, ``v``, ``q`` in mm, rad;
``t`` in s): 1e12. Far above any real command, far below where squares overflow."""

MAX_MESSAGE_NUMBER_CHARS = 64
"""Longest number in a teleoperation message, as written: 64 characters (a double needs 24)."""

MAX_TELEOP_SECONDS = 10.0
"""Longest teleoperation dead-man timeout and step deadline: 10 s."""

MAX_TELEOP_RATE_HZ = 10_000.0
"""Fastest teleoperation loop rate: 10 kHz."""

MAX_MESSAGE_BRACKETS = 300
"""Most ``[`` and ``{`` in one teleoperation message: 300 (a valid one has a few; weights for
every objective of a large task stay below). A line with more is refused without parsing it."""

MAX_URDF_ELEMENTS = 50_000
"""Most XML elements in a URDF: 50 000 (a robot with meshes and inertias has about 20 a link)."""

MAX_URDF_DEPTH = 64
"""Deepest nesting of XML elements in a URDF: 64 levels (a URDF uses about 5)."""

MAX_URDF_ATTRIBUTES = 10_000
"""Most ``=`` signs between two ``<`` of a URDF, so most attributes of one element: 10 000."""

MAX_URDF_VALUE_CHARS = 128
"""Longest attribute value ccmc reads from a URDF: a robot, link or joint name, or numbers such as
an origin's ``xyz`` (and ``--name``, ``--frame`` names): 128 characters."""

MAX_URDF_NUMBER = 1e6
"""Largest magnitude of a number in a URDF origin, axis or limit (m or rad): 1e6."""

MAX_URDF_FRAMES = 64
"""Most named frames of one URDF import (``--frame``, the tip included): 64."""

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

MAX_SPEC_NUMBER_CHARS = 400
"""Longest number written in a spec file (digits, sign, point, exponent): 400 characters."""

MAX_QUANTITY_CHARS = 100
"""Longest text read as a number with a unit ('-165.464 mm' is 11); longer text is not a number."""

MAX_VIEW_STEPS = 10_000
"""Most steps ``ccmc view`` draws from one run: 10 000 (the page holds every pose of every
step, about 1.3 kB a step for the PLRCM: a 10 000-step view would be about 14 MB)."""

MAX_RUN_CSV_BYTES = 64 * 1024 * 1024
"""Largest run CSV ``ccmc view`` reads: 64 MiB (a 10 000-step run of a 256-joint robot is
about 45 MB; the PLRCM's 100 steps are 40 KB)."""

MAX_VIEW_LOG_BYTES = 256 * 1024 * 1024
"""Largest step log ``ccmc view`` reads: 256 MiB (10 000 steps of envelope-elbow on the Panda,
scene and envelopes recorded with each, are about 10 MB; of a 256-joint robot, about 150 MB)."""

MAX_RUN_SIDECAR_BYTES = 16 * 1024 * 1024
"""Largest run JSON sidecar ``ccmc view`` reads: 16 MiB (with a per-step command profile of
10 000 steps it is about 1.5 MB; with a constant command, 2 KB)."""

MAX_VIEW_REGIONS = 256
"""Most keep-in and keep-out regions one view draws: 256."""

MAX_VIEW_POSES = 1_000_000
"""Most poses one view holds: drawn states (the start and each step) times drawn frames (two per
joint, the named frames, the regions): 1 000 000, 48 MB in the page (the PLRCM's 100 steps hold
1 919; a 256-joint robot with 64 frames can be drawn for about 1 700 steps)."""

MAX_REGION_FACES = 100_000
"""Most mesh triangles of all the regions of one view together (and 3 times as many vertices)."""

MAX_POLYTOPE_HALFSPACES = 1000
"""Most half-spaces of one drawn polytope region (an envelope has a few dozen)."""

MAX_SWEEP_RUNS = 100_000_000
"""Most runs of one sweep: 10^8 (every combination of its grid axes times its samples). Runs are
made from their index where they run, so the driver holds none of them; but ``--resume`` has the
driver compute every run's key (a SHA-256 of its inputs, about 120 us a run on a 2-core machine,
benchmarks/sweep_scaling.py: over 3 hours for 10^8) and keep the finished runs' indices. Beyond
10^8, split the campaign."""

MAX_SWEEP_AXIS_VALUES = 100_000
"""Most values of one sweep axis (``values``, ``choice`` or a ``grid``'s count): 10^5."""

MAX_SWEEP_SAMPLES = 100_000_000
"""Most random draws per grid point of a sweep (``samples``): 10^8 (and MAX_SWEEP_RUNS in all)."""
