"""The run folder never serves a wrong result (cache integrity) and never
mixes two runs' files (stale files are removed before a run writes).

Each damage below was seen to be served as a finished run before the
manifest existed; now a rerun must recompute, say why in one line, and end
with the same files an undamaged run writes.
"""
from __future__ import annotations

import json
import time

import numpy as np
import pandas as pd
import pytest

from baselines.backend import run as run_any
from baselines.engine import available
from dgem import builders, run
from dgem.runfolder import RunFolder


@pytest.fixture(scope="module")
def cell():
    return builders.paper_cell("paper-A", 0.5, 10.0, strain=0.2, seed=2).replace(
        observables=("stress", "reynolds", "kinetic", "coordination", "trajectory"))


def _cut_mid_line(p):
    b = p.read_bytes()
    p.write_bytes(b[: len(b) - 40])


def _header_only(p):
    p.write_text(p.read_text().splitlines()[0] + "\n")


DAMAGES = {
    "series cut mid-line": ("series.csv", _cut_mid_line),
    "series header only": ("series.csv", _header_only),
    "series replaced": ("series.csv", lambda p: p.write_text("hello,world\n")),
    "series one digit changed": ("series.csv", lambda p: p.write_text(p.read_text().replace("1", "2", 1))),
    "final state missing": ("final_state.csv", lambda p: p.unlink()),
    "final state truncated": ("final_state.csv", _cut_mid_line),
    "trajectory truncated": ("trajectory.npz", _cut_mid_line),
    "meta.json truncated": ("meta.json", _cut_mid_line),
    "meta.json removed": ("meta.json", lambda p: p.unlink()),  # an unfinished run, said to be one
}


@pytest.mark.parametrize("method", ["verlet", "dgem-picard"])
@pytest.mark.parametrize("damage", list(DAMAGES))
def test_a_damaged_run_is_recomputed_and_says_why(tmp_path, cell, method, damage):
    first = run.run(cell, method, tmp_path, progress=False)
    name, hurt = DAMAGES[damage]
    hurt(tmp_path / name)
    again = run.run(cell, method, tmp_path, progress=False)
    assert not again.reused and again.status == "completed"
    assert again.discarded and "\n" not in again.discarded, again.discarded
    pd.testing.assert_frame_equal(again.series, first.series)
    assert RunFolder(tmp_path).finished(first.meta["key"]) is not None


@pytest.mark.skipif(not available("lammps"), reason="LAMMPS not installed")
@pytest.mark.parametrize("damage", ["series cut mid-line", "final state missing", "series one digit changed"])
def test_a_damaged_engine_run_is_recomputed(tmp_path, cell, damage):
    first = run_any(cell, "lammps", tmp_path)
    name, hurt = DAMAGES[damage]
    hurt(tmp_path / name)
    again = run_any(cell, "lammps", tmp_path)
    assert not again.reused and again.discarded
    pd.testing.assert_frame_equal(again.series, first.series)
    # the manifest covers the engine's own files too
    assert any(k.startswith("engine/") for k in RunFolder(tmp_path).meta()["files"])


def test_an_intact_run_is_reused(tmp_path, cell):
    first = run.run(cell, "verlet", tmp_path, progress=False)
    again = run.run(cell, "verlet", tmp_path, progress=False)
    assert again.reused and not again.discarded
    files = RunFolder(tmp_path).meta()["files"]
    assert set(files) == {"series.csv", "initial_state.csv", "final_state.csv", "trajectory.npz"}
    assert all(size > 0 and len(digest) == 64 for size, digest in files.values())
    pd.testing.assert_frame_equal(again.series, first.series)


def test_another_seed_never_serves_under_this_runs_name(tmp_path, cell, monkeypatch):
    """Seed 2 runs into the folder that holds seed 1's finished run and fails on
    meta.json (a full disk); the rerun of seed 1 must not return seed 2's data."""
    seed1 = run.run(cell, "verlet", tmp_path, progress=False)
    seed2 = builders.paper_cell("paper-A", 0.5, 10.0, strain=0.2, seed=3).replace(observables=cell.observables)

    def full_disk(self, meta):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(RunFolder, "write_meta", full_disk)
    with pytest.raises(OSError):
        run.run(seed2, "verlet", tmp_path, progress=False)
    monkeypatch.undo()
    again = run.run(cell, "verlet", tmp_path, progress=False)
    assert not again.reused
    pd.testing.assert_frame_equal(again.series, seed1.series)
    np.testing.assert_array_equal(RunFolder(tmp_path).state("initial")["x"], cell.particles.arrays()["x"] % cell.domain.length)


def test_an_older_meta_without_a_manifest_is_not_trusted(tmp_path, cell):
    first = run.run(cell, "verlet", tmp_path, progress=False)
    meta = json.loads((tmp_path / "meta.json").read_text())
    del meta["files"]
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    again = run.run(cell, "verlet", tmp_path, progress=False)
    assert not again.reused and "manifest" in again.discarded
    pd.testing.assert_frame_equal(again.series, first.series)


# ------------------------------------------------------------ stale files


def test_an_unstable_run_leaves_no_final_state_of_an_earlier_run(tmp_path, cell):
    run.run(cell, "verlet", tmp_path, progress=False)
    assert (tmp_path / "final_state.csv").exists()
    with pytest.raises(run.RunFailed):
        run.run(cell, "verlet", tmp_path, dt=3e-4, allow_unstable_dt=True, progress=False)
    assert not (tmp_path / "final_state.csv").exists() and (tmp_path / "last_good_state.csv").exists()
    assert not (tmp_path / "trajectory.npz").exists() or RunFolder(tmp_path).meta()["status"] == "unstable"


def test_a_finished_run_leaves_no_last_good_state_and_no_old_trajectory(tmp_path, cell):
    with pytest.raises(run.RunFailed):
        run.run(cell, "verlet", tmp_path, dt=3e-4, allow_unstable_dt=True, progress=False)
    assert (tmp_path / "last_good_state.csv").exists()
    plain = cell.replace(observables=("stress",))
    run.run(plain, "verlet", tmp_path, progress=False)
    assert not (tmp_path / "last_good_state.csv").exists()
    assert not (tmp_path / "trajectory.npz").exists()  # this run asked for none


@pytest.mark.skipif(not available("lammps"), reason="LAMMPS not installed")
def test_an_engine_run_leaves_no_native_checkpoint(tmp_path, cell):
    (tmp_path / "checkpoint.npz").write_bytes(b"left by a native run")
    run_any(cell, "lammps", tmp_path)
    assert not (tmp_path / "checkpoint.npz").exists()


def test_files_the_schema_does_not_name_are_left_alone(tmp_path, cell):
    """Beside a run's own files (a folder no run wrote is refused: below)."""
    run.run(cell, "verlet", tmp_path, progress=False)
    (tmp_path / "notes.txt").write_text("mine")
    run.run(cell, "verlet", tmp_path, force=True, progress=False)
    assert (tmp_path / "notes.txt").read_text() == "mine"


def _same_summary(a: dict, b: dict) -> bool:
    """Equal keys in equal order and equal values, NaN equal to NaN."""
    return list(a) == list(b) and all(x == y or (isinstance(x, float) and np.isnan(x) and np.isnan(y))
                                      for x, y in zip(a.values(), b.values()))


def test_a_cached_summary_is_the_computed_one_and_only_for_its_run_and_code(tmp_path, cell, monkeypatch):
    """The analysis's run summary, cached in the run folder (derived/), is
    read back with the same values and column order; it is computed again
    when the run is redone (another meta.json), when the analysis code
    changes, and when the cached file is damaged; a rerun removes it."""
    from comparisons import analysis

    run.run(cell, "verlet", tmp_path, progress=False)
    want = analysis.run_summary(tmp_path)
    assert any(isinstance(v, float) and np.isnan(v) for v in want.values())  # NaN round-trips too
    first = analysis.cached_summary(tmp_path)
    assert _same_summary(first, want)
    cached = tmp_path / "derived" / f"{analysis.SUMMARY}.json"
    assert cached.exists()
    calls = []
    real = analysis.run_summary
    monkeypatch.setattr(analysis, "run_summary", lambda folder, start=None: calls.append(folder) or real(folder, start))
    assert _same_summary(analysis.cached_summary(tmp_path), want) and not calls  # served from the cache
    # a damaged cache file is computed again, never served
    cached.write_text(cached.read_text()[:-30])
    assert _same_summary(analysis.cached_summary(tmp_path), want) and len(calls) == 1
    # a series changed behind the manifest's back: computed again, from the files as they are
    original = (tmp_path / "series.csv").read_bytes()
    series = RunFolder(tmp_path).series()
    series["tau"] *= 3.0
    RunFolder(tmp_path).write_series(series)
    tripled = analysis.cached_summary(tmp_path)
    assert len(calls) == 2 and tripled["tau"] == pytest.approx(3 * want["tau"], rel=1e-12)
    (tmp_path / "series.csv").write_bytes(original)
    # other analysis code: computed again
    monkeypatch.setattr(analysis, "summary_code", lambda: "other code")
    analysis.cached_summary(tmp_path)
    assert len(calls) == 3
    monkeypatch.undo()
    # a summary written under another meta.json (a run redone in place) is not served
    doc = json.loads(cached.read_text())
    doc["value"] = [[k, 0.0] for k, _ in doc["value"]]
    doc["fingerprint"]["meta_sha256"] = "0" * 64
    cached.write_text(json.dumps(doc))
    assert _same_summary(analysis.cached_summary(tmp_path), want)
    # a rerun removes the derived results with the rest of the old run
    run.run(cell, "verlet", tmp_path, force=True, progress=False)
    assert not (tmp_path / "derived").exists()


def test_the_fingerprint_changes_with_any_write_to_a_file_of_the_run(tmp_path, cell):
    """RunFolder.fingerprint, on which derived results, the campaign cache's
    check and the report's rest: stable while nothing is written; an atomic
    rewrite with the same bytes, an in-place edit of the same size and a
    rewritten meta.json each change it."""
    run.run(cell, "verlet", tmp_path, progress=False)
    folder = RunFolder(tmp_path)
    first = folder.fingerprint()
    assert folder.fingerprint() == first and set(first["files"]) == set(folder.meta()["files"])
    folder.write_series(folder.series())  # the same values, a new file
    second = folder.fingerprint()
    assert second != first and second["meta_sha256"] == first["meta_sha256"]
    path = tmp_path / "final_state.csv"
    text = path.read_bytes()
    time.sleep(0.01)  # past the file system clock's tick
    with open(path, "r+b") as fh:  # one byte flipped in place: same size, same inode
        fh.seek(len(text) // 2)
        fh.write(bytes([text[len(text) // 2] ^ 1]))
    assert folder.fingerprint() != second


# ------------------------------------------------- meta.json seals itself


@pytest.mark.parametrize("field, value", [
    ("method", "dgem-picard"), ("dt", 2e-5), ("law", "lammps"), ("steps", 7), ("status", "separated"),
    ("scene.material.kn", 1.0), ("params", {"tol": 1e-3}), ("files.final_state.csv", None),
])
def test_an_edited_meta_json_is_not_served(tmp_path, cell, field, value):
    """Issue 29: meta.json with method, dt, law, steps or a scene value
    edited, or a file dropped from its manifest (and that file then edited),
    was served as the finished run.  Each edit now recomputes, with a note."""
    first = run.run(cell, "verlet", tmp_path, progress=False)
    meta = json.loads((tmp_path / "meta.json").read_text())
    if field.startswith("files."):
        del meta["files"]["final_state.csv"]
        final = tmp_path / "final_state.csv"
        final.write_text(final.read_text().replace("0.", "1.", 1))
    elif field.startswith("scene."):
        meta["scene"]["material"]["kn"] = value
    else:
        meta[field] = value
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    again = run.run(cell, "verlet", tmp_path, progress=False)
    assert not again.reused and ("seal" in again.discarded or "another run" in again.discarded), again.discarded
    pd.testing.assert_frame_equal(again.series, first.series)
    assert RunFolder(tmp_path).check(RunFolder(tmp_path).meta()["key"])[1] == ""


@pytest.mark.parametrize("field, value", [
    ("method", "dgem-picard"), ("dt", 2e-5), ("scene.material.kn", 1.0), ("params", {"tol": 1e-3}),
    # a row disc's vy: the rows' motion sets it, so the scene read back drops it and hashes to the same key
    ("scene.particles.vy", 0.25),
])
def test_a_resealed_meta_json_must_still_give_its_key(tmp_path, cell, field, value):
    """Edited and resealed by hand, meta.json passes its seal; its scene,
    method, dt and params must then still hash to its key, or the run is
    recomputed with a note (the caller asks for the original key, so the
    edited fields would otherwise be served as this run's)."""
    from dgem.runfolder import seal

    first = run.run(cell, "verlet", tmp_path, progress=False)
    meta = json.loads((tmp_path / "meta.json").read_text())
    if field == "scene.particles.vy":
        row = meta["scene"]["particles"]["wall"].index(next(w for w in meta["scene"]["particles"]["wall"] if w))
        meta["scene"]["particles"]["vy"][row] = value
    elif field.startswith("scene."):
        meta["scene"]["material"]["kn"] = value
    else:
        meta[field] = value
    meta["seal"] = seal(meta)
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    assert RunFolder(tmp_path).check(meta["key"])[1] == ""  # the folder's own checks pass
    again = run.run(cell, "verlet", tmp_path, progress=False)
    assert not again.reused and again.discarded == "meta.json's scene, method, dt or params do not give its run " \
                                                   "key (edited)", again.discarded
    pd.testing.assert_frame_equal(again.series, first.series)
    assert run.run(cell, "verlet", tmp_path, progress=False).reused  # the recomputed folder is served


_FOLLOWING = [("steps", 7), ("steps_requested", 4000), ("steps_per_sample", 100), ("packing", 0.6),
              ("interior", 3), ("region_area", 1.0), ("scene_law", "lammps"), ("failure", {"step": 3, "reason": "x"})]
_ENGINE = pytest.mark.skipif(not available("lammps"), reason="LAMMPS not installed")


@pytest.mark.parametrize("method, field, value", [
    # the analysis reads steps as the run's duration: a resealed 7 was served, and the run's strain with it
    *[("verlet", f, v) for f, v in _FOLLOWING], ("verlet", "law", "lammps"),
    # an engine's law is its descriptor's, not the scene's: the rest is checked alike
    *[pytest.param("lammps", f, v, marks=_ENGINE) for f, v in _FOLLOWING],
])
def test_a_resealed_field_must_follow_from_the_key(tmp_path, cell, method, field, value):
    """The fields of meta.json the key does not hash, but which its scene,
    dt and series fix, must be the ones they give: resealed edits of them
    were served."""
    from dgem.runfolder import seal

    first = run_any(cell, method, tmp_path)
    meta = json.loads((tmp_path / "meta.json").read_text())
    meta[field] = value
    meta["seal"] = seal(meta)
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    again = run_any(cell, method, tmp_path)
    assert not again.reused and again.discarded == f"meta.json's {field} does not follow from its scene, dt and " \
                                                   "series (edited)", again.discarded
    pd.testing.assert_frame_equal(again.series, first.series)
    assert run_any(cell, method, tmp_path).reused


def test_a_manifest_must_list_every_file_of_the_run(tmp_path, cell):
    """Resealed by hand (the seal is a checksum, not a signature), a manifest
    that leaves out a file of the run is still refused."""
    from dgem.runfolder import seal

    run.run(cell, "verlet", tmp_path, progress=False)
    meta = json.loads((tmp_path / "meta.json").read_text())
    del meta["files"]["final_state.csv"]
    meta["seal"] = seal(meta)
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    assert RunFolder(tmp_path).check(meta["key"]) == (None, "final_state.csv is not in the manifest")
    (tmp_path / "final_state.csv").unlink()  # gone as well: a finished run always has both states
    assert RunFolder(tmp_path).check(meta["key"]) == (None, "final_state.csv is not in the manifest")


def test_one_writer_per_folder_in_one_process(tmp_path):
    from dgem.runfolder import FolderBusy

    first = RunFolder(tmp_path).lock()
    with pytest.raises(FolderBusy, match=rf"another run is writing this folder \(pid {__import__('os').getpid()}\)"):
        RunFolder(tmp_path).lock()
    first.unlock()
    RunFolder(tmp_path).lock().unlock()  # free again


def test_one_writer_per_folder_two_real_processes(tmp_path):
    """A second `dgem run` into a folder that a running one writes is refused
    in one line naming the first one's pid, before it touches a file; once
    the first is killed (-9: no clean-up), the folder is taken over."""
    import signal
    import subprocess
    import sys

    from dgem import scene as scene_mod

    long, short = tmp_path / "long.toml", tmp_path / "short.toml"
    scene_mod.save(builders.paper_cell("paper-A", 0.5, 10.0, strain=400.0, seed=1), long)
    scene_mod.save(builders.paper_cell("paper-A", 0.5, 10.0, strain=0.2, seed=1), short)
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "harness", "run"]
    first = subprocess.Popen([*cmd, str(long), "--method", "verlet", "--out", str(out), "-q"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and first.poll() is None:
            if (out / "initial_state.csv").exists() and (out / ".lock").read_text().strip() == str(first.pid):
                break
            time.sleep(0.05)
        assert first.poll() is None, "the first run ended before the test could race it"
        before = sorted(p.name for p in out.iterdir())
        second = subprocess.run([*cmd, str(short), "--method", "verlet", "--out", str(out), "-q"],
                                capture_output=True, text=True)
        assert second.returncode == 2 and second.stderr == (
            f"error: {out}: another run is writing this folder (pid {first.pid}); wait for it, or give another --out\n")
        assert sorted(p.name for p in out.iterdir()) == before
    finally:
        first.send_signal(signal.SIGKILL)
        first.wait()
    third = subprocess.run([*cmd, str(short), "--method", "verlet", "--out", str(out), "-q"],
                           capture_output=True, text=True)
    assert third.returncode == 0, third.stderr
    assert RunFolder(out).finished(RunFolder(out).meta()["key"]) is not None


def test_a_folder_no_run_wrote_is_refused_and_left_as_it_was(tmp_path, cell):
    """A run clears its folder (the schema's files, engine/, derived/): given
    a folder of someone else's files, it used to delete their engine/ and
    derived/ folders and write beside the rest (--out / wrote into /)."""
    own = tmp_path / "mine"
    (own / "engine").mkdir(parents=True)
    (own / "engine" / "notes.txt").write_text("mine")
    (own / "derived").mkdir()
    (own / "derived" / "mine.json").write_text("{}")
    with pytest.raises(run.RunError, match=r"out = .*mine: holds derived, engine, which no run wrote; give a new "
                                           r"or empty folder"):
        run.run(cell, "verlet", own, progress=False)
    assert sorted(p.relative_to(own).as_posix() for p in own.rglob("*")) == [
        "derived", "derived/mine.json", "engine", "engine/notes.txt"]
    # an empty folder, or one a run wrote (stray files beside its own), is a run folder
    (tmp_path / "empty").mkdir()
    assert run.run(cell, "verlet", tmp_path / "empty", progress=False).status == "completed"
    (tmp_path / "empty" / "stray.txt").write_text("x")
    assert run.run(cell, "verlet", tmp_path / "empty", progress=False).reused


def test_a_symlinked_engine_folder_is_unlinked_not_followed(tmp_path, cell):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "keep.txt").write_text("keep")
    first = run.run(cell, "verlet", tmp_path / "o", progress=False)
    (tmp_path / "o" / "engine").symlink_to(elsewhere)
    again = run.run(cell, "verlet", tmp_path / "o", progress=False)
    assert not again.reused and "engine" in again.discarded, again.discarded
    pd.testing.assert_frame_equal(again.series, first.series)
    assert (elsewhere / "keep.txt").read_text() == "keep" and not (tmp_path / "o" / "engine").exists()


@pytest.mark.parametrize("kind", ["fifo", "link to /dev/zero"])
def test_a_meta_json_that_is_not_a_file_is_not_read(tmp_path, cell, kind):
    """A FIFO blocked the check for ever; a link to /dev/zero read until
    memory ran out."""
    import os

    first = run.run(cell, "verlet", tmp_path, progress=False)
    meta = tmp_path / "meta.json"
    meta.unlink()
    if kind == "fifo":
        os.mkfifo(meta)
    else:
        meta.symlink_to("/dev/zero")
    again = run.run(cell, "verlet", tmp_path, progress=False)
    assert again.discarded == "meta.json is not a regular file" and not again.reused
    pd.testing.assert_frame_equal(again.series, first.series)
    assert meta.is_file() and not meta.is_symlink()
