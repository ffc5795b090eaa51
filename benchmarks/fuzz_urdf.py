"""Fuzz campaign of ``ccmc.urdf.import_urdf``: hostile URDFs, arguments and special files.

Every input must end, within 1 s of CPU time, in a robot (whose file reads back as the robot) or in a
located error: a :class:`ccmc.SpecError` whose issues name the URDF with a line and column
>= 1 (or, for the whole file, say what is wrong with it; for an option, name it), an
``OutputError`` naming ``--out``, an ``InputError`` naming the argument. Anything else (an
exception of another class, an "internal error", a message over several lines) is a failure.

    .venv/bin/python benchmarks/fuzz_urdf.py --cases 10000 --seed 1

prints the inputs run per kind and outcome, the slowest input and its time, the peak memory
(RSS) of the process, and every failure; exit status 1 when there is one. The inputs:

- byte mutations of robots/urdf/plrcm.urdf: deleted, doubled and swapped spans and lines,
  truncations, bit flips, random bytes, inserted XML syntax, entities, character references,
  DOCTYPEs, control characters, invalid UTF-8, BOMs;
- structural mutations: attribute values replaced by hostile numbers (nan, inf, 1e400,
  10**400 written out, hex, empty, too many), names (YAML and XML syntax, line breaks,
  invisible and private characters, long), joint types, links; parts of joints removed,
  doubled, mimic added; loops and second parents;
- generated URDFs: random chains of 1 to 300 joints (every type, random and degenerate axes,
  huge and tiny origins and limits, random names, fixed side branches for frames), deep
  nesting, too many elements or attributes, huge attributes, entity tricks, other encodings,
  xacro, wrong roots, files of up to MAX_URDF_BYTES with many joints off the chain;
- hostile arguments: --base, --tip, --frame, --name, --continuous-limit, wrong types;
- special files: /dev/zero, /dev/null, FIFOs, directories, symlink loops, sparse files over
  the limit, NUL and overlong paths; ``--out`` to /dev/full, a directory, a FIFO, a missing
  directory, through symlinks.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import random
import re
import resource
import shutil
import signal
import sys
import tempfile
import time
import traceback
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
PLRCM = (ROOT / "robots" / "urdf" / "plrcm.urdf").read_bytes()
PLRCM_FRAMES = {"tool": "instrument", "camera": "camera", "gaze": "gaze"}
TIME_LIMIT = 1.0
"""CPU seconds an input may take (the campaign's bound; the test suite's sample allows more).

CPU time, because the machine is shared: its wall time grows with the load of other jobs.
An input must also end within ``WALL_LIMIT`` seconds of wall time (a block on a FIFO, say)."""
WALL_LIMIT = 5.0

WHOLE_FILE = (
    "file not found",
    "cannot open the URDF file",
    "cannot read the URDF file",
    "cannot use",
    "is a directory",
    "is not a regular file",
    "is larger than",
)

NUMBERS = [
    "nan", "NaN", "inf", "-inf", "1e400", "-1e400", "1e-400", "1" + "0" * 400, "0x10", "1_0", "", " ", ".", "e5",
    "1e", "--1", "+-1", "1 2", "1 2 3 4", "1e6", "-1e6", "1000001", "1e-320", "-0", "+.5", "5.", "1" * 129,
    "0." + "0" * 120 + "1", "1e999999999999", "1e-999999999999", "３", "١", "1\u00a0", "0 0 0", "3 4 0", "0 0 -1",
    "1e6 1e6 1e6", "1e-10 0 0", "nan 0 0", "1 1e-13 0", "-1 0 0", "0 -1 0",
]  # fmt: skip
NAMES = [
    "world\nlock: {d1: 0.0}\n#", "a\rb", "a\tb", "a\x85b", "a\u2028b", "a\u2029b", "a\u202eb", "a\u200bb", "\ufeff",
    "a\ue000", '"', "'", "\\", "#", "a: b", "{x: 1}", "[1, 2]", "&", "<", "*alias", "!!python/object:os.system",
    "--- ...", "%YAML", "|", ">", "-", "- {tx: d1}", "lock", "joints", "base", "end", "pi", "1e5", "\U0001f600",
    "\u00e4\u00df", "\u4e2d", "\u05e9\u05dc", "a\u00a0b", " ", "", "x" * 128, "x" * 129, "x" * 100_000, "base_link",
    "gaze", "d1", "theta8",
]  # fmt: skip
TYPES = ["fixed", "revolute", "continuous", "prismatic", "floating", "planar", "REVOLUTE", "", "revolut", "x" * 1000]
TOKENS = [
    b"<", b">", b"&", b'"', b"'", b"=", b"/", b"<!--", b"-->", b"<![CDATA[", b"]]>", b"<?", b"?>", b"&#10;", b"&#0;",
    b"&#xD800;", b"&lt;", b"&undefined;", b'<!DOCTYPE r [<!ENTITY a "b">]>', b"<!ENTITY", b"\x00", b"\xff", b"\xc3",
    b"\xed\xa0\x80", b"\r\n", b"\t", "\u2028".encode(), b"\xef\xbb\xbf", b"<joint>", b"</joint>", b'<link name="x"/>',
    b"<a>" * 70, b'<?xml version="1.0" encoding="x-evil"?>', b'<mimic joint="d1"/>', b'<origin xyz="1 0 0"/>',
    b'<joint name="d1" type="fixed"><parent link="gaze"/><child link="base_link"/></joint>', b"\x1b[31m",
]  # fmt: skip


@dataclass
class Case:
    """One input: the URDF bytes (or a special path) and the arguments of the import."""

    kind: str
    data: bytes | None = None
    special: str | None = None
    base: Any = None
    tip: Any = "gaze"
    frames: Any = None
    name: Any = None
    out: str | None = None
    continuous_limit: Any = math.pi
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class Outcome:
    kind: str
    """robot, refused or failure"""
    seconds: float
    """CPU time of the import"""
    message: str
    wall: float = 0.0


# -- generators ------------------------------------------------------------------------------


def mutate_bytes(rng: random.Random) -> Case:
    data = bytearray(PLRCM)
    for _ in range(rng.randint(1, 4)):
        op = rng.randrange(8)
        i = rng.randrange(len(data) + 1)
        if op == 0:
            del data[i : i + rng.randint(1, 200)]
        elif op == 1:
            span = data[i : i + rng.randint(1, 200)]
            data[i:i] = span
        elif op == 2:
            data[i:i] = rng.choice(TOKENS)
        elif op == 3 and data:
            j = rng.randrange(len(data))
            data[j] ^= 1 << rng.randrange(8)
        elif op == 4:
            del data[i:]
        elif op == 5:
            lines = bytes(data).split(b"\n")
            a, b = rng.randrange(len(lines)), rng.randrange(len(lines))
            lines[a], lines[b] = lines[b], lines[a]
            data = bytearray(b"\n".join(lines))
        elif op == 6:
            data[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 50)))
        else:
            data[i:i] = rng.choice(TOKENS) * rng.randint(1, 20)
    return Case("byte mutation", bytes(data), base=rng.choice([None, "base_link"]), frames=_frames(rng))


_ATTR = re.compile(rb'="([^"]*)"')


def xml_attr(text: str) -> bytes:
    escapes = {"&": "&amp;", "<": "&lt;", '"': "&quot;", "\t": "&#9;", "\n": "&#10;", "\r": "&#13;"}
    return "".join(escapes.get(c, c) for c in text).encode("utf-8", "surrogatepass")


def mutate_structure(rng: random.Random) -> Case:
    data = PLRCM
    for _ in range(rng.randint(1, 3)):
        op = rng.randrange(4)
        if op <= 1:
            spans = list(_ATTR.finditer(data))
            m = rng.choice(spans)
            before = data[: m.start()].rsplit(b" ", 1)[-1]
            if b"xyz" in before or b"rpy" in before or b"lower" in before or b"upper" in before:
                value = rng.choice(NUMBERS).encode()
            elif b"type" in before:
                value = rng.choice(TYPES).encode()
            else:
                value = xml_attr(rng.choice([*NAMES, f"x{rng.randrange(5)}"]))
            data = data[: m.start(1)] + value + data[m.end(1) :]
        elif op == 2:
            part = rng.choice(
                [rb"<origin[^>]*/>", rb"<limit[^>]*/>", rb"<axis[^>]*/>", rb"<parent[^>]*/>", rb"<child[^>]*/>"]
            )
            found = list(re.finditer(part, data))
            m = rng.choice(found)
            what = rng.randrange(3)
            if what == 0:
                data = data[: m.start()] + data[m.end() :]
            elif what == 1:
                data = data[: m.end()] + m.group() + data[m.end() :]
            else:
                data = data[: m.end()] + b'<mimic joint="d1"/>' + data[m.end() :]
        else:
            extra = rng.choice(
                [
                    b'<joint name="back" type="fixed"><parent link="gaze"/><child link="base_link"/></joint>',
                    b'<joint name="two" type="fixed"><parent link="gaze"/><child link="camera"/></joint>',
                    b'<joint name="d1" type="fixed"><parent link="gaze"/><child link="extra"/></joint>'
                    b'<link name="extra"/>',
                    b'<link name="gaze"/>',
                    b'<joint name="self" type="fixed"><parent link="gaze"/><child link="gaze"/></joint>',
                    b'<xacro:macro name="m"/>',
                    b'<joint name="free" type="floating"><parent link="gaze"/><child link="f"/></joint>'
                    b'<link name="f"/>',
                ]
            )
            data = data.replace(b"</robot>", extra + b"</robot>")
    return Case("structural mutation", data, base=rng.choice([None, "base_link"]), frames=_frames(rng))


def _frames(rng: random.Random) -> dict[str, str] | None:
    return rng.choice([None, PLRCM_FRAMES, {"tool": "instrument"}, {"c": "camera_stage", "s": "stage_x"}])


def _number(rng: random.Random, scale: float) -> float:
    r = rng.random()
    if r < 0.05:
        return 0.0
    if r < 0.1:
        return rng.choice([1e6, -1e6, 1e-300, 5e-324, 999999.9999])
    return rng.uniform(-scale, scale)


def _name(rng: random.Random, prefix: str, i: int) -> str:
    if rng.random() < 0.9:
        return f"{prefix}{i}"
    return rng.choice(NAMES) + f"{i}"


def random_robot(rng: random.Random) -> Case:
    n = rng.choice([1, 2, 3, 5, 8, 12, 20, 40]) if rng.random() < 0.97 else rng.choice([100, 256, 257, 300])
    links = [_name(rng, "l", i) for i in range(n + 1)]
    parts = [f'<link name="{xml_attr(x).decode()}"/>' for x in links]
    side: list[str] = []
    for i in range(n):
        kind = rng.choices(
            ["revolute", "continuous", "prismatic", "fixed", "floating", "planar"], [5, 2, 3, 2, 0.1, 0.1]
        )[0]
        axis = rng.choice(
            [
                "1 0 0", "0 1 0", "0 0 1", "-1 0 0", "0 -1 0", "0 0 -1", "0 0 0", "3 4 0", "1e-10 0 0",
                " ".join(f"{_number(rng, 1):.17g}" for _ in range(3)),
            ]
        )  # fmt: skip
        xyz = " ".join(f"{_number(rng, 0.5):.17g}" for _ in range(3))
        rpy = " ".join(f"{_number(rng, 3.2):.17g}" for _ in range(3))
        lo, hi = sorted([_number(rng, 2), _number(rng, 2)])
        if rng.random() < 0.02:
            lo, hi = hi + 1, lo
        name = xml_attr(_name(rng, "j", i)).decode()
        parts.append(
            f'<joint name="{name}" type="{kind}"><parent link="{xml_attr(links[i]).decode()}"/>'
            f'<child link="{xml_attr(links[i + 1]).decode()}"/><origin xyz="{xyz}" rpy="{rpy}"/>'
            f'<axis xyz="{axis}"/><limit lower="{lo!r}" upper="{hi!r}" effort="1" velocity="1"/></joint>'
        )
        if rng.random() < 0.2:
            s = f"side{i}"
            side.append(s)
            parts.append(
                f'<link name="{s}"/><joint name="fix{i}" type="fixed">'
                f'<parent link="{xml_attr(links[i + 1]).decode()}"/>'
                f'<child link="{s}"/><origin xyz="{xyz}" rpy="{rpy}"/></joint>'
            )
    rng.shuffle(parts)
    data = ('<?xml version="1.0"?>\n<robot name="random">\n' + "\n".join(parts) + "\n</robot>\n").encode()
    frames = {f"f{k}": s for k, s in enumerate(rng.sample(side, min(len(side), rng.randint(0, 3))))}
    tip = links[-1] if rng.random() < 0.9 else rng.choice(links)
    base = None if rng.random() < 0.7 else rng.choice(links)
    return Case("random robot", data, base=base, tip=tip, frames=frames or None, out="file")


def generated(rng: random.Random) -> Case:
    from ccmc.limits import MAX_URDF_ATTRIBUTES, MAX_URDF_BYTES, MAX_URDF_ELEMENTS

    which = rng.randrange(13)
    head = PLRCM.split(b"<robot", 1)
    if which == 0:
        depth = rng.choice([63, 64, 65, 1000, 100_000])
        data = head[0] + b"<robot" + head[1].replace(b"<inertial>", b"<a>" * depth + b"</a>" * depth + b"<inertial>")
    elif which == 1:
        count = rng.choice([MAX_URDF_ELEMENTS - 100, MAX_URDF_ELEMENTS + 1, 10 * MAX_URDF_ELEMENTS])
        data = PLRCM.replace(b"</robot>", b"<a/>" * count + b"</robot>")
    elif which == 2:
        count = rng.choice([MAX_URDF_ATTRIBUTES - 50, MAX_URDF_ATTRIBUTES + 1, 1_000_000])
        attrs = b" ".join(b"a%d=''" % i for i in range(count))
        data = PLRCM.replace(b"<inertial>", b"<inertial " + attrs + b">")
    elif which == 3:
        size = rng.choice([1000, 1_000_000, 10_000_000])
        where = rng.choice([b'name="gaze"', b'lower="-1.2"', b'xyz="0 0 0.030"', b'<mass value="20.0"'])
        value = rng.choice([b"1", b"x", b"1 ", b"&amp;", b"&#10;"]) * (size // 5)
        data = PLRCM.replace(where, where.split(b"=")[0] + b'="' + value + b'"', 1)
    elif which == 4:
        data = rng.choice(
            [
                b'<?xml version="1.0"?>\n<!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;&lol;">]>'
                b'<robot name="&lol2;"/>',
                b'<!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]><robot name="&x;"/>',
                b'<!DOCTYPE r [<!ENTITY % p SYSTEM "http://127.0.0.1:1/x"> %p;]><robot/>',
                b'<!DOCTYPE robot PUBLIC "x" "http://127.0.0.1:1/robot.dtd"><robot/>',
                b'<robot xmlns:xi="http://www.w3.org/2001/XInclude"><xi:include href="/etc/passwd"/></robot>',
                b'<robot name="&#x10FFFF;&#xFFFE;"/>',
            ]
        )
    elif which == 5:
        enc = rng.choice(["x-evil", "utf-16", "utf-32", "latin-1", "cp037", "utf-7", "UTF-8", "ascii", "\u00e4"])
        text = PLRCM.decode().replace('<?xml version="1.0"?>', f'<?xml version="1.0" encoding="{enc}"?>')
        codec = enc if enc in ("utf-16", "utf-32", "latin-1", "cp037") else "utf-8"
        data = text.encode(codec, "replace")
    elif which == 6:
        data = rng.choice(
            [b"", b"   ", b"hello", b"<model/>", b"<xacro:robot/>", b"<robot/>", b"<robot><link/></robot>"]
        )
    elif which == 7:
        data = bytes(rng.randrange(256) for _ in range(rng.randint(0, 2000)))
    elif which == 8 and rng.random() < 0.05:  # a file of MAX_URDF_BYTES (few: each is 16 MiB to build)
        data = _off_chain(MAX_URDF_BYTES - rng.randint(0, 1000), MAX_URDF_ELEMENTS)
        return Case("generated", data, base=None, tip="c", out="file")
    elif which == 9:
        n = rng.choice([300, 2000, 20_000])
        links = "".join(f'<link name="l{i}"/>' for i in range(n + 1))
        joints = "".join(
            f'<joint name="j{i}" type="{rng.choice(["fixed", "revolute"])}"><parent link="l{i}"/>'
            f'<child link="l{i + 1}"/><limit lower="-1" upper="1"/></joint>'
            for i in range(n)
        )
        return Case("generated", f"<robot>{links}{joints}</robot>".encode(), tip=f"l{n}")
    elif which == 10:
        loop = "".join(
            f'<link name="k{i}"/><joint name="k{i}" type="fixed"><parent link="k{i}"/>'
            f'<child link="k{(i + 1) % 50}"/></joint>'
            for i in range(50)
        )
        data = PLRCM.replace(b"</robot>", loop.encode() + b"</robot>")
    elif which == 11:
        data = PLRCM.replace(b"\n", rng.choice([b"\r\n", b"\r", b"\n\n\n", b"\x0c"]))
    else:  # frames far down a fixed branch: long offsets
        depth = rng.choice([10, 100, 255, 256, 300])
        links = '<link name="a"/><link name="b"/><link name="s0"/>'
        joints = '<joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
        joints += '<limit lower="-1" upper="1"/></joint><joint name="f0" type="fixed"><parent link="b"/>'
        joints += '<child link="s0"/><origin xyz="1 1 1" rpy="1 1 1"/></joint>'
        for i in range(depth):
            links += f'<link name="s{i + 1}"/>'
            joints += (
                f'<joint name="f{i + 1}" type="fixed"><parent link="s{i}"/><child link="s{i + 1}"/>'
                '<origin xyz="1 1 1" rpy="1 1 1"/></joint>'
            )
        frames = {f"f{k}": f"s{rng.randrange(depth + 1)}" for k in range(rng.choice([1, 3, 10, 63]))}
        data = f'<robot name="r">{links}{joints}</robot>'.encode()
        return Case("generated", data, tip="b", frames=frames, out="file")
    return Case("generated", data, base=rng.choice([None, "base_link"]))


def _off_chain(size: int, max_elements: int) -> bytes:
    head = '<?xml version="1.0"?>\n<robot name="wide"><link name="a"/><link name="b"/><link name="c"/>'
    head += '<joint name="j1" type="revolute"><parent link="a"/><child link="b"/><limit lower="-1" upper="1"/></joint>'
    head += '<joint name="j2" type="prismatic"><parent link="b"/><child link="c"/><limit lower="-1" upper="1"/></joint>'
    parts, total, i = [head], len(head), 0
    while total < size - 10_000 and i < max_elements // 8:
        part = (
            f'<link name="o{i}"/><joint name="o{i}" type="revolute"><parent link="b"/><child link="o{i}"/>'
            f'<origin xyz="0.1 0.2 0.3" rpy="0.1 0.2 0.3"/><axis xyz="0 0 1"/><limit lower="-1" upper="1"/>'
            f"</joint><!-- {'x' * 2000} -->\n"
        )
        parts.append(part)
        total += len(part)
        i += 1
    parts.append("<!-- " + "y" * max(0, size - total - 20) + " -->\n</robot>\n")
    return "".join(parts).encode()[:size]


def arguments(rng: random.Random) -> Case:
    case = Case("arguments", PLRCM, base=None, tip="gaze", frames=dict(PLRCM_FRAMES))
    for _ in range(rng.randint(1, 2)):
        which = rng.randrange(7)
        if which == 0:
            case.base = rng.choice([*NAMES, "gaze", "camera", "instrument", 3, b"base_link", ["base_link"]])
        elif which == 1:
            case.tip = rng.choice([*NAMES, "base_link", "instrument", None, 3.0])
        elif which == 2:
            case.frames = {rng.choice(NAMES): rng.choice([*NAMES, "camera"])}
        elif which == 3:
            case.frames = rng.choice(
                [
                    ["tool"],
                    "tool=instrument",
                    {1: "camera"},
                    {"f": 1},
                    {f"f{i}": "camera" for i in range(rng.choice([63, 64, 65, 1000]))},
                ]
            )
        elif which == 4:
            case.name = rng.choice([*NAMES, 3, b"x"])
        elif which == 5:
            case.continuous_limit = rng.choice(
                [float("nan"), float("inf"), -1.0, 0.0, 1e-300, 1e6, 1e7, True, "3", None]
            )
        else:
            case.out = rng.choice(
                [
                    "file",
                    "dev-full",
                    "dev-null",
                    "dir",
                    "missing-dir",
                    "fifo",
                    "empty",
                    "nul",
                    "symlink",
                    "symlink-full",
                    "long",
                ]
            )
    return case


def special(rng: random.Random) -> Case:
    which = rng.choice(
        [
            "dev-zero",
            "dev-null",
            "dev-urandom",
            "fifo",
            "dir",
            "missing",
            "loop",
            "symlink-zero",
            "sparse",
            "nul",
            "long",
            "proc",
        ]
    )
    return Case("special file", None, special=which, tip="a")


def cases(seed: int, n: int) -> Iterator[Case]:
    """``n`` inputs, the same for the same seed."""
    rng = random.Random(seed)
    makers = [
        (mutate_bytes, 35),
        (mutate_structure, 30),
        (random_robot, 12),
        (generated, 8),
        (arguments, 10),
        (special, 5),
    ]
    weights = [w for _, w in makers]
    for _ in range(n):
        maker = rng.choices([m for m, _ in makers], weights)[0]
        yield maker(rng)


# -- running ---------------------------------------------------------------------------------


class _HungError(Exception):
    pass


def _alarm(signum: int, frame: Any) -> None:
    raise _HungError()


def _prepare(case: Case, work: Path) -> tuple[Any, Any]:
    """The URDF path and --out for ``case`` in the empty directory ``work``."""
    path: Any = work / "robot.urdf"
    if case.data is not None:
        path.write_bytes(case.data)
    elif case.special is not None:
        s = case.special
        if s.startswith("dev-"):
            path = Path("/dev/" + s[4:])
        elif s == "fifo":
            os.mkfifo(path)
        elif s == "dir":
            path = work
        elif s == "missing":
            path = work / "missing.urdf"
        elif s == "loop":
            path.symlink_to(path)
        elif s == "symlink-zero":
            path.symlink_to("/dev/zero")
        elif s == "sparse":
            with open(path, "wb") as f:
                f.truncate(1 << 30)
        elif s == "nul":
            path = str(work / "a\x00b.urdf")
        elif s == "long":
            path = work / ("x" * 5000)
        else:
            path = Path("/proc/self/status")
    out: Any = None
    if case.out is not None:
        o = case.out
        out = {
            "file": work / "out.yaml",
            "dev-full": "/dev/full",
            "dev-null": "/dev/null",
            "dir": str(work),
            "missing-dir": str(work / "no" / "out.yaml"),
            "empty": "",
            "nul": str(work / "o\x00.yaml"),
            "long": str(work / ("y" * 5000)),
        }.get(o)
        if o == "fifo":
            out = work / "out.fifo"
            os.mkfifo(out)
        elif o == "symlink":
            (work / "target.yaml").write_text("old\n")
            out = work / "link.yaml"
            out.symlink_to(work / "target.yaml")
        elif o == "symlink-full":
            out = work / "full.yaml"
            out.symlink_to("/dev/full")
    return path, out


def check_refusal(exc: BaseException, path: Any) -> str | None:
    """None when ``exc`` is a located, one-line-per-issue refusal; else what is wrong with it."""
    from ccmc.errors import InputError, SpecError
    from ccmc.urdf import OutputError

    text = str(exc)
    if "internal error" in text:
        return f"internal error: {text[:300]}"
    if isinstance(exc, SpecError):
        for issue in exc.issues:
            line = str(issue)
            if "\n" in line or "\r" in line or len(line) - len(issue.file) > 4000:
                return f"an issue is not one bounded line: {line[:300]!r}"
            if issue.field.startswith("--"):
                continue
            if issue.file != str(path):
                return f"issue names another file: {line[:300]!r}"
            if issue.line >= 1 and issue.column >= 1:
                continue
            if issue.line == 0 and any(w in issue.message for w in WHOLE_FILE):
                continue
            return f"issue not located: {line[:300]!r}"
        return None
    if isinstance(exc, OutputError):
        return None if text.startswith("--out ") or text.startswith("--out:") else f"output error: {text[:300]}"
    if isinstance(exc, InputError):
        args = ("path ", "base ", "tip ", "frames ", "name ", "out ", "continuous_limit ")
        return None if text.startswith(args) else f"input error: {text[:300]}"
    return f"{type(exc).__name__}: {text[:300]}"


def run(case: Case, work: Path, time_limit: float = TIME_LIMIT, hang: int = 30) -> Outcome:
    """Import ``case`` in the empty directory ``work``; classify what happened."""
    import ccmc
    from ccmc import urdf

    path, out = _prepare(case, work)
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(hang)
    start = time.perf_counter()
    cpu = time.process_time()
    try:
        imported = urdf.import_urdf(
            path, case.base, case.tip, case.frames, name=case.name, out=out, continuous_limit=case.continuous_limit
        )
        seconds, wall = time.process_time() - cpu, time.perf_counter() - start
        kind, message = "robot", f"{imported.robot.n} joints"
        if out is not None:
            written = ccmc.load_robot(out)
            if written.joint_names != imported.robot.joint_names or written.frames != imported.robot.frames:
                kind, message = "failure", "the file written is another robot"
        if any(not line.isprintable() for line in imported.text.splitlines()):
            kind, message = "failure", "a line of the robot file is not printable"
    except _HungError:
        return Outcome("failure", time.process_time() - cpu, f"still running after {hang} s", hang)
    except Exception as exc:  # every exception is classified; a traceback is kept for failures
        seconds, wall = time.process_time() - cpu, time.perf_counter() - start
        problem = check_refusal(exc, path)
        if problem is None:
            kind, message = "refused", str(exc).splitlines()[0][:200]
        else:
            kind, message = "failure", problem + "\n" + traceback.format_exc(limit=6)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    if kind != "failure" and seconds > time_limit:
        kind, message = "failure", f"took {seconds:.2f} s of CPU (more than {time_limit} s): {message}"
    if kind != "failure" and wall > WALL_LIMIT:
        kind, message = "failure", f"took {wall:.2f} s of wall time (more than {WALL_LIMIT} s): {message}"
    return Outcome(kind, seconds, message, wall)


@dataclass
class Report:
    counts: Counter[tuple[str, str]] = field(default_factory=Counter)
    failures: list[tuple[int, str, str]] = field(default_factory=list)
    slowest: tuple[float, int, str] = (0.0, -1, "")
    """CPU seconds, input number, what it was"""
    slowest_wall: tuple[float, int, str] = (0.0, -1, "")
    seconds: float = 0.0


def campaign(seed: int, n: int, time_limit: float = TIME_LIMIT) -> Report:
    """Run ``n`` inputs from ``seed``, each in a fresh temporary directory."""
    report = Report()
    start = time.perf_counter()
    for i, case in enumerate(cases(seed, n)):
        work = Path(tempfile.mkdtemp(prefix="ccmc-fuzz-urdf-"))
        try:
            outcome = run(case, work, time_limit)
        finally:
            shutil.rmtree(work, ignore_errors=True)
        report.counts[(case.kind, outcome.kind)] += 1
        if outcome.kind == "failure":
            report.failures.append((i, case.kind, outcome.message))
        label = f"{case.kind}: {outcome.message.splitlines()[0][:120]}"
        if outcome.seconds > report.slowest[0]:
            report.slowest = (outcome.seconds, i, label)
        if outcome.wall > report.slowest_wall[0]:
            report.slowest_wall = (outcome.wall, i, label)
    report.seconds = time.perf_counter() - start
    return report


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--time-limit", type=float, default=TIME_LIMIT, help="CPU seconds an input may take")
    args = parser.parse_args()
    with contextlib.suppress(ImportError):
        import ccmc.urdf  # noqa: F401  (the import's own memory is part of the baseline)
    baseline = peak_rss_mb()
    report = campaign(args.seed, args.cases, args.time_limit)
    kinds = sorted({k for k, _ in report.counts})
    print(f"fuzz_urdf: {args.cases} inputs (seed {args.seed}) in {report.seconds:.1f} s")
    for kind in kinds:
        row = ", ".join(
            f"{o} {report.counts[(kind, o)]}" for o in ("robot", "refused", "failure") if report.counts[(kind, o)]
        )
        print(f"  {kind}: {row}")
    seconds, index, label = report.slowest
    print(f"slowest input (CPU): #{index} ({label}) {seconds:.3f} s")
    seconds, index, label = report.slowest_wall
    print(f"slowest input (wall): #{index} ({label}) {seconds:.3f} s; load average {os.getloadavg()[0]:.1f}")
    print(f"peak RSS: {peak_rss_mb():.0f} MB (after importing ccmc: {baseline:.0f} MB)")
    print(f"failures: {len(report.failures)}")
    for index, kind, message in report.failures[:20]:
        print(f"--- #{index} {kind}\n{message[:3000]}")
    return 1 if report.failures else 0


if __name__ == "__main__":
    sys.exit(main())
