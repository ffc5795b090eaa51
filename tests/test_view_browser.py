"""The view of a shipped run in a real browser: headless Chromium (Debian's ``chromium``) through playwright.

``ccmc simulate`` runs pivot-gaze on the 8-axis PLRCM (Section V: infeasible from step 71) and
``ccmc view`` writes its page; the browser opens the file and the test checks, from the rendered
page: no console errors and no request but the file itself; the robot's part of the canvas is
not blank; two steps of the slider give two different pictures; the status of the first
infeasible step, reached with the page's own button, reads as such and names the blocking
joint limit. Without WebGL the page says so and its controls still work.

Chromium runs headless without a GPU, so WebGL is SwiftShader's (``--enable-unsafe-swiftshader``,
which Chromium needs for that since version 137). The tests skip, saying why, only where no
Chromium is installed (``apt-get install -y chromium``; .ci/run installs it). With
``CCMC_UPDATE_SCREENSHOT=1`` the last test also writes docs/view.png, the README's picture.
"""

from __future__ import annotations

import io
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from shipped import ROOT
from typer.testing import CliRunner

from ccmc.cli.main import app
from ccmc.view.run_data import read_table

pytestmark = pytest.mark.slow  # a browser start and page loads with software WebGL: about 20 s

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
CHROMIUM_ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
VIEWPORT = {"width": 1280, "height": 800}
BACKGROUND = np.array([246, 246, 243])  # the stage's colour (viewer.js, viewer.css)
SCREENSHOT = ROOT / "docs" / "view.png"


def find_chromium() -> str | None:
    """The Chromium to use: ``$CCMC_CHROMIUM``, else the first of CHROMIUM_NAMES on the PATH."""
    given = os.environ.get("CCMC_CHROMIUM")
    if given:
        return given
    return next((found for name in CHROMIUM_NAMES if (found := shutil.which(name))), None)


@pytest.fixture(scope="module")
def playwright() -> Iterator[Any]:
    """Playwright's driver, to launch the system's Chromium (playwright downloads no browser here)."""
    if find_chromium() is None:
        pytest.skip(
            "no Chromium on this machine: install it with `apt-get install -y chromium` (README, 'Seeing a run')"
        )
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        yield p


@pytest.fixture(scope="module")
def chromium(playwright: Any) -> Iterator[Any]:
    browser = playwright.chromium.launch(executable_path=find_chromium(), args=CHROMIUM_ARGS)
    yield browser
    browser.close()


@pytest.fixture(scope="module")
def pivot_view(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The view of pivot-gaze on plrcm, written by ``ccmc simulate`` then ``ccmc view``."""
    folder = tmp_path_factory.mktemp("browser")
    runner = CliRunner()
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(ROOT)
        run = [
            "simulate", "tasks/pivot-gaze.yaml", "--robot", "robots/plrcm.yaml", "--out", str(folder / "pivot.csv"), "-q"
        ]  # fmt: skip
        assert runner.invoke(app, run).exit_code == 0
        assert runner.invoke(app, ["view", str(folder / "pivot.csv"), "-q"]).exit_code == 0
    return folder / "pivot.html"


class Page:
    """One opened view: the playwright page and everything it said on the console or fetched."""

    def __init__(self, browser: Any, url: str) -> None:
        self.page = browser.new_page(viewport=VIEWPORT)
        self.console: list[str] = []
        self.requests: list[str] = []
        self.page.on("console", lambda m: self.console.append(f"{m.type}: {m.text}"))
        self.page.on("pageerror", lambda e: self.console.append(f"pageerror: {e}"))
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.page.goto(url)
        self.page.wait_for_function("window.ccmcView && window.ccmcView.ready", timeout=30_000)

    def errors(self) -> list[str]:
        return [m for m in self.console if m.startswith(("error", "pageerror"))]

    def pixels(self, clip: dict[str, float] | None = None) -> np.ndarray:
        """The page (or ``clip`` of it) as an RGB array, from a screenshot."""
        from PIL import Image

        png = self.page.screenshot(clip=clip) if clip else self.page.screenshot()
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)

    def robot_clip(self) -> dict[str, float]:
        box = self.page.evaluate("ccmcView.robotBox()")
        return {"x": box["x"], "y": box["y"], "width": box["right"] - box["x"], "height": box["bottom"] - box["y"]}

    def canvas_clip(self) -> dict[str, float]:
        box = self.page.locator("#ccmc-canvas").bounding_box()
        assert box is not None
        return box

    def status(self) -> str:
        return str(self.page.inner_text("#ccmc-status"))


@pytest.fixture(scope="module")
def view(chromium: Any, pivot_view: Path) -> Iterator[Page]:
    """The view opened once; each test drives it from a step it sets itself."""
    page = Page(chromium, pivot_view.as_uri())
    yield page
    page.page.close()


def go_to(view: Page, key: str, step: int) -> None:
    """Move the slider with one of its own keys (Home: the start, End: the last step), as a user would."""
    view.page.locator("#ccmc-slider").focus()
    view.page.keyboard.press(key)
    assert view.page.evaluate("ccmcView.step()") == step
    view.page.wait_for_timeout(50)  # the frame is drawn on the next animation frame


def test_the_view_renders_the_robot_without_errors_or_fetches(view: Page, pivot_view: Path) -> None:
    assert view.page.evaluate("ccmcView.webgl") is True
    assert view.errors() == []
    assert view.requests == [pivot_view.as_uri()]  # nothing from the network, not even another file
    go_to(view, "Home", 0)
    assert view.status() == "start (q0), before step 1 of 100"
    clip = view.robot_clip()
    assert clip["width"] > 60 and clip["height"] > 60  # the robot spans part of the canvas
    region = view.pixels(clip)
    drawn = np.abs(region - BACKGROUND).max(axis=2) > 40
    assert drawn.mean() > 0.03, f"only {drawn.mean():.1%} of the robot's region is drawn"
    colours = {tuple(c) for c in region[drawn].reshape(-1, 3)[::7] // 16}
    assert len(colours) >= 8  # links, joints of both kinds, triads: not one flat colour
    # few shader programs: a software renderer takes a few tenths of a second for each (docs/view.md)
    assert len(view.page.evaluate("ccmcView.programs()")) <= 6


def test_two_steps_of_the_slider_are_two_pictures(view: Page) -> None:
    clip = view.canvas_clip()
    go_to(view, "Home", 0)
    first = view.pixels(clip)
    go_to(view, "End", 100)
    assert view.page.inner_text("#ccmc-step") == "step 100 / 100"
    second = view.pixels(clip)
    changed = np.abs(first - second).max(axis=2) > 40
    assert changed.mean() > 0.002, f"only {changed.mean():.2%} of the canvas changed between steps 0 and 100"
    assert view.errors() == []


def test_the_first_infeasible_step_reads_as_such(view: Page, pivot_view: Path) -> None:
    table = read_table(pivot_view.with_suffix(".csv"))
    first = table.status.index("infeasible") + 1
    assert first == 71
    go_to(view, "Home", 0)
    view.page.click("#ccmc-stop")  # "next not ok"
    assert view.page.evaluate("ccmcView.step()") == first
    assert view.status() == f"step {first} of 100: infeasible"
    assert "ccmc-bad" in (view.page.get_attribute("#ccmc-status", "class") or "")
    rows = view.page.locator("#ccmc-blocking li").all_inner_texts()
    assert any(r.startswith("joint-limits d3 lower: needs") for r in rows), rows
    assert view.page.inner_text("#ccmc-message") == "no motion meets every hard constraint"
    # the joint table marks d3 at its lower limit (-100 mm)
    d3 = view.page.locator("#ccmc-joints tr", has_text="d3")
    assert "-100.0000 mm" in d3.inner_text() and d3.get_attribute("class") == "ccmc-at-limit"
    view.page.click("#ccmc-next")
    assert view.status() == f"step {first + 1} of 100: infeasible"
    assert "as diagnosed at step 71" in view.page.inner_text("#ccmc-blocking-head")
    assert view.errors() == []
    if os.environ.get("CCMC_UPDATE_SCREENSHOT"):  # the README's picture, from this very page
        view.page.click("#ccmc-prev")
        view.page.wait_for_timeout(300)
        SCREENSHOT.write_bytes(view.page.screenshot())


@pytest.fixture(scope="module")
def cavity_view(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The view of envelope-cavity on the Panda (a mesh keep-in, a sphere keep-out, a port)."""
    folder = tmp_path_factory.mktemp("envelopes")
    runner = CliRunner()
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(ROOT)
        csv = str(folder / "cavity.csv")
        run = ["simulate", "tasks/envelope-cavity.yaml", "--robot", "robots/panda-laparoscope.yaml", "--out", csv, "-q"]
        assert runner.invoke(app, run).exit_code == 0
        assert runner.invoke(app, ["view", csv, "-q"]).exit_code == 0
    return folder / "cavity.html"


def test_envelopes_are_drawn_keep_in_and_keep_out_apart_with_their_clearances(chromium: Any, cavity_view: Path) -> None:
    from ccmc.view.envelopes import AT_MARGIN
    from ccmc.view.run_file import scene_from_run

    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(ROOT)
        scene = scene_from_run(cavity_view.with_suffix(".csv"))
    cavity, organ = scene.envelopes
    k = int(np.argmax(organ.clearance <= organ.margin + AT_MARGIN))  # the tip sliding around the organ
    assert organ.clearance[k] <= organ.margin + AT_MARGIN
    view = Page(chromium, cavity_view.as_uri())
    try:
        assert view.errors() == []
        assert len(view.page.evaluate("ccmcView.programs()")) <= 6  # the envelopes add none (docs/view.md)
        view.page.evaluate(f"ccmcView.setStep({k})")
        view.page.wait_for_timeout(50)
        lines = view.page.locator("#ccmc-ports .ccmc-envelope")
        assert lines.all_inner_texts() == [
            f"keep-in cavity: shaft clearance {cavity.clearance[k]:.3f} mm (margin 5.000 mm)",
            f"keep-out organ: tip clearance {organ.clearance[k]:.3f} mm (margin 3.000 mm)",
        ]
        assert lines.nth(1).get_attribute("class") == "ccmc-envelope ccmc-touch"  # at its margin
        labels = view.page.inner_text("#ccmc-labels")
        assert "cavity (keep in, margin 5.00 mm)" in labels and "organ (keep out, margin 3.00 mm)" in labels
        assert "shaft (cavity)" in labels and "tip (organ)" in labels
        clip = view.canvas_clip()
        shown = view.pixels(clip)
        for layer, least in (("regions", 0.005), ("envelope parts", 0.0005)):  # the parts are thin
            box = view.page.get_by_label(layer, exact=True)
            box.uncheck()
            view.page.wait_for_timeout(50)
            hidden = view.pixels(clip)
            box.check()
            changed = np.abs(shown - hidden).max(axis=2) > 20
            assert changed.mean() > least, f"hiding the {layer} changed only {changed.mean():.2%} of the canvas"
            if layer == "regions":  # the keep-in region is green, the keep-out red
                r, g = shown[changed][:, 0], shown[changed][:, 1]
                assert (g > r + 10).sum() > 200 and (r > g + 10).sum() > 200
        view.page.click("#ccmc-focus")  # the camera closes in on the regions and parts
        view.page.wait_for_timeout(50)
        close = view.pixels(clip)
        assert (np.abs(close - shown).max(axis=2) > 40).mean() > 0.1
        assert view.errors() == []
        if os.environ.get("CCMC_UPDATE_SCREENSHOT"):  # docs/view.md's picture of envelopes
            view.page.evaluate("document.getElementById('ccmc-side').scrollTop = 0")
            view.page.wait_for_timeout(300)
            (ROOT / "docs" / "view-envelopes.png").write_bytes(view.page.screenshot())
    finally:
        view.page.close()


@pytest.fixture(scope="module")
def log_view(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The view of a step log of envelope-elbow whose patient frame moves 40 mm before log step 20
    (the view's step 21), whose margin goes to 25 mm from step 11 and which is disabled from step
    31 (tests/test_steplog_envelopes.py), written by ``ccmc view LOG.jsonl``."""
    from test_steplog_envelopes import _run

    log = tmp_path_factory.mktemp("log") / "moved.jsonl"
    _run(log)
    assert CliRunner().invoke(app, ["view", str(log), "-q"]).exit_code == 0
    return log.with_suffix(".html")


def test_a_log_s_view_moves_the_region_at_its_step(chromium: Any, log_view: Path) -> None:
    view = Page(chromium, log_view.as_uri())
    try:
        assert view.errors() == []
        assert len(view.page.evaluate("ccmcView.programs()")) <= 6  # a region that changes adds none
        clip = view.canvas_clip()
        others = ("robot", "frames", "paths", "port and shaft", "envelope parts", "labels", "grid")
        for layer in others:
            view.page.get_by_label(layer, exact=True).uncheck()  # only the region is drawn
        shown = {}
        for k in (19, 20, 21):
            view.page.evaluate(f"ccmcView.setStep({k})")
            view.page.wait_for_timeout(50)
            shown[k] = view.pixels(clip)
        still, moved = ((np.abs(shown[k] - shown[k + 1]).max(axis=2) > 20).mean() for k in (19, 20))
        assert still == 0 and moved > 0.005, (still, moved)  # the box moves at step 21, not before
        view.page.get_by_label("labels", exact=True).check()
        for k, margin, disabled in ((10, "10.00", ""), (11, "25.00", ""), (31, "25.00", ", disabled")):
            view.page.evaluate(f"ccmcView.setStep({k})")
            view.page.wait_for_timeout(50)
            label = f"patient (keep out, margin {margin} mm, in scene frame patient{disabled})"
            assert label in view.page.inner_text("#ccmc-labels"), k
        line = view.page.inner_text("#ccmc-ports .ccmc-envelope")
        assert line == "keep-out patient: forearm (disabled) (margin 25.000 mm)"
        assert view.errors() == []
    finally:
        view.page.close()


def test_without_webgl_the_page_says_so_and_still_steps(playwright: Any, pivot_view: Path) -> None:
    browser = playwright.chromium.launch(executable_path=find_chromium(), args=["--disable-webgl", "--disable-3d-apis"])
    try:
        view = Page(browser, pivot_view.as_uri() + "#step=80")
        assert view.page.evaluate("ccmcView.webgl") is False
        assert "could not start WebGL" in view.page.inner_text("#ccmc-nogl")
        assert view.status() == "step 80 of 100: infeasible"  # #step=N opens at step N
        view.page.click("#ccmc-prev")
        assert view.status() == "step 79 of 100: infeasible"
        assert [m for m in view.errors() if "WebGL" not in m] == []  # three.js reports the missing context
    finally:
        browser.close()
