"""Run outputs, instability handling, checkpoint/resume and the run cache."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest

from dgem import builders, config, run
from dgem import run as run_mod
from dgem.observables import SERIES_COLUMNS
from dgem.runfolder import RunFolder, array_digest

REQUIRED = ("t", "strain", "tau", "sigma_yy", "tau_R", "tau_R_total", "ke_trans", "ke_rot", "work", "elastic",
            "diss_viscous", "diss_friction", "energy_residual", "iterations_mean", "iterations_max")


@pytest.fixture(scope="module")
def cell():
    return builders.paper_cell("paper-A", 0.5, 10.0, strain=0.5, seed=2)


@pytest.mark.parametrize("method", ["verlet", "dgem-picard"])
def test_outputs(tmp_path, cell, method):
    res = run.run(cell, method, tmp_path, progress=False)
    s = RunFolder(tmp_path).series()
    assert res.status == "completed" and not res.reused
    pd.testing.assert_frame_equal(res.series, s)  # what the run returns is what its folder holds
    assert set(REQUIRED) <= set(s.columns) and list(s.columns) == list(SERIES_COLUMNS)
    assert len(s) == round(cell.duration / cell.sample_interval) == 10
    np.testing.assert_allclose(s["strain"], 10.0 * s["t"])
    for which in ("initial", "final"):
        state = RunFolder(tmp_path).state(which)
        assert list(state.columns)[:9] == ["id", "x", "y", "vx", "vy", "omega", "d", "m", "boundary"]
        assert len(state) == cell.particles.n and state["boundary"].sum() == cell.n_boundary
        assert ((state["x"] >= 0) & (state["x"] < cell.domain.length)).all()
    meta = RunFolder(tmp_path).meta()
    for k in ("scene", "method", "dt", "params", "versions", "steps", "particles", "wall_s", "setup_s"):
        assert k in meta
    assert meta["particles"] == 52 and meta["steps"] == 5000 and meta["status"] == "completed"
    assert meta["wall_s"] > 0 and meta["setup_s"] >= 0
    if method == "verlet":
        assert (s["iterations_mean"] == 1).all() and meta["params"] == {}
    else:
        assert (s["iterations_mean"] > 1).all() and meta["params"] == {"tol": config.DGEM_TOL, "max_iter": config.DGEM_MAX_ITER}
        assert meta["unconverged_steps"] == s["unconverged"].sum()
    assert not list(tmp_path.glob(".*.tmp")), "temporary files left behind"
    assert not (tmp_path / "checkpoint.npz").exists()
    assert (s["coordination"] >= 0).all() and (s["overlap_max"] < config.MAX_OVERLAP_FRACTION).all()


def test_unobserved_columns_are_blank(tmp_path, cell):
    scene = cell.replace(observables=("stress",))
    s = run.run(scene, "verlet", tmp_path, progress=False).series
    assert s["tau_R"].isna().all() and s["coordination"].isna().all()
    assert s["tau"].notna().all() and s["energy_residual"].notna().all()


@pytest.mark.parametrize("method", ["verlet", "dgem-picard"])
def test_unstable_run_stops_and_keeps_what_it_had(tmp_path, cell, method):
    from dgem.integrators import INTEGRATORS
    from dgem.stability import dt_limit

    dt = 4.0 * dt_limit(cell, INTEGRATORS[method].stability_factor)
    extra = {"max_iter": 20} if method == "dgem-picard" else {}
    with pytest.raises(run.RunFailed) as e:
        run.run(cell, method, tmp_path, dt=dt, allow_unstable_dt=True, progress=False, **extra)
    assert f"run unstable at step {e.value.step}" in str(e.value)
    meta = RunFolder(tmp_path).meta()
    assert meta["status"] == "unstable" and meta["failure"]["step"] == e.value.step
    good = RunFolder(tmp_path).state("last_good")
    assert np.isfinite(good[["x", "y", "vx", "vy", "omega"]].to_numpy()).all()
    s = RunFolder(tmp_path).series()
    assert (s["step"] < e.value.step).all()
    assert not (tmp_path / "final_state.csv").exists()


def test_interrupted_run_resumes_to_the_same_result(tmp_path, cell, monkeypatch):
    ref = run.run(cell, "dgem-picard", tmp_path / "ref", progress=False).series
    monkeypatch.setattr(config, "CHECKPOINT_EVERY_S", -1.0)  # checkpoint every sample
    calls = {"n": 0}
    real = run_mod.series_row

    def interrupt_after_5(*a, **k):
        calls["n"] += 1
        if calls["n"] == 6:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(run_mod, "series_row", interrupt_after_5)
    with pytest.raises(KeyboardInterrupt):
        run.run(cell, "dgem-picard", tmp_path / "b", progress=False)
    assert (tmp_path / "b" / "checkpoint.npz").exists()
    monkeypatch.setattr(run_mod, "series_row", real)
    res = run.run(cell, "dgem-picard", tmp_path / "b", progress=False)
    assert res.meta["resumed"] and res.discarded == ""  # a resume discards nothing, and says nothing
    # the resumed run is the uninterrupted one, bit for bit
    pd.testing.assert_frame_equal(res.series, ref)


def test_an_edited_checkpoint_is_not_resumed_from(tmp_path, cell, monkeypatch):
    """A checkpoint carries the digest of its arrays: one disc's velocity
    changed in it used to be resumed from without a word, and the changed
    run served from then on."""
    ref = run.run(cell, "verlet", tmp_path / "ref", progress=False).series
    path = _interrupted_checkpoint(cell, tmp_path / "b", monkeypatch)
    with np.load(path) as z:
        arrays = {k: np.array(z[k]) for k in z.files}
    arrays["st_vx"][25] += 0.5
    np.savez(path, **arrays)
    res = run.run(cell, "verlet", tmp_path / "b", progress=False)
    assert not res.meta["resumed"]
    assert res.discarded == "checkpoint.npz was changed since it was written (its digest does not match): the run " \
                            "starts again from step 0", res.discarded
    pd.testing.assert_frame_equal(res.series, ref)


@pytest.mark.parametrize("field, value, message", [
    ("eta", 1e-100, r"eta = 1e-100: must be in \[1e-16, 1\)"),
    ("density", 5e-324, r"material.density = 4.94066e-324 kg/m\^3: gives disc masses 0-0 kg"),
    ("cn", 1e300, r"the step's arithmetic failed \(ZeroDivisionError"),
])
def test_values_out_of_floating_point_range_are_one_line_errors(tmp_path, cell, field, value, message):
    """Each of these was a ZeroDivisionError traceback from the compiled step."""
    scene, params = cell, {}
    if field == "eta":
        params = {"eta": value}
    else:
        scene = cell.replace(material={field: value})
    with pytest.raises(run.RunError, match=message):
        run.run(scene, "dgem", tmp_path, progress=False, **params)
    assert not (tmp_path / "meta.json").exists()


@pytest.mark.parametrize("damage", [b"not a checkpoint", b"", b"PK\x03\x04 truncated zip"])
def test_damaged_checkpoint_is_not_used(tmp_path, cell, damage):
    (tmp_path / "checkpoint.npz").write_bytes(damage)
    res = run.run(cell, "verlet", tmp_path, progress=False)
    assert not res.meta["resumed"] and res.status == "completed"
    assert res.discarded.endswith("checkpoint.npz is unreadable: the run starts again from step 0"), res.discarded


def _interrupted_checkpoint(cell, out, monkeypatch):
    """The checkpoint of a Verlet run of ``cell`` interrupted after five samples."""
    monkeypatch.setattr(config, "CHECKPOINT_EVERY_S", -1.0)
    real = run_mod.series_row
    calls = {"n": 0}

    def interrupt_after_5(*a, **k):
        calls["n"] += 1
        if calls["n"] == 6:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(run_mod, "series_row", interrupt_after_5)
    with pytest.raises(KeyboardInterrupt):
        run.run(cell, "verlet", out, progress=False)
    monkeypatch.setattr(run_mod, "series_row", real)
    return out / RunFolder.CHECKPOINT


@pytest.mark.parametrize("dropped", ["led", "rows", "nb_hist"])
def test_a_checkpoint_missing_an_array_is_said_and_restores_nothing(tmp_path, cell, monkeypatch, dropped):
    """A readable checkpoint that lacks one array is refused with a note, and
    the run starts from step 0 exactly as a fresh one: the restore used to
    take the discs' state before it found the gap, and then step from it."""
    ref = run.run(cell, "verlet", tmp_path / "ref", progress=False).series
    path = _interrupted_checkpoint(cell, tmp_path / "b", monkeypatch)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files if k not in (dropped, RunFolder.DIGEST)}
    # sealed as written: the digest alone would refuse it before the restore is tried
    np.savez(path, **arrays, **{RunFolder.DIGEST: np.array([array_digest(arrays)])})
    res = run.run(cell, "verlet", tmp_path / "b", progress=False)
    assert not res.meta["resumed"]
    assert res.discarded.endswith("checkpoint.npz is damaged (KeyError): the run starts again from step 0")
    pd.testing.assert_frame_equal(res.series, ref)


def test_output_files_follow_the_umask(tmp_path, cell):
    """Atomic writes go through a private temporary file; the result must still
    get the mode an ordinary write would (shared caches, published reports)."""
    import os

    old = os.umask(0o022)
    try:
        run.run(cell, "verlet", tmp_path, progress=False)
    finally:
        os.umask(old)
    for name in ("series.csv", "meta.json", "final_state.csv"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o644, name


def test_a_truncated_series_is_not_served_from_the_cache(tmp_path, cell):
    first = run.run(cell, "verlet", tmp_path, progress=False)
    text = (tmp_path / "series.csv").read_text().splitlines()
    (tmp_path / "series.csv").write_text("\n".join(text[:-2]) + "\n")  # two samples lost
    again = run.run(cell, "verlet", tmp_path, progress=False)
    assert not again.reused and len(again.series) == len(first.series)


def test_finished_run_is_not_recomputed(tmp_path, cell):
    first = run.run(cell, "verlet", tmp_path, progress=False)
    stamp = (tmp_path / "series.csv").stat().st_mtime_ns
    again = run.run(cell, "verlet", tmp_path, progress=False)
    assert (tmp_path / "series.csv").stat().st_mtime_ns == stamp
    pd.testing.assert_frame_equal(again.series, first.series)
    # a different dt is a different run
    other = run.run(cell, "verlet", tmp_path, dt=5e-6, progress=False)
    assert other.meta["dt"] == 5e-6 and (tmp_path / "series.csv").stat().st_mtime_ns != stamp


@pytest.mark.parametrize("method", ["verlet", "dgem"])
@pytest.mark.parametrize("where, speed", [("vy", 1e4), ("vy", 4e3), ("vx", 1e4)])
def test_a_disc_that_leaves_the_cell_fails_the_run(tmp_path, method, where, speed):
    """Issue 29's reproduction: one interior disc given 1e4 m/s used to fly
    to y = 200 m in a run served as completed.  4e3 m/s up, from the disc
    nearest the upper row, leaves the band within a step without moving half
    the period in one (the band test, at the pair-list rebuild it forces)."""
    scene = builders.paper_cell("paper-A", 0.5, 10.0, strain=0.2, seed=3)
    p = scene.particles.arrays()
    inner = np.flatnonzero(p["wall"] == 0)
    k = inner[np.argmax(p["y"][inner])]
    v = np.array(p[where], float)
    v[k] = speed
    with pytest.raises(run.RunFailed) as e:
        run.run(scene.replace(particles={where: v}), method, tmp_path, progress=False)
    assert "left the cell" in str(e.value) and e.value.step <= 2
    assert RunFolder(tmp_path).meta()["status"] == "unstable"


@pytest.mark.parametrize("signum", ["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("method", ["verlet", "dgem-picard"])
def test_a_signal_mid_sample_checkpoints_and_the_rerun_is_bit_identical(tmp_path, cell, monkeypatch, method, signum):
    """SIGINT / SIGTERM arrive while the loop steps: the run stops at a
    consistent step (here in the middle of a sample), writes a checkpoint
    there whatever the checkpoint interval, and the rerun resumes to the
    uninterrupted result, bit for bit."""
    import os
    import signal as sig

    handlers = (sig.getsignal(sig.SIGINT), sig.getsignal(sig.SIGTERM))  # whatever the test runner set
    ref = run.run(cell, method, tmp_path / "ref", progress=False).series
    monkeypatch.setattr(config, "ADVANCE_PARTICLE_STEPS", 52 * 7)  # 7 steps per compiled call: mid-sample stops
    calls = {"n": 0}
    real = run_mod._Runner.advance

    def advance_then_signal(self, nsteps):
        calls["n"] += 1
        if calls["n"] == 40:
            os.kill(os.getpid(), getattr(sig, signum))
        return real(self, nsteps)

    monkeypatch.setattr(run_mod._Runner, "advance", advance_then_signal)
    with pytest.raises(run.RunInterrupted) as e:
        run.run(cell, method, tmp_path / "b", progress=False)
    assert e.value.step % 500 != 0, "the stop should fall inside a sample"
    assert f"at step {e.value.step} of 5000" in str(e.value) and (tmp_path / "b" / "checkpoint.npz").exists()
    assert not (tmp_path / "b" / "meta.json").exists()
    monkeypatch.setattr(run_mod._Runner, "advance", real)
    res = run.run(cell, method, tmp_path / "b", progress=False)
    assert res.meta["resumed"]
    pd.testing.assert_frame_equal(res.series, ref)
    assert (sig.getsignal(sig.SIGINT), sig.getsignal(sig.SIGTERM)) == handlers  # handlers restored


def test_the_cli_reports_an_interrupt_and_resumes(tmp_path, cell):
    """A real SIGTERM to ``dgem run``: exit 130 with one line, checkpoint kept, the rerun resumes."""
    import signal as sig
    import subprocess
    import sys
    import time

    from dgem import scene as scene_mod

    long = cell.replace(run={"strain": 200.0})  # a few seconds of stepping
    scene_mod.save(long, tmp_path / "a.toml")
    cmd = [sys.executable, "-m", "harness", "run", str(tmp_path / "a.toml"), "--method", "verlet", "--out",
           str(tmp_path / "o"), "-q"]
    p = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not (tmp_path / "o" / "initial_state.csv").exists() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)
    p.send_signal(sig.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "interrupted (SIGTERM) at step" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert (tmp_path / "o" / "checkpoint.npz").exists()
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert RunFolder(tmp_path / "o").meta()["resumed"]


STATE_FIELDS = ("x", "y", "vx", "vy", "w", "ax", "ay", "aw", "fx", "fy", "tq", "img")


def _same_bits(runners):
    """Whether every runner holds the first one's state (in the scene's
    order), sample accumulators, ledger and last reductions, bit for bit."""
    a = runners[0].scene_state()
    for R in runners[1:]:
        b = R.scene_state()
        for f in STATE_FIELDS:
            if not np.array_equal(getattr(a, f), getattr(b, f)):
                return False
        for name in ("accumulator", "ledger", "sums"):
            if not np.array_equal(getattr(runners[0], name), getattr(R, name)):
                return False
    return True


@pytest.mark.parametrize("method", ["verlet", "dgem-picard", "dgem", "dgem-hht"])
def test_no_result_depends_on_which_slot_holds_which_disc(method):
    """Every sum whose result depends on its order follows the discs' ranks
    (State.rank, the memory order of the initial positions), not their
    slots: a run in memory order, one in the scene's own listing, and one
    moved twice into random slots mid-run (_Runner.renumber) hold the same
    bits, step for step: positions, velocities, spins, accelerations,
    forces, the sample accumulators, the ledger and the pair loop's sums.
    The cell has discs with three or more contacts (whose force sums a
    slot order would reorder), rebuilds between the moves, and, under
    Newton, Krylov dot products over all discs."""
    from dgem.integrators import INTEGRATORS
    from dgem.neighbours import pairs_within

    scene = builders.paper_cell("paper-A", 0.7, 10.0, strain=0.03, seed=3, sample_strain=0.01)
    rc = run_mod.resolve(scene, INTEGRATORS[method])
    n = scene.particles.n
    memory = run_mod._Runner(scene, rc)
    listed = run_mod._Runner(scene, rc, order=np.arange(n))
    moved = run_mod._Runner(scene, rc)
    runners = (memory, listed, moved)
    assert not np.array_equal(memory.order, listed.order), "memory order is the listing's: nothing tested"
    for R in runners:
        R.skin *= 0.05  # frequent rebuilds: the build and the history transfer in every order
        R.init()
    assert memory.pairs.ordered[0] == 1 and listed.pairs.ordered[0] == 0
    assert _same_bits(runners)
    rng = np.random.default_rng(11)
    steps = 300 if method == "verlet" else 90
    most = 0  # the most contacts a disc had
    builds = []  # rebuilds at each renumbering
    for step in range(1, steps + 1):
        if step in (steps // 3, 2 * steps // 3):
            moved.renumber(rng.permutation(n))
            assert moved.pairs.ordered[0] == 0
            builds.append(int(moved.pairs.nbuild[0]))
        for R in runners:
            assert R.advance(1)[0] == 0
            R.step += 1
        assert _same_bits(runners), f"step {step}: the runs differ"
        a = memory.scene_state()
        pi, pj, _ = pairs_within(a.x, a.y, a.r, a.kind, scene.domain.length, 0.0)
        most = max(most, np.bincount(np.concatenate([pi, pj]), minlength=n).max())
    assert most >= 3, "no disc had three contacts: the force sums' order is not exercised"
    builds.append(int(moved.pairs.nbuild[0]))
    assert np.all(np.diff(builds) > 0), f"no rebuild after a renumbering: {builds}"
    assert memory.accumulator["contacts"] > 0
    assert not np.array_equal(memory.state.x, listed.state.x), "the slots hold the same discs: nothing tested"


@pytest.mark.skipif(run_mod.max_threads() < 2, reason="one core: nothing to compare")
@pytest.mark.parametrize("method, steps", [("verlet", 40), ("dgem", 4)])
def test_a_cell_of_several_chunks_holds_its_bits_in_any_slots_and_threads(method, steps):
    """Above 2 x BUILD_CHUNK_DISCS discs the build and the pair loop split
    the discs into chunks of ranks: a run in memory order on one thread,
    the same in random slots on two, and in the scene's listing on one
    hold the same bits (the pair loop's chunks then gather their discs
    from all over memory, and still add in the order of ranks)."""
    import numba

    from dgem.integrators import INTEGRATORS

    scene = builders.scaled_cell(5000, 0.6, 10.0, strain=1.0, seed=2)
    rc = run_mod.resolve(scene, INTEGRATORS[method])
    n = scene.particles.n
    assert n >= 2 * config.BUILD_CHUNK_DISCS, "one chunk: the chunks are not exercised"
    rng = np.random.default_rng(4)
    runs = [(run_mod._Runner(scene, rc), 1), (run_mod._Runner(scene, rc, order=rng.permutation(n)), 2),
            (run_mod._Runner(scene, rc, order=np.arange(n)), 1)]
    try:
        for R, threads in runs:
            run_mod.set_threads(threads)
            R.init()
            assert R.advance(steps)[0] == 0
    finally:
        run_mod.set_threads(numba.config.NUMBA_NUM_THREADS)
    assert _same_bits([R for R, _ in runs])
    assert runs[0][0].accumulator["contacts"] > 1000


@pytest.mark.parametrize("law", ["lammps", "liggghts", "kishino"])
@pytest.mark.parametrize("method", ["verlet", "dgem-picard", "dgem", "dgem-hht"])
def test_the_frictionless_kernel_holds_the_general_kernels_bits(law, method):
    """A frictionless cell (friction_deg = 0, ct = 0) runs the specialised
    kernel (contact.SPECIALISATIONS): positions, velocities, spins, the
    sample accumulators and the energy ledger hold the general kernel's
    bits step for step, with every integrator and law."""
    from dgem import contact
    from dgem.integrators import INTEGRATORS

    scene = builders.paper_cell("paper-A", 0.7, 10.0, strain=0.03, seed=3, sample_strain=0.01, law=law)
    scene = scene.replace(material=dataclasses.replace(scene.material, friction_deg=0.0, ct=0.0))
    rc = run_mod.resolve(scene, INTEGRATORS[method])
    general = run_mod._Runner(scene, rc, specialise=False)
    special = run_mod._Runner(scene, rc)
    assert (general.force_kernel, special.force_kernel) == ("general", "frictionless")
    assert special.law[0] == contact.NORMAL
    steps = 200 if method == "verlet" else 60
    for R in (general, special):
        R.init()
        assert R.advance(steps)[0] == 0
    a, b = general.scene_state(), special.scene_state()
    for f in ("x", "y", "vx", "vy", "w", "fx", "fy"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
    assert np.array_equal(general.accumulator, special.accumulator) and np.array_equal(general.ledger, special.ledger)
    assert general.accumulator["contacts"] > 0 and general.ledger["diss_viscous"] > 0  # contacts made, the dashpot worked


def test_memory_order_keeps_contact_partners_close():
    """Memory order: strips bottom to top, x within a strip; the partners
    of every neighbour-list pair lie within three strips' worth of slots,
    where the builder's own listing puts them a third of N apart."""
    from dgem.neighbours import memory_order, pairs_within

    scene = builders.scaled_cell(2000, 0.6, 10.0, strain=1.0, seed=1)
    p = scene.particles.arrays()
    r, L = 0.5 * p["d"], scene.domain.length
    order = memory_order(p["x"], p["y"], r, L)
    assert sorted(order) == list(range(scene.particles.n))
    strip = np.floor((p["y"][order] - p["y"].min()) / (2 * r.max())).astype(int)
    assert np.all(np.diff(strip) >= 0)
    same = np.diff(strip) == 0
    assert np.all(np.diff(np.mod(p["x"][order], L))[same] >= 0)
    slot = np.argsort(order)
    i, j, _ = pairs_within(p["x"], p["y"], r, p["wall"], L, config.SKIN_FRACTION * p["d"].min())
    per_strip = np.bincount(strip).max()
    gap = np.abs(slot[i] - slot[j])
    assert gap.max() <= 3 * per_strip
    assert np.median(gap) < 0.05 * scene.particles.n
    assert np.median(np.abs(i - j)) > 0.2 * scene.particles.n


@pytest.mark.skipif(run_mod.max_threads() < 2, reason="one core: nothing to compare")
def test_a_run_holds_the_same_bits_on_one_and_two_threads(tmp_path):
    """The parallel kernels (the chunked neighbour build and pair loop) give
    the same run on any thread count: series, final state and meta's
    rebuild count."""
    import numba

    scene = builders.scaled_cell(5000, 0.6, 10.0, strain=1.0, seed=2)
    scene = scene.replace(run={"strain": 0.0, "duration": 60 * config.DT, "sample_strain": 0.0,
                         "sample_interval": 20 * config.DT})
    folders = []
    try:
        for threads in (1, 2):
            run_mod.set_threads(threads)
            res = run.run(scene, "verlet", tmp_path / f"t{threads}", progress=False)
            assert res.meta["threads"] == threads
            folders.append(RunFolder(res.out))
    finally:
        run_mod.set_threads(numba.config.NUMBA_NUM_THREADS)
    a, b = (f.series() for f in folders)
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    assert folders[0].state("final").equals(folders[1].state("final"))
    assert folders[0].meta()["neighbour_rebuilds"] == folders[1].meta()["neighbour_rebuilds"] > 1


def test_the_thread_count_is_checked():
    import numba

    for bad in (0, numba.config.NUMBA_NUM_THREADS + 1, 1.5, True):
        with pytest.raises(ValueError, match="threads = .*: must be an integer from 1 to"):
            run_mod.set_threads(bad)


def test_an_adaptive_run_stops_on_tau_and_is_the_whole_runs_prefix(tmp_path):
    """run.until_ci: the run stops at the first sample, once the steady
    window (the capped run's: rows from half the cap) holds the minimum
    samples, at which tau's relative CI meets the target; what it wrote is
    the whole run's first rows, bit for bit, and the analysis takes the
    capped run's steady window and leaves the unfinished strain windows
    out.  A target it never meets runs the whole length."""
    from comparisons import analysis
    from dgem.stats import precise_enough

    whole_scene = builders.paper_cell("paper-A", 0.7, 10.0, strain=6.0, seed=2).replace(
        observables=(*config.DEFAULT_OBSERVABLES, "trajectory"), run={"trajectory_every": 5})
    whole = run.run(whole_scene, "verlet", tmp_path / "whole", progress=False)
    tau = whole.series["tau"].to_numpy()  # 120 samples: the steady window from row 60
    first = 60 + config.UNTIL_CI_MIN_SAMPLES
    # a target some checked sample before the last meets (the rule replayed on the whole run's rows)
    steady_checks = [k for k in range(first, len(tau)) if precise_enough(tau[:k], 60, math.inf)[0]]
    target = 1.0001 * min(precise_enough(tau[:k], 60, math.inf)[1] for k in steady_checks)
    k_stop = next(k for k in range(first, len(tau)) if precise_enough(tau[:k], 60, target)[0])
    stopped = run.run(whole_scene.replace(run={"until_ci": target}), "verlet", tmp_path / "stopped", progress=False)
    assert stopped.status == "completed" and len(stopped.series) == k_stop < len(tau)
    info = stopped.meta["until_ci"]
    assert info["stopped"] and info["steps_cap"] == whole.meta["steps"] and info["reached"] <= target
    pd.testing.assert_frame_equal(stopped.series, whole.series.iloc[:k_stop])
    assert stopped.meta["steady_from"] * k_stop == pytest.approx(60)
    summary = analysis.run_summary(tmp_path / "stopped")
    assert summary["tau"] == np.mean(tau[60:k_stop]) and summary["steps_cap"] == whole.meta["steps"]
    assert summary["a_w0"] == analysis.run_summary(tmp_path / "whole")["a_w0"]
    assert math.isnan(summary["a_w3"]) and math.isnan(summary["K_w3"])
    never = run.run(whole_scene.replace(run={"until_ci": 1e-9}), "verlet", tmp_path / "never", progress=False)
    assert not never.meta["until_ci"]["stopped"]
    pd.testing.assert_frame_equal(never.series, whole.series)
