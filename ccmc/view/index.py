"""An ``index.html`` that links a folder's run views and its report (``ccmc reproduce --out DIR``).

A plain page, no script: one table per group of runs (task, robot, steps ok and not, where the
run stops) with a link to each run's view, and links to the report and the figure. Links are
relative, so the folder can be moved or archived whole.
"""

from __future__ import annotations

import html
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

from ccmc.simulate import Trajectory


@dataclass(frozen=True)
class IndexEntry:
    """One run in the index: its group (a table), the view file, the run."""

    group: str
    view: Path
    run: Trajectory


def _link(target: Path, folder: Path, text: str) -> str:
    href = quote(Path(os.path.relpath(target, folder)).as_posix())
    return f'<a href="{html.escape(href)}">{html.escape(text)}</a>'


def render_index(folder: Path, title: str, entries: Sequence[IndexEntry], extras: Sequence[tuple[str, Path]]) -> str:
    """The index page of ``folder``: ``extras`` (label, file) first, then a table per group."""
    from ccmc import __version__

    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title>",
        "<style>body{font:14px/1.4 system-ui,sans-serif;margin:1.5em;color:#222}table{border-collapse:collapse;"
        "margin:.5em 0 1.5em}td,th{padding:2px 10px;border-bottom:1px solid #ddd;text-align:left}"
        ".bad{color:#b71c1c}</style>",
        f"</head><body><h1>{html.escape(title)}</h1>",
    ]
    if extras:
        links = " &middot; ".join(_link(path, folder, label) for label, path in extras)
        parts.append(f"<p>{links}</p>")
    groups: dict[str, list[IndexEntry]] = {}
    for e in entries:
        groups.setdefault(e.group, []).append(e)
    for group, members in groups.items():
        parts.append(f"<h2>{html.escape(group)}</h2>")
        parts.append("<table><tr><th>view</th><th>task</th><th>robot</th><th>steps</th><th>ok</th><th>stops</th></tr>")
        for e in members:
            run = e.run
            stop = run.stop()
            stops = "" if stop is None else f"step {stop.step}: {stop.status}"
            parts.append(
                "<tr>"
                f"<td>{_link(e.view, folder, e.view.name)}</td><td>{html.escape(run.task.name)}</td>"
                f"<td>{html.escape(run.robot.name)}</td><td>{run.steps}</td><td>{run.ok_steps}</td>"
                f'<td class="bad">{html.escape(stops)}</td>'
                "</tr>"
            )
        parts.append("</table>")
    parts.append(f"<p>Written by ccmc {html.escape(__version__)}. Each view is one self-contained file that opens "
                 "offline in a browser.</p></body></html>")  # fmt: skip
    return "\n".join(parts) + "\n"
