"""comparisons.campaign: the profiles' run specifications (the paper grid,
the fixed-time variant, the adaptive length)."""
from __future__ import annotations

import pytest

from comparisons.campaign import PROFILES, RunSpec
from comparisons.report import specs_for
from harness.registry import BACKENDS


def _defines(spec: RunSpec) -> tuple:
    """What makes a spec's run: its run key is a function of these alone."""
    return (spec.model, spec.packing, spec.rate, spec.backend, spec.strain, spec.seed, spec.dt, spec.friction_deg,
            spec.until_ci)


def test_full_profile_is_the_paper_grid():
    """The full profile covers Table 1 and every one of its cells builds."""
    specs = specs_for("full", BACKENDS)
    a = {(s.packing, s.rate) for s in specs if s.model == "paper-A"}
    b = {(s.packing, s.rate) for s in specs if s.model == "paper-B"}
    assert len({p for p, _ in a}) == 9 and {0.1, 0.5, 1.0, 5.0, 10.0} <= {r for _, r in a}
    assert len({p for p, _ in b}) == 9 and len({r for _, r in b}) == 26
    cells = {(s.model, s.packing) for s in specs}
    for model, packing in sorted(cells):
        RunSpec(model, packing, 10.0, BACKENDS["dgem"], 1.0).scene()
    # the answer profile is the full profile's answer table without dgem-hht: the same runs, hence the same
    # numbers (compared by what defines a run, of which the run key is a function: keying ~2000 specs builds
    # every scene); A 0.4 and A 0.55 with more seeds than the other cells
    full = {_defines(s) for s in specs if (s.role == "answer" or (s.model, s.packing, s.rate) in
                                           PROFILES["full"].answer_points) and s.backend.name != "dgem-hht"}
    answer = specs_for("answer", BACKENDS)
    assert answer and {_defines(s) for s in answer} == full
    # seeds per cell and contact law: every backend of one law the same seeds (its joint fit needs them)
    seeds = {}
    for s in answer:
        if s.role == "answer":
            seeds.setdefault((s.model, s.packing, s.backend.contact_law), {}).setdefault(s.backend.name, set()).add(s.seed)
    counts = {}
    for cell, per in seeds.items():
        (shared,) = {frozenset(v) for v in per.values()}
        assert shared == set(range(1, len(shared) + 1))
        counts[cell] = len(shared)
    assert counts == {("paper-A", 0.4, "kishino"): 56, ("paper-A", 0.4, "lammps"): 32, ("paper-A", 0.4, "liggghts"): 32,
                      ("paper-A", 0.55, "kishino"): 48, ("paper-A", 0.55, "lammps"): 32,
                      ("paper-A", 0.55, "liggghts"): 32,
                      ("paper-A", 0.7, "kishino"): 64, ("paper-A", 0.7, "lammps"): 12, ("paper-A", 0.7, "liggghts"): 12,
                      ("paper-B", 0.4, "kishino"): 24, ("paper-B", 0.4, "lammps"): 16, ("paper-B", 0.4, "liggghts"): 12,
                      ("paper-B", 0.55, "kishino"): 16, ("paper-B", 0.55, "lammps"): 12,
                      ("paper-B", 0.55, "liggghts"): 12}
    assert {s.seed for s in specs_for("answer", BACKENDS, answer_replicas=5) if s.role == "answer"} == set(range(1, 6))


def test_fixed_time_profile_runs_the_same_time_at_every_rate():
    """The fixed-time variant: strain = rate x 2 s, no reference ladder, every
    point counted (analysed as the paper might have)."""
    profile = PROFILES["fixed-time"]
    specs = specs_for("fixed-time", BACKENDS, ["dgem"], replicas=1)
    assert specs and all(s.strain == pytest.approx(2.0 * s.rate) for s in specs)
    assert {s.role for s in specs} == {"campaign"} and not profile.require_stationary
    assert {s.model for s in specs} == {"paper-B"} and {s.packing for s in specs} == {0.4, 0.55}
    assert PROFILES["quick"].require_stationary


def test_an_adaptive_campaign_stops_only_native_runs():
    """--until-ci: the native backends' campaign runs carry the target (their
    scene's run.until_ci, so their keys differ from the whole runs'); the
    engines' runs and the reference ladder run their whole strain, with the
    keys of a campaign without it (their cached runs are reused)."""
    plain = specs_for("quick", BACKENDS, replicas=1)
    adaptive = specs_for("quick", BACKENDS, replicas=1, until_ci=0.05)
    assert len(plain) == len(adaptive)
    stops = [b.backend.native and b.role == "campaign" for b in adaptive]
    assert [b.until_ci for b in adaptive] == [0.05 if x else 0.0 for x in stops] and 0 < sum(stops) < len(stops)
    keyed = set()
    for a, b, x in zip(plain, adaptive, stops):
        if (b.backend.name, b.role) in keyed:
            continue  # one spec per backend and role: building every scene twice would take minutes
        keyed.add((b.backend.name, b.role))
        assert b.scene().run.until_ci == b.until_ci and (a.key() != b.key()) == x
    assert len(keyed) > 2


def test_the_answer_ladder_runs_every_level_waiving_the_estimate_above_it():
    """At each answer point every backend runs every answer level with every
    seed (its law's native Verlet also the fine level); a level above the
    backend's stability estimate on the cell runs with the estimate waived:
    Verlet, the engines and the lammps law's reference Verlet (estimate
    3.41 dt0 on the paper's cells) at 4 dt0, none of DGEM's (7.4 dt0).  Such
    a run's key is its dt's key; without the waiver the key is refused."""
    from dgem import config

    profile = PROFILES["quick"]
    specs = profile.answer_specs(BACKENDS, ("dgem", "verlet", "lammps"), replicas=3)
    assert all(s.role == "answer" for s in specs)
    for s in specs:
        assert s.allow_unstable_dt == (s.dt > s.backend.dt_limit(s.backend.with_law(s.scene())))
    waived = [s for s in specs if s.allow_unstable_dt]
    assert {(s.model, s.packing, s.backend.name, s.seed) for s in waived} == {
        (m, p, b, seed) for (m, p, _) in profile.answer_points for b in ("verlet", "lammps", "reference-lammps")
        for seed in (1, 2, 3)}
    assert all(s.dt == pytest.approx(4 * config.DT) for s in waived)
    for b, fine in (("dgem", ()), ("verlet", (0.5,)), ("lammps", ()), ("reference-lammps", (0.5,))):
        levels = {round(x.dt / config.DT, 6) for x in specs if x.backend.name == b}
        assert levels == {*fine, 1.0, 2.0, 3.0, 4.0}, (b, levels)
    run = waived[0]
    assert run.key() == run.backend.key(run.scene(), allow_unstable_dt=True)
    with pytest.raises(ValueError, match="above the (verlet|lammps) stability estimate"):
        run.backend.key(run.scene())
