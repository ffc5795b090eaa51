"""Benchmark: how long the view of a 100-step run takes to show in headless Chromium, and its size.

Run from the repository root (needs Chromium, e.g. Debian's ``apt-get install -y chromium``,
and playwright from the test extra)::

    python benchmarks/view_render.py              # median and p90 over 10 fresh page loads
    python benchmarks/view_render.py --task envelope-cavity --robot panda-laparoscope
    python benchmarks/view_render.py --task envelope-elbow --robot panda-laparoscope --log

It writes the view of a shipped task's protocol run (default: pivot-gaze on the 8-axis PLRCM,
Section V, 100 steps; envelope-cavity adds a 4 512-face mesh region, a sphere and two parts) as
``ccmc view`` does (``--log``: the view of the run's step log, as ``ccmc view LOG.jsonl`` writes
it, with the scene poses and envelopes of each step), then opens it ``--runs`` times, each in a new
page of one browser, and reads from the page: the time from the start of navigation to the viewer
script starting (HTML and three.js parsed), to the scene built, and to the first frame drawn
(``performance.now()`` after the first ``renderer.render``; the browser's clock starts at
navigation). Chromium runs headless without a GPU, with SwiftShader's software WebGL: a browser
with a GPU draws faster. The target is a first frame within 2 s. This is a script, not a timed
test.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import statistics
import tempfile
from pathlib import Path

from ccmc import Controller, load_robot, load_task
from ccmc.simulate import simulate
from ccmc.steplog import StepLog
from ccmc.view import scene_from_log, write_html, write_scene

ROOT = Path(__file__).resolve().parent.parent
ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10, help="page loads (default 10)")
    parser.add_argument("--chromium", default=shutil.which("chromium") or "chromium", help="Chromium executable")
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=800)
    parser.add_argument("--task", default="pivot-gaze", help="a shipped task (tasks/NAME.yaml), its protocol run")
    parser.add_argument("--robot", default="plrcm", help="a shipped robot (robots/NAME.yaml)")
    parser.add_argument("--log", action="store_true", help="view the run's step log instead of the run")
    args = parser.parse_args()

    from playwright.sync_api import sync_playwright

    robot, task = load_robot(ROOT / "robots" / f"{args.robot}.yaml"), load_task(ROOT / "tasks" / f"{args.task}.yaml")
    with tempfile.TemporaryDirectory() as folder:
        page_file = Path(folder) / f"{args.task}_{args.robot}.html"
        if args.log:
            controller = Controller(robot, task)
            with StepLog(page_file.with_suffix(".jsonl"), controller) as log:
                run = simulate(robot, task, controller=controller, on_step=log.on_step)
            write_scene(scene_from_log(page_file.with_suffix(".jsonl")), page_file)
        else:
            run = simulate(robot, task)
            write_html(run, page_file)
        size = page_file.stat().st_size
        samples: dict[str, list[float]] = {"script": [], "built": [], "first frame": []}
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=args.chromium, args=ARGS)
            version = browser.version
            for _ in range(args.runs):
                page = browser.new_page(viewport={"width": args.width, "height": args.height})
                page.goto(page_file.as_uri())
                page.wait_for_function("window.ccmcView && window.ccmcView.ready", timeout=60_000)
                t = page.evaluate("ccmcView.timing")
                samples["script"].append(t["start"])
                samples["built"].append(t["built"])
                samples["first frame"].append(t["first"])
                page.close()
            browser.close()
    what = "view of the step log of" if args.log else "view of"
    print(f"{what} {args.task} on {args.robot}, {run.steps} steps: {size} bytes ({size / 1e6:.2f} MB)")
    print(f"Chromium {version}, headless, SwiftShader WebGL, {args.width}x{args.height}; {platform.machine()}, "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")  # fmt: skip
    print(f"from navigation start, over {args.runs} page loads (ms): median / p90")
    for name, values in samples.items():
        ordered = sorted(values)
        p90 = ordered[min(len(ordered) - 1, round(0.9 * (len(ordered) - 1)))]
        print(f"  {name:12s} {statistics.median(values):7.0f} / {p90:7.0f}")


if __name__ == "__main__":
    main()
