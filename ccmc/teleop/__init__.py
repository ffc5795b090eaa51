"""Streaming teleoperation: a fixed-rate loop from operator commands to joint commands.

:class:`TeleopLoop` takes JSON-lines messages from a :class:`CommandSource` (stdin, a UDP
socket on the loopback interface, a queue, or your own), steps a :class:`~ccmc.Controller`
once per cycle and hands one record per cycle to a sink. The protocol, the statuses and the
safety rules are in docs/teleop.md. In short:

- ``{"dx": [6]}``: a displacement of the command frame for one cycle (mm, rad), used once;
- ``{"v": [6], "t": s}``: a velocity (mm/s, rad/s), held until replaced or the timeout;
- ``{"weights": {objective: w}}``, ``{"q": [n]}`` (measured joints), ``{"stop": true}``;
- a motion command moves the robot only in a cycle that starts within the timeout of its
  arrival, stamped by the reader when it arrived (never later than its last byte was written);
  a newer one replaces one not yet run; no fresh command: status ``dead-man``, zero motion;
- a malformed or stale message is reported (an ``error`` record) and skipped; a stop is
  always honoured;
- each cycle starts at least one period after the previous one; a cycle that takes
  longer than a period is reported as a missed deadline.

Modules: :mod:`~ccmc.teleop.protocol` (messages), :mod:`~ccmc.teleop.mailbox` (what the loop
has not used yet), :mod:`~ccmc.teleop.sources`, :mod:`~ccmc.teleop.stream`,
:mod:`~ccmc.teleop.udp` (where messages come from), :mod:`~ccmc.teleop.loop` (the loop and
its records), :mod:`~ccmc.teleop.sink` (where records go).
"""

from ccmc.teleop.loop import END_REASONS, LOOP_STATUSES, TeleopLoop, TeleopSummary, check_timing
from ccmc.teleop.mailbox import UNKNOWN, Batch, Entry, Mailbox, Report
from ccmc.teleop.protocol import MESSAGE_KEYS, Message, Parsed, Protocol, check_message, parse_message, read_message
from ccmc.teleop.sink import JsonLinesSink, OutputClosedError, Record, Sink
from ccmc.teleop.sources import Clock, CommandSource, QueueSource, Received, open_source
from ccmc.teleop.stream import StreamSource
from ccmc.teleop.udp import UdpSource

__all__ = [
    "END_REASONS",
    "LOOP_STATUSES",
    "MESSAGE_KEYS",
    "UNKNOWN",
    "Batch",
    "Clock",
    "CommandSource",
    "Entry",
    "JsonLinesSink",
    "Mailbox",
    "Message",
    "OutputClosedError",
    "Parsed",
    "Protocol",
    "QueueSource",
    "Received",
    "Record",
    "Report",
    "Sink",
    "StreamSource",
    "TeleopLoop",
    "TeleopSummary",
    "UdpSource",
    "check_message",
    "check_timing",
    "open_source",
    "parse_message",
    "read_message",
]
