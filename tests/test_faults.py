"""Fault injection: a campaign killed with SIGKILL at random moments (between
runs, inside a run, in the middle of a write) and rerun until it finishes
must end with exactly the cached runs and the report of a campaign that was
never interrupted.

Compared: every run's series, states and trajectory (values; an npz stores
its write time), its meta.json without the timings and the manifest's
checksum of that npz, and every table of the report without the wall-time
columns.  ``make test`` runs a short campaign with a few kills; set
DGEM_FAULT_KILLS for more (the note of issue 11 gives the count survived).
"""
from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from dgem.runfolder import RunFolder

KILLS = int(os.environ.get("DGEM_FAULT_KILLS", "6"))
CAMPAIGN = """
import sys
from pathlib import Path
from comparisons.campaign import RunSpec
from comparisons.executor import execute
from comparisons.report import write_report
from harness.registry import BACKENDS
root = Path(sys.argv[1])
specs = [RunSpec("paper-A", p, 10.0, BACKENDS[b], 4.0, seed=s)
         for p in (0.4, 0.55) for b in ("verlet", "dgem") for s in (1, 2)]
outcomes = execute(specs, root / "cache", workers=0, progress=False)
assert all(o.ok for o in outcomes), [o.reason for o in outcomes if not o.ok]
write_report(outcomes, root / "reports", profile="faults", elapsed_s=0.0, registry=BACKENDS)
print("campaign finished")
"""
TIMING = {"wall_s", "setup_s", "resumed", "files", "seal"}  # the seal digests the timings too


def _campaign(root: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", CAMPAIGN, str(root)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _runs(root: Path) -> dict:
    out = {}
    for d in sorted((root / "cache").iterdir()):
        if not (d / "meta.json").exists():
            continue
        folder = RunFolder(d)
        meta = {k: v for k, v in folder.meta().items() if k not in TIMING}
        traj = folder.trajectory()
        out[d.name] = (meta, (d / "series.csv").read_bytes(), (d / "initial_state.csv").read_bytes(),
                       (d / "final_state.csv").read_bytes(), traj)
    return out


def _tables(root: Path) -> dict:
    out = {}
    for f in sorted((root / "reports").glob("*.csv")):
        if not f.read_text().strip():
            out[f.name] = ""  # an empty table (no reference ladder in this campaign)
            continue
        df = pd.read_csv(f)
        out[f.name] = df.drop(columns=[c for c in df.columns if c.startswith("wall_s")])
    out["headline.json"] = json.loads((root / "reports" / "headline.json").read_text())
    return out


def test_a_campaign_killed_at_random_ends_as_an_uninterrupted_one(tmp_path):
    clean = _campaign(tmp_path / "clean")
    out, err = clean.communicate(timeout=600)
    assert clean.returncode == 0 and "campaign finished" in out, err
    rng = random.Random(7)
    killed, finished = 0, False
    cache = tmp_path / "killed" / "cache"
    while not finished:
        p = _campaign(tmp_path / "killed")
        if killed < KILLS:
            # a kill anywhere from start-up to the middle of the work still to do
            done = len(list(cache.glob("*/meta.json"))) if cache.exists() else 0
            time.sleep(rng.uniform(0.3, 1.5 + 0.8 * (8 - done)))
            if p.poll() is None:
                p.send_signal(signal.SIGKILL)
                p.wait()
                killed += 1
                continue
        out, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
        finished = "campaign finished" in out
    print(f"campaign survived {killed} kills")
    assert killed >= min(KILLS, 2), f"only {killed} kills landed"
    a, b = _runs(tmp_path / "clean"), _runs(tmp_path / "killed")
    assert a.keys() == b.keys() and len(a) == 8
    for key in a:
        ma, *fa, ta = a[key]
        mb, *fb, tb = b[key]
        assert ma == mb, key
        assert fa == fb, key  # series and states byte for byte
        for name in ("t", "x", "y", "vx", "vy", "omega"):
            np.testing.assert_array_equal(getattr(ta, name), getattr(tb, name))
    ta, tb = _tables(tmp_path / "clean"), _tables(tmp_path / "killed")
    assert ta.keys() == tb.keys()
    for name in ta:
        if isinstance(ta[name], pd.DataFrame):
            cols = [c for c in ta[name].columns if c != "path"]
            pd.testing.assert_frame_equal(ta[name][cols], tb[name][cols], check_exact=True, obj=name)
        else:
            assert ta[name] == tb[name]
