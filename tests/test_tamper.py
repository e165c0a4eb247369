"""The tamper fuzzer: random edits to finished run folders, then a rerun.

Each edit is drawn from: a flipped byte, a truncation, a removed file, two
files' contents swapped, a stray file added, a file's permissions dropped
(as root a no-op for reading), or a meta.json field changed (a leaf anywhere
in it, the seal left as it was) or one of the fields the run key is made of
changed and the seal recomputed (a hand edit that knows the seal's recipe),
or one of the fields the key's inputs fix (the steps, the scene's counts)
changed and resealed.
The rerun must serve the untouched run (the same series, final state and
meta.json as before the edit) or recompute it with a one-line note; it must
never serve a changed result, and never fail.  A meta.json field the key
does not cover (a timing, the status), edited and resealed by someone who
knows the seal's recipe, is outside this rule: the seal is a checksum, not
a signature (docs/architecture.md, "Nothing hidden is served").

``make test`` runs TAMPER_EDITS (100) fixed edits; ``make fuzz`` (``dgem fuzz
--tamper N``) 2000 fresh ones.
"""
from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pandas as pd
import pytest

from baselines.backend import run as run_any
from baselines.engine import available
from dgem import builders
from dgem.runfolder import RunFolder, seal

TAMPER_EDITS = int(os.environ.get("DGEM_TAMPER_EDITS", "100"))
FRESH = os.environ.get("DGEM_FUZZ_FRESH") == "1"
KINDS = ("byte", "truncate", "remove", "swap", "stray", "chmod", "field", "resealed key field",
         "resealed derived field")
#: the meta.json fields the run key is made of (dgem.run.meta_key)
KEY_FIELDS = ("scene", "method", "dt", "params")
#: fields outside the key that its scene, dt and series fix (dgem.run.derived_mismatch)
DERIVED_FIELDS = ("steps", "steps_requested", "steps_per_sample", "packing", "interior", "boundary", "particles",
                  "region_area", "scene_law", "scene_name")


def _files(folder):
    return sorted(p for p in folder.rglob("*") if p.is_file())


def _leaves(obj, path=()):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(obj, list) and obj:
        for i, v in enumerate(obj):
            yield from _leaves(v, (*path, i))
    else:
        yield path


def _changed(value, rng):
    if isinstance(value, bool):
        return not value
    if isinstance(value, (int, float)):
        return value * 1.5 + 1 if rng.random() < 0.5 else -value - 1
    if isinstance(value, str):
        return value + "x" if value else "x"
    return 1


def _set(obj, path, value):
    for k in path[:-1]:
        obj = obj[k]
    if path:
        obj[path[-1]] = value


def _get(obj, path):
    for k in path:
        obj = obj[k]
    return obj


def tamper(folder, rng) -> str:
    """Apply one random edit to ``folder``; returns what it did."""
    kind = KINDS[rng.integers(len(KINDS))]
    files = _files(folder)
    f = files[rng.integers(len(files))]
    name = f.relative_to(folder).as_posix()
    if kind == "byte":
        data = bytearray(f.read_bytes())
        if not data:
            return f"byte: {name} empty"
        i = int(rng.integers(len(data)))
        data[i] ^= int(rng.integers(1, 256))
        f.write_bytes(bytes(data))
        return f"byte {i} of {name}"
    if kind == "truncate":
        size = f.stat().st_size
        os.truncate(f, int(rng.integers(size)) if size else 0)
        return f"truncated {name}"
    if kind == "remove":
        f.unlink()
        return f"removed {name}"
    if kind == "swap":
        g = files[rng.integers(len(files))]
        a, b = f.read_bytes(), g.read_bytes()
        f.write_bytes(b)
        g.write_bytes(a)
        return f"swapped {name} and {g.relative_to(folder).as_posix()}"
    if kind == "stray":
        where = f.parent if rng.random() < 0.5 else folder
        (where / f"stray-{rng.integers(1000)}.csv").write_text("x\n1\n")
        return f"stray file beside {name}"
    if kind == "chmod":
        f.chmod(0)
        return f"chmod 000 {name}"
    meta_path = folder / "meta.json"
    meta = json.loads(meta_path.read_text())
    if kind == "field":
        leaves = list(_leaves(meta))
        path = leaves[rng.integers(len(leaves))]
        _set(meta, path, _changed(_get(meta, path), rng))
        meta_path.write_text(json.dumps(meta))
        return f"field {'.'.join(map(str, path))}"
    if kind == "resealed derived field":
        path = (DERIVED_FIELDS[rng.integers(len(DERIVED_FIELDS))],)
    else:
        leaves = [p for p in _leaves(meta) if p and p[0] in KEY_FIELDS]
        path = leaves[rng.integers(len(leaves))]
    _set(meta, path, _changed(_get(meta, path), rng))
    meta["seal"] = seal(meta)
    meta_path.write_text(json.dumps(meta))
    return f"resealed field {'.'.join(map(str, path))}"


def _backends():
    names = ["verlet", "dgem"]
    return names + [n for n in ("lammps", "liggghts") if available(n)]


@pytest.mark.parametrize("method", _backends())
def test_a_tampered_run_folder_serves_the_untouched_run_or_recomputes_with_a_note(tmp_path, method):
    cell = builders.paper_cell("paper-A", 0.55, 10.0, strain=0.05, seed=3, sample_strain=0.01)
    pristine = tmp_path / "pristine"
    first = run_any(cell, method, pristine)
    meta = RunFolder(pristine).meta()
    final = RunFolder(pristine).state("final")
    rng = np.random.default_rng(None if FRESH else 20261222)
    per_method = max(1, TAMPER_EDITS // len(_backends()))
    seen = {"reused": 0, "recomputed": 0}
    for k in range(per_method):
        work = tmp_path / f"edit{k}"
        shutil.copytree(pristine, work)
        what = tamper(work, rng)
        res = run_any(cell, method, work)
        pd.testing.assert_frame_equal(res.series, first.series, obj=what)
        served = RunFolder(work)
        if res.reused:
            assert served.meta() == meta, f"{what}: reused with another meta.json"
            pd.testing.assert_frame_equal(served.state("final"), final, obj=what)
            seen["reused"] += 1
        else:
            assert res.discarded, f"{what}: recomputed without a note"
            seen["recomputed"] += 1
        shutil.rmtree(work)
    # both outcomes occur: an edit outside the run's files (a stray file, a lock, derived/) is served untouched
    assert per_method < 20 or min(seen.values()) > 0, seen


def test_a_tampered_campaign_cache_serves_the_untouched_runs_or_redoes_them_with_a_note(tmp_path):
    """The same edits to the entries of a finished campaign's cache (the
    executor's fingerprinted verification record, derived/, among the
    files): a rerun of the campaign gives each entry as it was, or redoes it
    and says why."""
    from comparisons.campaign import RunSpec
    from comparisons.executor import execute
    from harness.registry import BACKENDS

    specs = [RunSpec("paper-A", 0.55, 10.0, BACKENDS[b], 0.5, seed=2) for b in ("verlet", "dgem")]  # two frames
    pristine = tmp_path / "pristine"
    first = execute(specs, pristine, workers=0, progress=False)
    assert all(o.status == "completed" for o in first)
    before = {o.key: (RunFolder(o.path).meta(), RunFolder(o.path).series()) for o in first}
    # the executor's own check of an entry used to skip the key recomputation: a resealed scene was served
    work = tmp_path / "resealed"
    shutil.copytree(pristine, work)
    meta = json.loads((work / first[0].key / "meta.json").read_text())
    meta["scene"]["material"]["kn"] *= 2
    meta["seal"] = seal(meta)
    (work / first[0].key / "meta.json").write_text(json.dumps(meta))
    again = execute(specs, work, workers=0, progress=False)
    assert [o.status for o in again] == ["completed", "cached"], [(o.status, o.reason) for o in again]
    assert again[0].reason == "redone: meta.json's scene, method, dt or params do not give its run key (edited)"
    assert RunFolder(again[0].path).meta()["scene"] == before[first[0].key][0]["scene"]
    rng = np.random.default_rng(None if FRESH else 20261223)
    seen = {"cached": 0, "completed": 0}
    for k in range(max(1, TAMPER_EDITS // 10)):  # a campaign rerun checks every entry: ten times an edit
        work = tmp_path / f"edit{k}"
        shutil.copytree(pristine, work)
        victim = first[rng.integers(len(first))]
        what = tamper(work / victim.key, rng)
        for o in execute(specs, work, workers=0, progress=False):
            meta, series = before[o.key]
            pd.testing.assert_frame_equal(RunFolder(o.path).series(), series, obj=what)
            if o.status == "cached":
                assert RunFolder(o.path).meta() == meta, f"{what}: served with another meta.json"
            else:
                assert o.status == "completed" and o.reason.startswith("redone: "), (what, o.status, o.reason)
            seen[o.status] += 1
        shutil.rmtree(work)
    # the untouched entry of each edit is served from the cache (an edit may be one that changes nothing
    # served, a stray file: the resealed edit above is the redo every run of this test sees)
    assert seen["cached"] > 0, seen
