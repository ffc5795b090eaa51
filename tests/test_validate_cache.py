"""``ccmc validate``'s cache (ccmc/validate_cache.py): a report is reused only while nothing it
depends on has changed, a damaged entry is a miss, and a cached run prints what a fresh one does."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
from shipped import ROOT
from typer.testing import CliRunner

import ccmc.cache
import ccmc.validate
import ccmc.validate_cache as cache_module
from ccmc.cli.main import app
from ccmc.spec.files import recording
from ccmc.validate_cache import ValidateCache

runner = CliRunner()
MESH_TASKS = ("envelope-organ.yaml", "envelope-cavity.yaml")


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The cache on, in a folder of the test's own (tests/conftest.py turns it off elsewhere)."""
    folder = tmp_path / "cache"
    monkeypatch.delenv("CCMC_NO_CACHE", raising=False)
    monkeypatch.setenv("CCMC_CACHE_DIR", str(folder))
    return folder / "validate"


@pytest.fixture
def counted(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """How many times the files were really checked (``validate_paths`` ran)."""
    calls: list[int] = []
    real = ccmc.validate.validate_paths

    def checking(*args: object, **kwargs: object) -> ccmc.validate.ValidationReport:
        calls.append(1)
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(ccmc.validate, "validate_paths", checking)
    return calls


def _run(*args: str) -> tuple[int, str, str]:
    result = runner.invoke(app, ["validate", *args])
    return result.exit_code, result.stdout, result.stderr


def _copy_tree(tmp_path: Path) -> Path:
    """robots/ and tasks/ (without the mesh tasks unless the mesh extra is there) in tmp_path/work."""
    work = tmp_path / "work"
    shutil.copytree(ROOT / "robots", work / "robots")
    shutil.copytree(ROOT / "tasks", work / "tasks")
    return work


def test_a_second_run_reuses_the_report_and_prints_the_same(cache: Path, counted: list[int], tmp_path: Path) -> None:
    work = _copy_tree(tmp_path)
    bad = work / "tasks" / "bad.yaml"
    bad.write_text("command: gaez\nobjectives:\n  - frame: camera\n    weights: [1, 2]\n")
    os.chdir(work)
    try:
        fresh = {}
        for flags in ([], ["--format", "json"], ["--format", "github"], ["--quiet"]):
            fresh[str(flags)] = runner.invoke(app, ["validate", "--no-cache", "robots", "tasks", *flags])
        counted.clear()
        for flags in (
            [],
            ["--format", "json"],
            ["--format", "github"],
            ["--quiet"],
        ):  # one entry: the format is printing
            for _ in range(2):
                result = _run("robots", "tasks", *flags)
                expected = fresh[str(flags)]
                assert result == (expected.exit_code, expected.stdout, expected.stderr), flags
                assert result[0] == 2 and "got 2 weights" in result[1]
        assert counted == [1]  # the first run checked the files, the seven after it did not
        first = _run("robots", "tasks", "--robot", "robots/plrcm.yaml")  # another entry
        assert _run("robots", "tasks", "--robot", "robots/plrcm.yaml") == first
        assert counted == [1, 1]
        # --verbose checks every pair: an entry of its own, and says the findings are an earlier run's
        counted.clear()
        first = _run("robots", "tasks", "-v")
        second = _run("robots", "tasks", "-v")
        assert counted == [1]
        note = "note: nothing changed since an earlier run on these files"
        assert note not in first[1] and note in second[1]
        assert [line for line in second[1].splitlines() if not line.startswith(note)] == first[1].splitlines()
        assert _run("robots", "tasks", "--no-cache") == _run("robots", "tasks")
        assert counted == [1, 1]  # --no-cache checked again (the run after it was a hit)
    finally:
        os.chdir(ROOT)


def _edit_and_see(work: Path, counted: list[int], path: Path, text: str, found: str) -> None:
    """After a cached run, editing ``path`` to ``text`` makes the next run check again and find ``found``."""
    code, out, _ = _run(str(work / "robots"), str(work / "tasks"))
    assert code == 0, out
    assert _run(str(work / "robots"), str(work / "tasks"))[0] == 0
    before = len(counted)
    path.write_text(text)
    code, out, _ = _run(str(work / "robots"), str(work / "tasks"))
    assert len(counted) == before + 1, "an edited input must be checked again"
    assert code == 2 and found in out, out


def test_every_input_of_a_report_invalidates_it(cache: Path, counted: list[int], tmp_path: Path) -> None:
    work = _copy_tree(tmp_path)
    for name in MESH_TASKS:  # the mesh tasks have a test of their own
        (work / "tasks" / name).unlink()
    # the file given
    task = work / "tasks" / "zoom-gaze.yaml"
    _edit_and_see(work, counted, task, task.read_text().replace("frame: gaze", "frame: gaez", 1), "gaez")
    shutil.copy(ROOT / "tasks" / "zoom-gaze.yaml", task)
    # a file it extends: plrcm-0deg.yaml extends plrcm.yaml
    base = work / "robots" / "plrcm.yaml"
    text = base.read_text()
    assert "extend: plrcm.yaml" in (work / "robots" / "plrcm-0deg.yaml").read_text()
    _edit_and_see(work, counted, base, text + "\nbogus_key: 1\n", "bogus_key")
    base.write_text(text)
    # a new file in a folder given
    _edit_and_see(work, counted, work / "tasks" / "new.yaml", "command: gaze\nobjectives: [{frame: nowhere, weights: [1]}]\n",
                  "new.yaml")  # fmt: skip
    (work / "tasks" / "new.yaml").unlink()
    # a file removed: the report changes (one task fewer)
    assert "16 tasks" in _run(str(work / "robots"), str(work / "tasks"))[1]
    (work / "tasks" / "zoom-gaze.yaml").unlink()
    assert "15 tasks" in _run(str(work / "robots"), str(work / "tasks"))[1]


def test_a_symlink_that_leads_elsewhere_invalidates_it(cache: Path, counted: list[int], tmp_path: Path) -> None:
    """extend: follows symlinks: a link retargeted (the bytes of the file named the same) is a change."""
    work = tmp_path / "links"
    (work / "parts").mkdir(parents=True)
    shutil.copy(ROOT / "robots" / "plrcm.yaml", work / "parts" / "good.yaml")
    (work / "parts" / "bad.yaml").write_text((work / "parts" / "good.yaml").read_text() + "\nbogus_key: 1\n")
    (work / "base.yaml").symlink_to(work / "parts" / "good.yaml")
    (work / "robot.yaml").write_text("extend: base.yaml\nname: linked\n")
    assert _run(str(work / "robot.yaml"))[0] == 0
    assert _run(str(work / "robot.yaml"))[0] == 0
    assert len(counted) == 1
    (work / "base.yaml").unlink()
    (work / "base.yaml").symlink_to(work / "parts" / "bad.yaml")
    code, out, _ = _run(str(work / "robot.yaml"))
    assert len(counted) == 2 and code == 2 and "bogus_key" in out


def test_a_mesh_file_is_an_input(cache: Path, counted: list[int], tmp_path: Path) -> None:
    pytest.importorskip("coal", reason="mesh regions need the mesh extra: pip install 'ccmc[mesh]'")
    work = _copy_tree(tmp_path)
    args = (str(work / "robots" / "plrcm.yaml"), str(work / "tasks" / "envelope-organ.yaml"))
    assert _run(*args)[0] == 0
    assert _run(*args)[0] == 0
    assert len(counted) == 1
    (work / "tasks" / "meshes" / "organ.stl").write_bytes(b"")
    code, out, _ = _run(*args)
    assert len(counted) == 2 and code == 2 and "organ.stl is empty" in out


def test_a_change_of_code_or_folder_is_another_entry(
    cache: Path, counted: list[int], monkeypatch: pytest.MonkeyPatch
) -> None:
    files = [str(ROOT / "robots" / "plrcm.yaml"), str(ROOT / "tasks" / "zoom-gaze.yaml")]
    key = ValidateCache.for_run(files, None, False)
    assert key is not None
    assert ValidateCache.for_run(files, None, True) != key
    assert ValidateCache.for_run(files, [files[0]], False) != key
    assert ValidateCache.for_run(files[::-1], None, False) != key
    real = cache_module.code_fingerprint
    monkeypatch.setattr(cache_module, "code_fingerprint", lambda: [*real(), "another ccmc"])
    assert ValidateCache.for_run(files, None, False) != key


@pytest.mark.parametrize(
    "damage",
    [
        b"",
        b"{",
        b"[]",
        b"null",
        b'{"version": 1}',
        b"[" * 100_000 + b"]" * 100_000,
        "tampered",
        "wrong types",
        "not a report",
        "reads too much",
    ],
)
def test_a_damaged_entry_is_a_miss(cache: Path, counted: list[int], damage: bytes | str) -> None:
    args = (str(ROOT / "robots" / "plrcm.yaml"), str(ROOT / "tasks" / "zoom-gaze.yaml"))
    fresh = _run(*args)
    (entry,) = cache.glob("*.json")
    data = json.loads(entry.read_text())
    if damage == "tampered":  # an input noted with another hash: the files must be checked again
        data["inputs"][0][3] = "0" * 64
        entry.write_text(json.dumps(data))
    elif damage == "wrong types":
        data["report"]["files"][0]["issues"] = [[1, 2, 3, 4, 5]]
        entry.write_text(json.dumps(data))
    elif damage == "reads too much":  # an edited limit: refused, not read (nor is a huge list of inputs)
        data["inputs"][0][2] = 1 << 40
        entry.write_text(json.dumps(data))
    elif damage == "not a report":
        data["report"] = {"files": "x"}
        entry.write_text(json.dumps(data))
    else:
        assert isinstance(damage, bytes)
        entry.write_bytes(damage)
    assert _run(*args) == fresh
    assert len(counted) == 2  # checked again
    assert _run(*args) == fresh and len(counted) == 2  # and stored again


def test_an_entry_that_is_not_a_file_is_a_miss(cache: Path, counted: list[int]) -> None:
    args = (str(ROOT / "robots" / "plrcm.yaml"),)
    fresh = _run(*args)
    (entry,) = cache.glob("*.json")
    entry.unlink()
    os.mkfifo(entry)  # reading it must not block
    assert _run(*args) == fresh and len(counted) == 2


def test_a_cache_that_cannot_be_written_only_means_no_cache(
    tmp_path: Path, counted: list[int], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("CCMC_NO_CACHE", raising=False)
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("CCMC_CACHE_DIR", str(blocker))  # its validate/ cannot be made
    args = (str(ROOT / "robots" / "plrcm.yaml"),)
    assert _run(*args)[0] == 0 and _run(*args)[0] == 0
    assert len(counted) == 2


def test_no_cache_writes_nothing(cache: Path, counted: list[int], monkeypatch: pytest.MonkeyPatch) -> None:
    args = (str(ROOT / "robots" / "plrcm.yaml"),)
    assert _run(*args, "--no-cache")[0] == 0
    assert not cache.exists()
    monkeypatch.setenv("CCMC_NO_CACHE", "1")
    assert _run(*args)[0] == 0 and _run(*args)[0] == 0
    assert not cache.exists() and len(counted) == 3


def test_the_cache_keeps_at_most_max_entries(cache: Path, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(ccmc.cache, "MAX_ENTRIES", 8)
    robot = ROOT / "robots" / "plrcm.yaml"
    for k in range(20):
        copy = tmp_path / f"robot{k}.yaml"
        shutil.copy(robot, copy)
        assert _run(str(copy))[0] == 0
        assert len(list(cache.glob("*.json"))) <= 8
    assert not list(cache.glob(".entry-*"))  # no temporary file left


def test_a_run_with_a_sweep_is_not_stored(cache: Path) -> None:
    sweeps = sorted((ROOT / "sweeps").glob("*.yaml"))
    assert sweeps
    assert _run(str(sweeps[0]))[0] == 0
    assert not list(cache.glob("*.json"))


def test_recording_notes_reads_and_resolved_paths(tmp_path: Path) -> None:
    from ccmc.robot_file import load_robot

    with recording() as noted:
        load_robot(ROOT / "robots" / "plrcm-0deg.yaml")
    kinds = {(what, Path(path).name) for what, path, _, _ in noted}
    assert ("read", "plrcm-0deg.yaml") in kinds and ("read", "plrcm.yaml") in kinds
    assert any(what == "resolve" for what, *_ in noted)
    with recording() as outside:
        pass
    load_robot(ROOT / "robots" / "plrcm.yaml")  # outside a recording: nothing noted
    assert outside == []


def test_the_largest_read_an_entry_may_ask_for_is_the_largest_a_check_makes() -> None:
    from ccmc.envelope.mesh import MAX_MESH_BYTES
    from ccmc.limits import MAX_SPEC_BYTES

    assert max(MAX_MESH_BYTES, MAX_SPEC_BYTES) <= cache_module.MAX_READ


def test_a_mesh_symlink_that_leads_out_of_the_folder_is_an_input(
    cache: Path, counted: list[int], tmp_path: Path
) -> None:
    """A mesh path refused because its link leads out of the task's folder is checked again when
    the link is made to lead inside (no file was read: the resolved path is the input)."""
    work = _copy_tree(tmp_path)
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    shutil.copy(work / "tasks" / "meshes" / "organ.stl", outside / "organ.stl")
    link = work / "tasks" / "meshes" / "linked.stl"
    link.symlink_to(outside / "organ.stl")
    task = work / "tasks" / "envelope-organ.yaml"
    task.write_text(task.read_text().replace("meshes/organ.stl", "meshes/linked.stl"))
    args = (str(work / "robots" / "plrcm.yaml"), str(task))
    code, out, _ = _run(*args)
    assert code == 2 and "leads out of it" in out, out
    assert _run(*args) == (code, out, "") or _run(*args)[0] == 2
    assert len(counted) == 1
    link.unlink()
    link.symlink_to(work / "tasks" / "meshes" / "organ.stl")
    code, out, _ = _run(*args)
    assert len(counted) == 2 and code == 0, out


def test_schema_comes_from_the_cache_exactly_as_generated(
    cache: Path, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    import ccmc.cli.schema as schema_module

    fresh = runner.invoke(app, ["schema", "--no-cache"])
    assert fresh.exit_code == 0
    assert not (cache.parent / "schema").exists()  # --no-cache kept nothing
    generated: list[int] = []
    real = schema_module.schemas

    def generating() -> dict[str, dict[str, object]]:
        generated.append(1)
        return real()

    monkeypatch.setattr(schema_module, "schemas", generating)
    first = runner.invoke(app, ["schema"])
    second = runner.invoke(app, ["schema"])
    assert first.stdout == second.stdout == fresh.stdout
    assert generated == [1]
    out = tmp_path / "out"
    assert runner.invoke(app, ["schema", "--out", str(out)]).exit_code == 0 and generated == [1]
    for kind, name in schema_module.SCHEMA_FILES.items():  # the files the repository ships, byte for byte
        assert (out / name).read_text() == (ROOT / "schemas" / name).read_text(), kind
    # a damaged entry, or one of other code: generated again
    (entry,) = (cache.parent / "schema").glob("*.json")
    entry.write_text(json.dumps({"version": 1, "key": entry.stem, "schemas": {"robot": []}}))
    assert runner.invoke(app, ["schema"]).stdout == fresh.stdout and generated == [1, 1]
    real_fingerprint = ccmc.cache.code_fingerprint
    monkeypatch.setattr(ccmc.cache, "code_fingerprint", lambda: [*real_fingerprint(), "another ccmc"])
    assert runner.invoke(app, ["schema"]).stdout == fresh.stdout and generated == [1, 1, 1]
