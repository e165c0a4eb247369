"""LAMMPS and LIGGGHTS baselines against the analytic solution, against native
Verlet step by step and statistically, plus their decks and their errors.

Step-by-step tolerances, and why: the ``lammps`` and ``liggghts`` laws follow
the engines' own arithmetic, so native Verlet holds the same bits as the
engine at every step while no disc has more than two contacts (a sum of two
forces does not depend on their order).  A disc with three or more contacts
sums them in neighbour-list order, which native cannot reproduce in general;
from then on the trajectories differ by round-off that the sheared flow
amplifies.  LIGGGHTS runs ``newton off``: a pair across the periodic
boundary is computed twice, once by each disc against the other's image
(``x_j + L`` rounds differently from ``x_i - L``), where native computes it
once, so there a disc touching across the boundary can differ first too.  Measured over 400 steps of a 36-disc cell: positions within
4e-13 of a diameter, velocities within 6e-12 m/s, spins within 6e-10 rad/s;
the bounds below keep a factor 10-20 over those.
"""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

from baselines import engine
from baselines.common import CannotExpress, EngineError, EngineUnavailable
from baselines.lammps import deck as lammps_deck
from baselines.liggghts import deck as liggghts_deck
from comparisons import two_body
from dgem.stats import block_mean, steady
from dgem import builders, run
from dgem.neighbours import pairs_within
from dgem.runfolder import RunFolder
from dgem.scene import Material, Particles, Scene, validate

GOLDEN = Path(__file__).parent / "golden"
ENGINES = ("lammps", "liggghts")
DECKS = {"lammps": lammps_deck, "liggghts": liggghts_deck}
#: the engine computes a pair across the periodic boundary from both sides (newton off)
TWO_SIDED_IMAGES = {"lammps": False, "liggghts": True}


def needs(name):
    return pytest.mark.skipif(not engine.available(name), reason=f"{name} is not installed on this machine")


def _tiny_cell(law="lammps") -> Scene:
    """A hand-written cell (4 row discs per row, 3 interior discs) whose deck
    text does not depend on the packing builder."""
    from dgem.scene import Boundary, Domain, Run

    h, db = 0.05, 0.01
    xs = [0.005, 0.015, 0.025, 0.035]
    x = xs + xs + [0.01, 0.022, 0.031]
    y = [-h / 2] * 4 + [h / 2] * 4 + [-0.006, 0.004, 0.012]
    d = [db] * 8 + [0.01, 0.014, 0.006]
    wall = [-1] * 4 + [1] * 4 + [0, 0, 0]
    vx = [-0.25] * 4 + [0.25] * 4 + [-0.06, 0.04, 0.12]
    scene = Scene(name="tiny cell", law=law, domain=Domain(length=0.04), boundary=Boundary(rate=10.0, height=h),
               run=Run(strain=0.01, sample_strain=0.001),
               particles=Particles.from_arrays(x=x, y=y, d=d, vx=vx, vy=[0.0] * 11, omega=[0.0] * 8 + [1.0, -2.0, 3.0],
                                               wall=wall))
    validate(scene)
    return scene


@pytest.mark.parametrize("name", ENGINES)
@pytest.mark.parametrize("scene_name", ["tiny-cell", "two-discs"])
def test_golden_decks(name, scene_name):
    """The generated decks are exactly the reviewed ones (set DGEM_UPDATE_GOLDEN=1
    to rewrite them after an intended change, then review the diff)."""
    scene = _tiny_cell(name) if scene_name == "tiny-cell" else builders.two_discs(0.006, 0.01, 1.0, 30.0, spin1=5.0)
    d = DECKS[name]
    texts = {"data": d.data_file(scene), "in": d.input_script(scene, dt=1e-5, steps=1000, every=100, skin=0.0012,
                                                              dump_every=100 if scene_name == "two-discs" else 0)}
    for kind, text in texts.items():
        path = GOLDEN / f"{name}-{scene_name}.{kind}"
        if os.environ.get("DGEM_UPDATE_GOLDEN"):
            path.parent.mkdir(exist_ok=True)
            path.write_text(text)
        assert path.exists(), f"missing golden file {path}"
        assert text == path.read_text(), f"{path.name} changed; review and set DGEM_UPDATE_GOLDEN=1"


@needs("lammps")
@needs("liggghts")
@pytest.mark.parametrize("name", ENGINES)
def test_engine_two_disc_restitution(tmp_path, name):
    """Each engine reproduces the analytic restitution and contact time at small
    dt, and holds exactly the native Verlet result of its law (this is where
    mass, inertia and damping semantics are caught)."""
    dt = 1e-7
    scene = builders.two_discs(0.006, 0.006, 1.0, 0.0, dt=dt, law=name)
    scene = scene.replace(run={"duration": 1.6e-4})  # the engines run to the end; one contact time is 1.06e-4 s
    e = engine.run(scene, name, tmp_path / "e")
    assert e.status == "separated" and e.meta["law"] == name
    run.run(scene, "verlet", tmp_path / "n", progress=False)
    got, nat, want = two_body.measure(tmp_path / "e"), two_body.measure(tmp_path / "n"), two_body.analytic(scene)
    # max error of a single contact at this dt: the dashpot jump cn dt / m_eff ~ 1e-3
    assert got.restitution == pytest.approx(want.restitution, rel=2e-3)
    assert got.contact_time == pytest.approx(want.contact_time, rel=1e-3)
    assert got.restitution == nat.restitution and got.contact_time == nat.contact_time
    assert e.meta["engine_version"].startswith({"lammps": "LAMMPS (22 Jul 2025", "liggghts": "LIGGGHTS"}[name])
    assert e.meta["deck"]["input"] == (tmp_path / "e" / "engine" / ("in.lmp" if name == "lammps" else "in.lig")).read_text()


@needs("lammps")
@needs("liggghts")
@pytest.mark.parametrize("name", ENGINES)
@pytest.mark.parametrize("angle,spin", [(30.0, 50.0), (70.0, -200.0)])
def test_oblique_impact_is_bit_identical(tmp_path, name, angle, spin):
    """Sliding, rotation, lever arms and history rotation: every step equal."""
    scene = builders.two_discs(0.006, 0.010, 1.0, angle, spin1=spin, law=name, dt=2e-6).replace(run={"duration": 3e-4})
    run.run(scene, "verlet", tmp_path / "n", progress=False)
    engine.run(scene, name, tmp_path / "e")
    a, b = vars(RunFolder(tmp_path / "n").trajectory()), vars(RunFolder(tmp_path / "e").trajectory())
    assert len(a["t"]) == len(b["t"]) > 50
    for c in ("x", "y", "vx", "vy", "omega"):
        np.testing.assert_array_equal(a[c], b[c])


def _sheared_36(law: str, steps: int = 400, seed: int = 5) -> Scene:
    """36 discs (18 interior, 2 x 9 row discs), random velocities and spins so
    that contacts slide from the first steps."""
    scene = builders.paper_cell("paper-A", 0.65, 20.0, strain=1.0, seed=seed, law=law,
                             interior=((8, 0.010), (6, 0.014), (4, 0.006)))
    p = scene.particles.arrays()
    rng = np.random.default_rng(seed)
    inner = p["wall"] == 0
    p["vx"][inner] += rng.normal(0, 0.5, inner.sum())
    p["vy"][inner] = rng.normal(0, 0.5, inner.sum())
    p["omega"][inner] = rng.normal(0, 100, inner.sum())
    return scene.replace(particles=Particles.from_arrays(**p), run={"strain": 0.0, "duration": steps * 1e-5,
                                                                  "sample_strain": 0.0},
                      observables=("stress", "kinetic", "coordination", "trajectory"))


@needs("lammps")
@needs("liggghts")
@pytest.mark.parametrize("name", ENGINES)
def test_step_by_step_in_a_sheared_cell(tmp_path, name):
    scene = _sheared_36(name)
    nat = run.run(scene, "verlet", tmp_path / "n", progress=False)
    eng = engine.run(scene, name, tmp_path / "e")
    assert nat.series["diss_friction"].iloc[-1] > 0, "no sliding contacts: the test would not test friction"
    # the engine's sum m y vx (the volume average's moment, a thermo value) is native's to the trajectory's round-off
    g_nat, g_eng = nat.series["moment_xy"].to_numpy(), eng.series["moment_xy"].to_numpy()
    assert len(g_eng) == len(g_nat) > 10 and np.ptp(g_nat) > 0
    assert np.abs(g_eng - g_nat).max() <= 1e-9 * np.abs(g_nat).max()
    assert nat.series["coordination"].mean() > 0.3
    a, b = vars(RunFolder(tmp_path / "n").trajectory()), vars(RunFolder(tmp_path / "e").trajectory())
    cols = ("x", "y", "vx", "vy", "omega")
    p = scene.particles.arrays()
    # the first difference sits on a disc with three or more contacts
    first = next(k for k in range(len(a["t"])) if any(np.any(a[c][k] != b[c][k]) for c in cols))
    assert first > 5
    pi, pj, off = pairs_within(a["x"][first], a["y"][first], 0.5 * p["d"], p["wall"], scene.domain.length, 0.0)
    contacts = np.bincount(np.concatenate([pi, pj]), minlength=len(p["d"]))
    across = np.bincount(np.concatenate([pi, pj]), weights=np.tile(off != 0, 2), minlength=len(p["d"])) > 0
    differing = np.flatnonzero(np.any([a[c][first] != b[c][first] for c in ("vx", "vy", "omega")], axis=0))
    explained = (contacts[differing] >= 3) | (across[differing] & TWO_SIDED_IMAGES[name])
    assert np.all(explained), (first, differing, contacts[differing], across[differing])
    L = scene.domain.length
    dx = np.abs((a["x"] - b["x"] + L / 2) % L - L / 2)
    assert dx.max() <= 1e-11 * 0.006
    assert np.abs(a["y"] - b["y"]).max() <= 1e-11 * 0.006
    assert max(np.abs(a["vx"] - b["vx"]).max(), np.abs(a["vy"] - b["vy"]).max()) <= 1e-10
    assert np.abs(a["omega"] - b["omega"]).max() <= 1e-8


@needs("lammps")
@needs("liggghts")
@pytest.mark.parametrize("name", ENGINES)
def test_the_bare_deck_runs_the_same_physics_without_the_reductions(tmp_path, name):
    """make bench times the engines' bare decks: they must integrate the
    very same run (final state bit for bit) and differ from the production
    deck only by the sample block and guard."""
    scene = _sheared_36(name, steps=300).replace(observables=("stress",))
    full = engine.run(scene, name, tmp_path / "full")
    bare = engine.loop_time(scene, name, tmp_path / "bare")
    assert bare["steps"] == 300 and bare["wall_s"] > 0
    kept = RunFolder(tmp_path / "full").state("final")
    assert list(bare["final"].columns) == list(kept.columns)
    assert np.array_equal(bare["final"].to_numpy(), kept.to_numpy()), "the bare deck changed the trajectory"
    script = (tmp_path / "bare" / ("in.lmp" if name == "lammps" else "in.lig")).read_text()
    assert "compute         fL" not in script and "gpair" not in script and "ave/time" not in script
    assert full.meta["deck"]["input"].count("compute") > script.count("compute")


@needs("liggghts")
def test_stale_shear_history_is_what_makes_liggghts_agree(tmp_path):
    """Reproducing LIGGGHTS needs its stale history: the same law with the
    history reset at opening drifts away as soon as a stale contact resumes."""
    scene = _sheared_36("liggghts", steps=600)
    engine.run(scene, "liggghts", tmp_path / "e")
    b = vars(RunFolder(tmp_path / "e").trajectory())
    dev = {}
    for law in ("liggghts", "liggghts-fresh"):
        r = run.run(scene.replace(law=law), "verlet", tmp_path / law, progress=False)
        a = vars(RunFolder(tmp_path / law).trajectory())
        dev[law] = np.abs(a["vx"] - b["vx"]).max()
        if law == "liggghts":
            assert r.series["stale_resumes"].sum() > 0
    assert dev["liggghts"] <= 1e-10
    assert dev["liggghts-fresh"] > 1e-6


@needs("lammps")
def test_steady_tau_agrees_with_native_verlet(tmp_path):
    """Paper-A, packing 0.5, 10/s, strain 20 (the paper's Fig. 5 case): the steady
    mean tau of LAMMPS and of native Verlet with the lammps law agree within
    their combined 95% confidence interval (block means of the second half).
    The trajectories are chaotic, so this is a statistical comparison."""
    scene = builders.paper_cell("paper-A", 0.5, 10.0, strain=20.0, seed=1, law="lammps")
    e = engine.run(scene, "lammps", tmp_path / "e")
    n = run.run(scene, "verlet", tmp_path / "n", progress=False)
    for col in ("tau", "sigma_yy", "tau_R"):
        a, b = block_mean(steady(e.series[col])), block_mean(steady(n.series[col]))
        assert a.mean > 0 and b.mean > 0
        assert abs(a.mean - b.mean) <= np.hypot(a.ci, b.ci), (col, a, b)
    # in-engine work is the power of the same row forces the stress uses
    assert e.series["work"].iloc[-1] > 0 and np.isnan(e.series["energy_residual"]).all()


def test_engine_missing_is_reported(tmp_path, monkeypatch):
    from baselines.liggghts import runner

    monkeypatch.setattr(runner, "executable", lambda: None)
    with pytest.raises(EngineUnavailable, match=r"liggghts: not installed on this machine; install it with `apt-get"):
        engine.run(_tiny_cell(), "liggghts", tmp_path)
    assert not (tmp_path / "series.csv").exists()


def test_scene_an_engine_cannot_express(tmp_path):
    import dataclasses

    scene = _tiny_cell().replace(material=dataclasses.replace(Material(), cn=0.0))
    with pytest.raises(CannotExpress, match=r"lammps: material.ct = 0.35 with material.cn = 0"):
        engine.run(scene, "lammps", tmp_path)


@pytest.mark.parametrize("name", ENGINES)
def test_an_engine_refuses_an_adaptive_length_before_writing(tmp_path, name):
    """A deck runs its whole length: run.until_ci is refused, naming the
    field, before anything is written (installed or not)."""
    scene = _tiny_cell().replace(run={"until_ci": 0.02})
    with pytest.raises(CannotExpress, match=rf"{name}: run.until_ci = 0.02: an engine runs the whole length"):
        engine.run(scene, name, tmp_path / "out")
    with pytest.raises(CannotExpress, match="run.until_ci"):
        engine.loop_time(scene, name, tmp_path / "work")
    assert not (tmp_path / "out").exists() and not (tmp_path / "work").exists()


@needs("lammps")
def test_engine_failure_keeps_its_log(tmp_path, monkeypatch):
    """An engine's own error (here a deck command it does not know): the
    message names the engine and its ERROR line, the log stays in OUT/engine,
    and it is an engine failure (exit 4), not an instability."""
    real = lammps_deck.input_script
    monkeypatch.setattr(lammps_deck, "input_script", lambda *a, **k: real(*a, **k) + "no_such_command 1\n")
    with pytest.raises(EngineError) as e:
        engine.run(_tiny_cell(), "lammps", tmp_path)
    msg = str(e.value)
    assert msg.startswith("lammps: exited with status") and "ERROR" in msg and str(tmp_path / "engine") in msg
    assert not isinstance(e.value, run.RunFailed)
    assert (tmp_path / "engine" / "log.lammps").exists()


@needs("lammps")
def test_cli_runs_an_engine(tmp_path):
    import subprocess
    import sys

    f = tmp_path / "tiny.toml"
    f.write_text(_tiny_cell().to_toml())
    p = subprocess.run([sys.executable, "-m", "harness", "run", str(f), "--method", "lammps", "--out",
                        str(tmp_path / "o"), "-q"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    meta = RunFolder(tmp_path / "o").meta()
    assert meta["method"] == "lammps" and meta["engine"] == "lammps" and meta["wall_s"] > 0
    for name in ("series.csv", "initial_state.csv", "final_state.csv", "engine/log.lammps"):
        assert (tmp_path / "o" / name).exists()
    p = subprocess.run([sys.executable, "-m", "harness", "run", str(f), "--method", "lammps", "--tol", "1e-6",
                        "--out", str(tmp_path / "o2")], capture_output=True, text=True)
    assert p.returncode == 2 and "tol: not a parameter of lammps (its parameters: none)" in p.stderr


# ------------------------------------------------------------ deck injection

PAYLOADS = ("x\nshell touch owned #", "x & \nshell touch owned", "${owned}", 'x" # y', "x" * 5000, "a\x00b")


def _toml_with(field, payload):
    """The paper-A scene as TOML with ``payload`` in one text field."""
    import tomli_w

    d = builders.paper_cell("paper-A", 0.5, 10.0, strain=0.1).to_dict()
    if field == "name":
        d["scene"]["name"] = payload
    elif field == "law":
        d["scene"]["law"] = payload
    elif field == "observables":
        d["scene"]["observables"] = ["stress", payload]
    elif field == "build key":
        d["scene"]["build"][payload] = 1
    elif field == "build value":
        d["scene"]["build"]["builder"] = payload
    return tomli_w.dumps(d)


@pytest.mark.parametrize("payload", PAYLOADS, ids=["newline", "continuation", "variable", "quote", "long", "nul"])
@pytest.mark.parametrize("field", ["name", "law", "observables", "build key", "build value"])
def test_no_scene_text_reaches_a_deck_unchecked(field, payload):
    """Every text field of a scene, with a payload an input script or data file
    would act on: either the scene is refused (naming the field), or the
    payload appears in no deck or data file."""
    from dgem.scene import SceneError, loads

    try:
        scene = loads(_toml_with(field, payload))
    except SceneError as e:
        assert ("scene." + field.split()[0]) in str(e) and "Traceback" not in str(e)
        return
    for deck in DECKS.values():
        text = deck.input_script(scene, dt=1e-5, steps=10, every=5, skin=1e-4) + deck.data_file(scene)
        assert payload not in text


@pytest.mark.parametrize("name", ENGINES)
def test_a_deck_refuses_a_name_that_skipped_validation(name):
    import dataclasses

    scene = dataclasses.replace(builders.paper_cell("paper-A", 0.5, 10.0, strain=0.1), name="x\nshell touch owned")
    with pytest.raises(CannotExpress, match="scene.name"):
        DECKS[name].input_script(scene, dt=1e-5, steps=10, every=5, skin=1e-4)
    with pytest.raises(CannotExpress, match="scene.name"):
        DECKS[name].data_file(scene)


@needs("lammps")
def test_killing_dgem_kills_its_engine(tmp_path):
    """kill -9 of ``dgem run`` during an engine run: the engine process must
    not survive it (it would keep writing into the folder a rerun uses)."""
    import signal as sig
    import subprocess
    import sys
    import time

    from dgem import scene as scene_mod

    scene = builders.paper_cell("paper-A", 0.5, 10.0, strain=5000.0, seed=1)  # minutes of engine time
    scene_mod.save(scene, tmp_path / "a.toml")
    p = subprocess.Popen([sys.executable, "-m", "harness", "run", str(tmp_path / "a.toml"), "--method", "lammps",
                          "--out", str(tmp_path / "o"), "-q"], stderr=subprocess.DEVNULL)
    work = (tmp_path / "o" / "engine").resolve()

    def engines():
        found = []
        for proc in Path("/proc").iterdir():
            try:
                if proc.name.isdigit() and Path(os.readlink(proc / "cwd")) == work:
                    found.append(int(proc.name))
            except OSError:
                continue
        return found

    # killed once the engine itself writes its log, not while a launcher may still be starting it
    deadline = time.time() + 60
    while not (engines() and (work / "log.lammps").exists()) and time.time() < deadline:
        time.sleep(0.05)
    assert engines() and (work / "log.lammps").exists(), "the engine never started"
    p.send_signal(sig.SIGKILL)
    p.wait(timeout=30)
    deadline = time.time() + 10
    while engines() and time.time() < deadline:
        time.sleep(0.05)
    left = engines()
    names = []
    for pid in left:
        try:
            names.append(Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0].decode(errors="replace"))
            os.kill(pid, sig.SIGKILL)
        except OSError:
            pass
    assert not left, f"the engine outlived dgem: {names}"


@pytest.mark.parametrize("name", [pytest.param(n, marks=needs(n)) for n in ENGINES])
def test_an_unstable_engine_run_fails_like_a_native_one(tmp_path, name):
    """Above its stability limit an engine loses discs (both stop with an
    error at the next sample step: the deck says `thermo_modify lost error`,
    which LIGGGHTS does not default to) or gains energy: either way the run
    is 'unstable' with exit status 3, the samples before it and
    last_good_state.csv, as a native run would be, never 'completed'."""
    import subprocess
    import sys

    from dgem import scene as scene_mod
    from dgem.stability import dt_limit
    from baselines.backend import solver

    scene = builders.paper_cell("paper-A", 0.5, 10.0, strain=0.2, seed=1)
    dt = 3.0 * dt_limit(scene, solver(name).stability_factor)
    with pytest.raises(run.RunFailed, match="run unstable at step") as e:
        engine.run(scene, name, tmp_path / "a", dt=dt, allow_unstable_dt=True)
    folder = RunFolder(tmp_path / "a")
    assert folder.meta()["status"] == "unstable" and folder.meta()["failure"]["step"] > 0
    # the message says which state last_good_state.csv holds (it said "t = 0 s" after 9 samples)
    good_t = folder.meta()["last_good_t"]
    assert (f"last_good_state.csv (t = {good_t:.6g} s)" if good_t > 0 else
            "last_good_state.csv (the initial state: no frame was dumped before the failure)") in str(e.value)
    assert folder.has("last_good_state.csv") and not folder.has("final_state.csv")
    assert folder.finished(folder.meta()["key"]) is None
    scene_mod.save(scene, tmp_path / "a.toml")
    p = subprocess.run([sys.executable, "-m", "harness", "run", str(tmp_path / "a.toml"), "--method", name,
                        "--dt", repr(dt), "--allow-unstable-dt", "--out", str(tmp_path / "b"), "-q"],
                       capture_output=True, text=True)
    assert p.returncode == 3 and "run unstable" in p.stderr and "Traceback" not in p.stderr


@pytest.mark.parametrize("name", [pytest.param(n, marks=needs(n)) for n in ENGINES])
def test_an_engine_that_loses_a_disc_keeps_no_sample_after_it(tmp_path, name):
    """The native escape test's disc (1e4 m/s up, from the disc nearest the
    upper row) in an engine: LIGGGHTS dropped it silently, ran on with 51 of
    52 discs, and its 9 samples of the smaller system were kept as the run's."""
    scene = builders.paper_cell("paper-A", 0.5, 10.0, strain=0.2, seed=3)
    p = scene.particles.arrays()
    inner = np.flatnonzero(p["wall"] == 0)
    vy = np.array(p["vy"], float)
    vy[inner[np.argmax(p["y"][inner])]] = 1e4
    with pytest.raises(run.RunFailed, match=r"Lost atoms.*wrote 0 samples"):
        engine.run(scene.replace(particles={"vy": vy}), name, tmp_path)
    folder = RunFolder(tmp_path)
    # stopped at the first sample step, the first after the loss
    assert folder.meta()["status"] == "unstable" and len(folder.series()) == 0


@needs("liggghts")
def test_a_contact_apart_at_a_rebuild_loses_its_history_as_in_liggghts(tmp_path):
    """Issue 14, item 1: LIGGGHTS' neighbour build keeps a pair's shear
    history only if the pair touches at the positions the list is built at;
    a contact that opens on a rebuild step starts from zero when it closes
    again.  In this soft paper-A cell (kn 1545 N/m, friction 39.8 deg,
    dt 5.2e-5 s) that happens before step 430, where the former native rule
    (keep it until the next rebuild) put a disc 2e-5 m off LIGGGHTS by step
    600; now native Verlet of the liggghts law stays within round-off
    (measured 2.3e-15 m)."""
    scene = builders.paper_cell("paper-A", 0.64, 30.0, strain=1.0, seed=1)
    dt, steps = 5.2e-5, 600
    scene = dataclasses.replace(
        scene, law="liggghts",
        material=dataclasses.replace(scene.material, kn=1545.0, kt=1236.0, cn=0.3, ct=0.2, friction_deg=39.8),
        run=dataclasses.replace(scene.run, dt=dt, strain=steps * dt * 30.0, sample_strain=10 * dt * 30.0))
    run.run(scene, "verlet", tmp_path / "n", allow_unstable_dt=True)
    engine.run(scene, "liggghts", tmp_path / "e", allow_unstable_dt=True)
    nat, eng = (RunFolder(tmp_path / k).state("final") for k in ("n", "e"))
    for col in ("x", "y"):
        assert np.abs(nat[col] - eng[col]).max() < 1e-12, col  # round-off grown over 600 steps


@needs("liggghts")
def test_a_stale_history_touching_again_at_a_rebuild_resumes_as_in_liggghts(tmp_path):
    """Issue 14, item 1, the other half, found by the differential test: a
    pair that opened after the last rebuild and touches again at the
    positions of the next one resumes its stale shear in LIGGGHTS 3.8 (it
    still counts as a contact partner).  The former native rule (history
    only for pairs touching at the last force evaluation) jumped 6e-5 m/s
    off LIGGGHTS at step 44 of this paper-A cell (kn 1000 N/m, friction
    19 deg); now the two agree by the differential rule over 150 steps."""
    from dgem import scene as scene_mod

    from .differential import compare

    scene = scene_mod.load(Path(__file__).parent / "regression" / "liggghts-retouch-at-rebuild.toml")
    run.run(scene, "verlet", tmp_path / "n", progress=False)
    engine.run(scene, "liggghts", tmp_path / "e")
    verdict = compare(scene, RunFolder(tmp_path / "n").trajectory(), RunFolder(tmp_path / "e").trajectory())
    assert verdict.ok, verdict.why


@needs("lammps")
def test_strong_dashpots_inside_the_damped_limit_trip_no_guard(tmp_path):
    """Issue 14, item 2, the guard's half.  The lammps law's shear history
    after a Coulomb rescale is -(F_t + ct v_t) / kt: it holds the dashpot's
    share, and 0.5 kt |h|^2 is the energy of the spring in the state the law
    keeps (released when the contact opens, so the ledger closes with it).
    The guard's misfire on this case came from a dt five times its damped
    limit, which the estimate now refuses (tests/test_scene.py).  At 0.9 of
    that limit native Verlet runs the overdamped impact (normal damping
    ratio 2.4) without a guard firing, its K + U falls from the start, and
    LAMMPS agrees with it by the differential rule."""
    from dgem.integrators import INTEGRATORS
    from dgem.scene import Material
    from dgem.stability import dt_limit

    from .differential import compare

    mat = Material(kn=1953.29, kt=1780.98, cn=0.97055, ct=0.71262, friction_deg=26.65)
    scene = builders.two_discs(0.003422, 0.0133, 0.0318, 9.001, material=mat, law="lammps", dt=7.864e-5)
    verlet = INTEGRATORS["verlet"]
    dt = 0.9 * dt_limit(scene, verlet.stability_factor, verlet.damped_limit)
    scene = scene.replace(run={"dt": dt, "sample_interval": dt, "stop_at_separation": False,
                         "duration": min(scene.run.duration, 400 * dt)})
    native = run.run(scene, "verlet", tmp_path / "n", progress=False)
    assert native.status == "completed"
    s = native.series
    energy = (s.ke_trans + s.ke_rot + s.elastic).to_numpy() / engine.kinetic0(scene)
    # passive (no rows): K + U never rises above its start (measured: 1.0, then down to 0.017); the guard allows 2
    assert energy.max() <= 1.0 + 1e-6 and energy[-1] < 0.1
    eng = engine.run(scene, "lammps", tmp_path / "e")
    assert eng.status == "completed"
    verdict = compare(scene, RunFolder(tmp_path / "n").trajectory(), RunFolder(tmp_path / "e").trajectory())
    assert verdict.ok, verdict.why


def test_replay_windows_merge_and_stay_within_the_budget(monkeypatch):
    """Touching windows merge (a run sampled every step makes many); no rerun
    dumps more than the budget or holds more windows than the cap; every
    step asked for is dumped exactly once."""
    from baselines.engine import _replay_batches
    from dgem import config

    monkeypatch.setattr(config, "ENGINE_REPLAY_VALUES", 100)  # 10 frames of 10 discs
    monkeypatch.setattr(config, "ENGINE_REPLAY_WINDOWS", 3)
    assert list(_replay_batches([(1, 1), (2, 2), (3, 3)], 10)) == [[(1, 3)]]
    windows = [(1, 4), (5, 8), (20, 44)] + [(100 + 10 * k, 100 + 10 * k) for k in range(7)]
    batches = list(_replay_batches(windows, 10))
    steps = [s for batch in batches for a, b in batch for s in range(a, b + 1)]
    assert sorted(steps) == sorted(s for a, b in windows for s in range(a, b + 1)) and len(set(steps)) == len(steps)
    assert all(sum(b - a + 1 for a, b in batch) <= 10 and len(batch) <= 3 for batch in batches)
    assert batches[0] == [(1, 8)]


def _fast_disc_cell() -> Scene:
    """The paper-A cell with one interior disc launched at 100 m/s: its
    contacts are far too soft to stop it (stopping distance v sqrt(m / kn) of
    about 0.3 m), so it runs through its neighbours between any two samples."""
    scene = builders.paper_cell("paper-A", 0.5, 10.0, strain=0.2, seed=1)
    p = scene.particles.arrays()
    p["vx"][np.flatnonzero(p["wall"] == 0)[0]] = 100.0
    return dataclasses.replace(scene, particles=Particles.from_arrays(**p))


@pytest.mark.parametrize("name", [pytest.param(n, marks=needs(n)) for n in ENGINES])
def test_a_disc_run_through_its_neighbours_fails_in_the_engines_at_the_native_step(tmp_path, name):
    """The per-step engine guard: a disc pushed through its neighbours between
    samples stops the engine run (status unstable, exit 3) at the very step
    the native guard stops native Verlet of the same law, whichever decision
    path the engine's reduction takes (LAMMPS: a sure distance bound, then
    the exact replay of that sample; LIGGGHTS: the replay of a sample its
    overlap bound could not decide)."""
    scene = dataclasses.replace(_fast_disc_cell(), law=engine.ENGINES[name].law)
    with pytest.raises(run.RunFailed) as native:
        run.run(scene, "verlet", tmp_path / "native")
    with pytest.raises(run.RunFailed, match="run unstable at step") as got:
        engine.run(scene, name, tmp_path / "e")
    assert got.value.step == native.value.step and "overlap" in got.value.reason
    meta = RunFolder(tmp_path / "e").meta()
    assert meta["status"] == "unstable" and meta["failure"]["step"] == native.value.step
    assert not (tmp_path / "e" / "engine" / "replay.lammpstrj").exists()


def test_the_per_step_guard_decides_from_the_sample_extremes():
    """Synthetic per-sample extremes through both readings of the guard:
    a sure value fails its sample without doubt, an undecided overlap asks
    for the replay of exactly the undecided samples before the first sure
    one (and that one), and a quiet run asks for nothing."""
    from baselines.engine import _per_step_guard

    scene = _tiny_cell()  # radii 0.003 ... 0.007 m: f r_min = 0.0015, f r_max = 0.0035 (f = 0.5)
    steps, every = np.array([100, 200, 300, 400]), 100
    asked = []

    def replay(windows, found=None):
        asked.append(windows)
        return found

    lig, lmp = engine.ENGINES["liggghts"], engine.ENGINES["lammps"]
    assert _per_step_guard(scene, lig, steps, np.array([1e-4, 1e-3, 1e-3, -1e20]), every, 1e-5, replay, None) is None
    assert asked == []
    got = _per_step_guard(scene, lig, steps, np.array([1e-4, 0.002, 0.004, 0.002]), every, 1e-5, replay, None)
    assert asked[-1] == [(101, 200), (201, 300)] and got["step"] == 300 and "per-step overlap" in got["reason"]
    got = _per_step_guard(scene, lig, steps, np.array([0.002, 0.0, 0.0, 0.0]), every, 1e-5,
                          lambda w: replay(w, found=57), None)
    assert asked[-1] == [(1, 100)] and got["step"] == 57 and "replaying" in got["reason"]
    assert _per_step_guard(scene, lig, steps, np.array([0.002, 0.0, 0.0, 0.0]), every, 1e-5, replay, None) is None
    # a failure found earlier by the sample-end guards (at step 200) bounds what is replayed
    n = len(asked)
    assert _per_step_guard(scene, lig, steps, np.array([1e-4, 0.002, 0.004, 0.0]), every, 1e-5, replay, 200) is None
    assert len(asked) == n
    # distances: below (2 - f) r_min = 0.0045 m is sure; valid unequal contacts (0.01 m) are not even undecided
    assert _per_step_guard(scene, lmp, steps, np.array([0.01, 0.008, 0.0101, 1e20]), every, 1e-5, replay, None) is None
    assert len(asked) == n
    got = _per_step_guard(scene, lmp, steps, np.array([0.01, 0.004, 0.01, 0.01]), every, 1e-5, replay, None)
    assert asked[-1] == [(101, 200)] and got["step"] == 200 and got["t"] == pytest.approx(2e-3)


@pytest.mark.parametrize("name", [pytest.param(n, marks=needs(n)) for n in ENGINES])
def test_free_discs_are_never_lost_by_the_engine_box(tmp_path, name):
    """A fast grazing impact: the discs leave the starting box long before the
    run ends (the engines run on past the separation that ends the native
    run).  The box follows free discs, so the run completes as native does
    instead of losing a disc (it once ended in 'Lost atoms')."""
    scene = builders.two_discs(0.006, 0.01, 20.0, 80.0)
    res = engine.run(scene, name, tmp_path / "e")
    native = run.run(scene.replace(law=name), "verlet", tmp_path / "n", progress=False)
    assert res.status == native.status == "separated"
    assert len(res.series) == len(native.series)
