"""Scenes: TOML round trip, builders, and every bad-input message."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dgem import builders, config, run, scene
from dgem.neighbours import max_overlap
from dgem.scene import SceneError

PACKINGS = np.round(np.arange(0.30, 0.7001, 0.05), 2)


@pytest.fixture(scope="module")
def paper_a():
    return builders.paper_cell("paper-A", 0.5, 10.0, strain=2.0, seed=4)


def test_toml_round_trip_is_identical(paper_a, tmp_path):
    scene.save(paper_a, tmp_path / "a.toml")
    back = scene.load(tmp_path / "a.toml")
    assert back == paper_a
    assert back.to_toml() == paper_a.to_toml()
    two = builders.two_discs(0.006, 0.01, 1.0, 30.0, spin1=5.0)
    assert scene.loads(two.to_toml()) == two


@pytest.mark.parametrize("model", list(config.PRESETS))
@pytest.mark.parametrize("packing", PACKINGS)
def test_packing_builder_hits_packing_without_overlap(model, packing):
    scene = builders.paper_cell(model, float(packing), 10.0, seed=1)
    assert abs(scene.packing - packing) <= 1e-3
    p = scene.particles.arrays()
    ovl, _, _ = max_overlap(p["x"], p["y"], 0.5 * p["d"], p["wall"], scene.domain.length)
    assert ovl <= 1e-3 * p["d"].min()
    counts = {d: int(np.sum(p["d"][p["wall"] == 0] == d)) for _, d in config.PRESETS[model]["interior"]}
    assert counts == {d: c for c, d in config.PRESETS[model]["interior"]}
    inner = p["wall"] == 0
    # interior initial velocity: a small fraction of the imposed profile
    np.testing.assert_allclose(p["vx"][inner], config.INITIAL_PROFILE_FRACTION * 10.0 * p["y"][inner])


def test_builder_is_deterministic_and_seeded():
    a = builders.paper_cell("paper-B", 0.65, 5.0, seed=3)
    b = builders.paper_cell("paper-B", 0.65, 5.0, seed=3)
    c = builders.paper_cell("paper-B", 0.65, 5.0, seed=4)
    assert a == b
    assert a.particles.x != c.particles.x


def test_geometry_follows_the_conventions(paper_a):
    """L = rows x d_b, V = L (h - d_b), rows at -+h/2 moving at -+gammadot h/2."""
    p = paper_a.particles.arrays()
    assert paper_a.domain.length == pytest.approx(9 * 0.01)
    h = paper_a.boundary.height
    assert paper_a.region_area == pytest.approx(0.09 * (h - 0.01))
    lower, upper = p["wall"] == -1, p["wall"] == 1
    assert lower.sum() == upper.sum() == 9
    np.testing.assert_allclose(p["y"][lower], -h / 2)
    np.testing.assert_allclose(p["vx"][upper], 10.0 * h / 2)
    np.testing.assert_allclose(p["vx"][lower], -10.0 * h / 2)
    assert paper_a.run.strain == 2.0 and paper_a.duration == pytest.approx(0.2)


def test_editing_the_rate_keeps_the_strain_and_moves_the_rows(paper_a):
    """[boundary] is the one source of the rows' motion: a TOML edit of the
    rate alone gives a consistent scene of the same strain."""
    text = paper_a.to_toml().replace("[boundary]\nrate = 10.0", "[boundary]\nrate = 20.0")
    assert text != paper_a.to_toml()
    cell = scene.loads(text)
    assert cell.duration == pytest.approx(0.1) and cell.run.strain == 2.0
    p = cell.particles.arrays()
    np.testing.assert_allclose(p["vx"][p["wall"] == 1], 20.0 * cell.boundary.height / 2)
    assert scene.loads(cell.to_toml()) == cell


def _bad(scene, **changes):
    d = scene.to_dict()
    for path, v in changes.items():
        sec, key = path.split(".")
        if v is KeyError:
            d[sec].pop(key)
        else:
            d[sec][key] = v
    return d


@pytest.mark.parametrize("field,value,message", [
    ("material.kn", -1.0, "material.kn = -1.0: must be a finite number > 0"),
    ("material.kt", 0.0, "material.kt = 0.0: must be a finite number > 0"),
    ("material.density", 0.0, "material.density = 0.0: must be a finite number > 0"),
    ("material.cn", -0.1, "material.cn = -0.1: must be a finite number >= 0"),
    ("material.ct", -0.1, "material.ct = -0.1: must be a finite number >= 0"),
    ("material.friction_deg", 90.0, "material.friction_deg = 90.0: must be in [0, 90)"),
    ("material.friction_deg", -1.0, "material.friction_deg = -1.0: must be in [0, 90)"),
    ("material.kn", "stiff", "material.kn = 'stiff': must be a number"),
    ("scene.law", "hertz", "scene.law = 'hertz': unknown contact law (allowed: kishino, lammps, liggghts, liggghts-fresh)"),
    ("run.dt", -1e-5, "run.dt = -1e-05: must be a finite number > 0"),
    ("run.strain", 0.0, "run.duration = 0.0, run.strain = 0.0: give exactly one of them (> 0)"),
    ("run.duration", 0.5, "run.duration = 0.5, run.strain = 2.0: give exactly one of them (> 0)"),
    ("run.sample_interval", 0.01, "run.sample_interval, run.sample_strain: give at most one of them"),
    # dgem scene refused it (sample_strain in (0, strain]), a scene file did not: one rule
    ("run.sample_strain", 3.0, "run.sample_strain = 3.0: a sample must not be longer than the run (run.strain = 2.0)"),
    ("run.until_ci", 1.0, "run.until_ci = 1.0: must be in [0, 1) (0: run the whole length)"),
    ("run.until_ci", -0.02, "run.until_ci = -0.02: must be in [0, 1)"),
    ("run.until_ci", float("nan"), "run.until_ci = nan: must be in [0, 1)"),
    ("material.color", 1.0, "material.color: unknown field"),
    # a sheared cell in free space "completed", its stress divided by a zero length
    ("domain.length", 0.0, "domain.length = 0: a cell with boundary rows must be periodic (domain.length > 0)"),
    # dgem scene wrote it and exited 0; dgem run refused it: one rule
    ("run.strain", 1e30, "run.strain = 1e+30: takes 1e+34 steps of run.dt = 1e-05 s, above the limit of 1e+09"),
])
def test_bad_scene_values_are_named(paper_a, field, value, message):
    with pytest.raises(SceneError) as e:
        scene.from_dict(_bad(paper_a, **{field: value}))
    assert message in str(e.value)


def test_an_adaptive_length_needs_the_stress_it_stops_on(paper_a):
    with pytest.raises(SceneError, match=r"run.until_ci = 0.02: stops on tau, which needs the 'stress' observable"):
        scene.from_dict(_bad(paper_a, **{"run.until_ci": 0.02, "scene.observables": ["kinetic"]}))
    assert scene.from_dict(_bad(paper_a, **{"run.until_ci": 0.02})).run.until_ci == 0.02


def test_bad_particles_are_named(paper_a):
    d = paper_a.to_dict()
    d["particles"]["d"][20] = -0.01
    with pytest.raises(SceneError, match=r"particles.d\[20\] = -0.01: diameters must be finite and > 0"):
        scene.from_dict(d)
    d = paper_a.to_dict()
    inner = [k for k, w in enumerate(d["particles"]["wall"]) if w == 0]
    a, b = inner[0], inner[1]
    d["particles"]["x"][b] = d["particles"]["x"][a]
    d["particles"]["y"][b] = d["particles"]["y"][a] + 0.001
    with pytest.raises(SceneError, match=r"discs \d+ and \d+ overlap by .* m \(allowed <= .* of the smallest diameter\)"):
        scene.from_dict(d)
    d = paper_a.to_dict()
    d["particles"]["x"].pop()
    with pytest.raises(SceneError, match="arrays differ in length"):
        scene.from_dict(d)


def test_malformed_toml_is_reported(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[material]\nkn = = 3\n")
    with pytest.raises(SceneError, match=r"bad.toml: malformed TOML: .*line 2"):
        scene.load(bad)
    with pytest.raises(SceneError, match="cannot read"):
        scene.load(tmp_path / "missing.toml")


@pytest.mark.parametrize("kw,message", [
    (dict(packing=0.0), r"packing = 0.0: must be in \(0, 0.8\]"),
    (dict(packing=0.95), r"packing = 0.95: must be in \(0, 0.8\]"),
    (dict(rate=0.0), r"rate = 0.0: must be > 0"),
    (dict(strain=-1.0), r"strain = -1.0: must be > 0"),
])
def test_bad_builder_arguments(kw, message):
    args = dict(packing=0.5, rate=10.0) | kw
    with pytest.raises(SceneError, match=message):
        builders.paper_cell("paper-A", args.pop("packing"), args.pop("rate"), **args)


def test_unattainable_packing_is_refused():
    """A composition that jams below the requested packing gets a clear error."""
    with pytest.raises(SceneError, match="no overlap-free state found"):
        builders.paper_cell("paper-A", 0.8, 10.0, seed=1)


def test_bad_run_arguments(paper_a, tmp_path):
    with pytest.raises(run.RunError, match=r"method = .rk4.: unknown \(allowed: verlet, dgem, dgem-picard, dgem-hht\); engines"):
        run.run(paper_a, "rk4", tmp_path)
    with pytest.raises(run.RunError, match=r"^method = 'dgem-newton': renamed, now 'dgem'$"):
        run.run(paper_a, "dgem-newton", tmp_path)
    with pytest.raises(run.RunError, match=r"dt = 0.0001 s: above the verlet stability estimate .* allowed range is"):
        run.run(paper_a, "verlet", tmp_path, dt=1e-4)
    with pytest.raises(run.RunError, match=r"tol = 2: must be in \(0, 1\)"):
        run.run(paper_a, "dgem-picard", tmp_path, tol=2)
    assert not (tmp_path / "series.csv").exists(), "refused before any work"


def test_stability_estimate_is_the_stiffest_contact(paper_a):
    """omega_max: two smallest spheres' tangential mode, kt (1/m + r^2/I) * 2 = 7 kt / m."""
    from dgem.integrators import INTEGRATORS
    from dgem.stability import dt_limit, omega_max

    factor = {name: i.stability_factor for name, i in INTEGRATORS.items()}

    m = 4 / 3 * np.pi * 1000 * 0.003**3
    assert omega_max(paper_a) == pytest.approx(np.sqrt(7 * 3.5e4 / m))
    assert dt_limit(paper_a, factor["verlet"]) == pytest.approx(2 / np.sqrt(7 * 3.5e4 / m))
    assert dt_limit(paper_a, factor["dgem-picard"]) == pytest.approx(np.sqrt(6) / np.sqrt(7 * 3.5e4 / m))
    # the paper's dt is inside both limits
    assert 1e-5 < dt_limit(paper_a, factor["verlet"]) < dt_limit(paper_a, factor["dgem-picard"])


def test_replace_validates(paper_a):
    with pytest.raises(SceneError):
        paper_a.replace(material={"kn": -5.0})
    scene = paper_a.replace(law="lammps", run={"dt": 5e-6})
    assert scene.law == "lammps" and scene.run.dt == 5e-6
    assert dataclasses.replace(paper_a) == paper_a


# ------------------------------------------------------------ strict scene files


def _dict(scene):
    import copy

    return copy.deepcopy(scene.to_dict())


@pytest.mark.parametrize("drop,message", [
    (("domain",), r"\[domain\]: missing \(give domain.length\)"),
    (("domain", "length"), r"domain.length: missing"),
    (("material",), r"\[material\]: missing"),
    (("material", "kn"), r"material.kn: missing"),
    (("material", "friction_deg"), r"material.friction_deg: missing"),
    (("boundary", "height"), r"boundary.height: missing"),
    (("run", "dt"), r"run.dt: missing"),
])
def test_a_missing_physical_field_is_refused_not_defaulted(paper_a, drop, message):
    d = _dict(paper_a)
    if len(drop) == 1:
        del d[drop[0]]
    else:
        del d[drop[0]][drop[1]]
    with pytest.raises(SceneError, match=message):
        scene.from_dict(d)


@pytest.mark.parametrize("column,index,value,message", [
    ("x", 3, "0.01", r"particles.x\[3\] = '0.01': must be a number"),
    ("d", 0, True, r"particles.d\[0\] = True: must be a number"),
    ("wall", 2, 0.999, r"particles.wall\[2\] = 0.999: must be the integer -1, 0 or 1"),
    ("wall", 2, True, r"particles.wall\[2\] = True: must be the integer"),
])
def test_particle_entries_are_not_coerced(paper_a, column, index, value, message):
    d = _dict(paper_a)
    d["particles"][column][index] = value
    with pytest.raises(SceneError, match=message):
        scene.from_dict(d)


def test_overlapping_row_discs_are_refused(paper_a):
    d = _dict(paper_a)
    rows = [i for i, w in enumerate(d["particles"]["wall"]) if w == 1]
    d["particles"]["x"][rows[1]] = d["particles"]["x"][rows[0]] + 0.5 * d["particles"]["d"][rows[0]]
    with pytest.raises(SceneError, match="row discs .* overlap"):
        scene.from_dict(d)


def test_a_tiny_interior_disc_is_not_blamed_on_the_rows(paper_a):
    """The rows' round-off overlap is judged against the rows' own diameters:
    one interior disc of 1e-9 m used to shrink the allowance to 1e-18 m and
    have the rows refused for their 5e-18 m; the scene is valid (the run then
    refuses the paper's dt, above that disc's stability estimate)."""
    d = _dict(paper_a)
    first = d["particles"]["wall"].index(0)
    d["particles"]["d"][first] = 1e-9
    assert min(scene.from_dict(d).particles.d) == 1e-9


def test_build_and_observables_must_be_plain(paper_a):
    d = _dict(paper_a)
    d["scene"]["build"] = "paper-A"
    with pytest.raises(SceneError, match="scene.build = 'paper-A': must be a table"):
        scene.from_dict(d)
    d = _dict(paper_a)
    d["scene"]["observables"] = "stress"
    with pytest.raises(SceneError, match="scene.observables = 'stress': must be a list"):
        scene.from_dict(d)


def test_a_byte_order_mark_is_not_content(tmp_path, paper_a):
    """Some editors start a UTF-8 file with one; it read as malformed TOML."""
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + paper_a.to_toml().encode())
    assert scene.load(path).to_toml() == paper_a.to_toml()


def test_a_non_utf8_scene_file_is_a_clean_error(tmp_path):
    import subprocess
    import sys

    bad = tmp_path / "latin1.toml"
    bad.write_bytes('[scene]\nname = "caf\xe9"\n'.encode("latin-1"))
    with pytest.raises(SceneError, match="not UTF-8 text"):
        scene.load(bad)
    p = subprocess.run([sys.executable, "-m", "harness", "run", str(bad), "--method", "verlet", "--out",
                        str(tmp_path / "o")], capture_output=True, text=True)
    assert p.returncode == 2 and "not UTF-8" in p.stderr and "Traceback" not in p.stderr


@pytest.mark.parametrize("z", [0.0, 0.1, 0.5, 1.0, 3.0, 1e3])
def test_damped_explicit_limit_is_where_the_verlet_recursion_turns_unstable(z):
    """One spring-dashpot mode under velocity Verlet with the dashpot on the
    half-step velocity maps (x, u = dt v) to (x + u, -b x + (1 - a - b) u),
    the matrix [[1, 1], [-b, 1 - a - b]] with a = 2 z w dt, b = (w dt)^2; its
    spectral radius reaches 1 exactly at stability.explicit_limit(z)."""
    from dgem.stability import explicit_limit

    def radius(wdt):
        a, b = 2.0 * z * wdt, wdt * wdt
        return max(abs(np.linalg.eigvals(np.array([[1.0, 1.0], [-b, 1.0 - a - b]]))))

    lim = explicit_limit(z)
    assert radius(0.999 * lim) <= 1.0 + 1e-12 < radius(1.001 * lim)
    assert explicit_limit(0.0) == 2.0


def test_the_limits_of_a_heavily_damped_mode_neither_overflow_nor_cancel():
    """kn = 5e-324 makes z about 1e160: 2 (sqrt(1 + z^2) - z) overflowed with a
    RuntimeWarning (and cancels to 0 long before).  Both limits tend to 1 / z."""
    import warnings

    from dgem.stability import explicit_limit, fixed_point_limit

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for z in (1e8, 1e160, 1e300):
            assert explicit_limit(z) == pytest.approx(1.0 / z, rel=1e-12)
            assert fixed_point_limit(z) == pytest.approx(1.0 / z, rel=1e-12)


def test_the_estimate_includes_the_dashpots():
    """The case that once passed the estimate: strong tangential dashpots
    (damping ratio 3.5 at the stiffest mode) between two small discs."""
    from dgem.integrators import INTEGRATORS
    from dgem.stability import dt_limit, fixed_point_limit

    mat = scene.Material(kn=1953.29, kt=1780.98, cn=0.97055, ct=0.71262, friction_deg=26.65)
    cell = builders.two_discs(0.003422, 0.0133, 0.0318, 9.001, material=mat, law="lammps", dt=7.864e-5)
    verlet = INTEGRATORS["verlet"]
    damped = dt_limit(cell, verlet.stability_factor, verlet.damped_limit)
    assert damped < 0.2 * dt_limit(cell, verlet.stability_factor)  # the dashpot, not the spring, limits dt
    with pytest.raises(run.RunError, match=r"damping ratio 3.48, stable for w dt < 0.28"):
        run.run(cell, "verlet", "/nonexistent", progress=False)
    assert fixed_point_limit(0.0) == pytest.approx(np.sqrt(6.0))
