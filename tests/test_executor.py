"""comparisons.executor: a campaign's runs, cached, verified, redone when
damaged, resumed, on local or existing Dask workers; a fault or an unstable
run is an outcome, not a crash.  (The fault injection with real kills is
tests/test_faults.py.)"""
from __future__ import annotations

import errno
import time

import pandas as pd
import pytest

from comparisons.campaign import RunSpec
from comparisons.executor import entry_ok, execute, run_one
from comparisons.report import CompareError, specs_for, write_report
from dgem.runfolder import RunFolder
from harness.registry import BACKENDS


def test_corrupt_entries_are_redone_and_campaigns_resume(tmp_path, tiny_specs):
    specs = tiny_specs[:2]
    first = execute(specs, tmp_path, workers=1, progress=False)
    assert [o.status for o in first] == ["completed", "completed"]
    # a verified entry is accepted from its fingerprint, without reading its files again ...
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(RunFolder, "check", lambda self, key: pytest.fail("read in full"))
        assert entry_ok(first[0].path, first[0].key, first[0].spec.backend.code)
    # ... and checked in full again after any write (one byte flipped in place, same size)
    state = first[0].path / "final_state.csv"
    data = bytearray(state.read_bytes())
    for expect in (False, True):  # flipped: refused; flipped back, the manifest's bytes: verified in full
        data[len(data) // 2] ^= 1
        time.sleep(0.01)  # past the file system clock's tick
        with open(state, "r+b") as fh:
            fh.write(data)
        assert entry_ok(first[0].path, first[0].key, first[0].spec.backend.code) is expect
    # simulate a crash in the middle of writing one entry
    bad = first[0].path / "series.csv"
    bad.write_text(bad.read_text()[:200])
    assert not entry_ok(first[0].path, first[0].key, first[0].spec.backend.code)
    again = execute(specs, tmp_path, workers=1, progress=False)
    assert [o.status for o in again] == ["completed", "cached"]
    assert entry_ok(again[0].path, again[0].key, again[0].spec.backend.code)
    assert again[0].reason.startswith("redone: series.csv is 200 bytes") and not again[1].reason


def test_faults_are_reported_and_the_rest_goes_on(tmp_path, monkeypatch, tiny_specs):
    spec = tiny_specs[0]

    def full_disk(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(RunFolder, "write_series", full_disk)
    o = run_one(spec, str(tmp_path / "cache"))
    assert o.status == "failed" and o.reason.startswith("disk full")
    monkeypatch.undo()
    ok = run_one(tiny_specs[2], str(tmp_path / "cache"))
    assert ok.status == "completed"
    index = write_report([o, ok], tmp_path / "reports", profile="test", elapsed_s=1.0, registry=BACKENDS)
    missing = pd.read_csv(tmp_path / "reports" / "missing.csv")
    assert list(missing.run) == [spec.label()] and missing.reason[0].startswith("disk full")
    assert "disk full" in index.read_text()


def test_unstable_run_is_a_failure_not_a_crash(tmp_path, tiny_specs):
    spec = RunSpec("paper-A", 0.55, 10.0, BACKENDS["verlet"], 1.0, dt=2e-4)  # above the stability estimate
    o = run_one(spec, str(tmp_path))
    assert o.status == "failed" and "stability estimate" in o.reason
    # inside a campaign it is listed and the other runs go on
    outs = execute([spec, tiny_specs[1]], tmp_path, workers=1, progress=False)
    assert [o.status for o in outs] == ["failed", "completed"]


def test_backends_with_one_run_key_run_once(tmp_path):
    """dgem-1e-8 is dgem (1e-8 is the default tolerance): one cache entry, run once."""
    specs = [RunSpec("paper-A", 0.5, 10.0, BACKENDS[b], 0.5) for b in ("dgem", "dgem-1e-8")]
    assert specs[0].key() == specs[1].key()
    outs = execute(specs, tmp_path, workers=0, progress=False)
    assert [o.status for o in outs] == ["completed", "completed"] and outs[0].path == outs[1].path
    assert [o.spec.backend.name for o in outs] == ["dgem", "dgem-1e-8"]
    with pytest.raises(CompareError, match="backends: dgem named more than once"):
        specs_for("quick", BACKENDS, ["dgem", "dgem"])
    with pytest.raises(ValueError, match=r"workers = -1: must be an integer in \[0, 1024\]"):
        execute(specs, tmp_path, workers=-1)


def test_existing_scheduler(tmp_path, tiny_specs):
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        outs = execute(tiny_specs[:1], tmp_path, scheduler=cluster.scheduler_address, progress=False)
    assert outs[0].status == "completed"
