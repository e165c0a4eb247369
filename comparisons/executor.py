"""Run a campaign: cached, resumable, on Dask.

Every run lives in ``CACHE/<key>/`` (``key`` from :meth:`RunSpec.key`).  An
entry counts as done only when it is complete and readable: meta.json with
the same key and a finished status, a series.csv with the number of samples
meta.json promises, and the trajectory frames; anything else (a crash, a
killed worker, a truncated file) is run again: the run clears what was there,
keeping a native checkpoint of the same key, so that a long run resumes.  Finished runs
are never recomputed, so an interrupted campaign resumes where it stopped.

Runs are independent tasks on ``dask.distributed``: an embedded
``LocalCluster`` with one single-threaded worker process per core by
default, or an existing cluster when a scheduler address is given (its
workers must see the same cache folder and have this package installed).
``workers=0`` runs every spec in this process, one after the other (no
Dask; for debugging and profiling).  A failed run (unstable, engine error,
full disk) is recorded with its reason and the others go on.
"""
from __future__ import annotations

import errno
import logging
import os
import tempfile
import traceback
from dataclasses import dataclass
from pathlib import Path

from baselines.common import EngineError, EngineUnavailable
from dgem import config, source_hash
from dgem.builders import paper_cell, two_discs
from dgem.integrators import INTEGRATORS
from dgem.run import RunFailed, served, set_threads
from dgem.run import run as run_native
from dgem.runfolder import FolderBusy, RunFolder

from .campaign import RunSpec


@dataclass
class Outcome:
    spec: RunSpec
    key: str
    path: Path
    status: str  # "cached", "completed", "failed", "unavailable"
    reason: str = ""  # why it failed, or for a completed run why a cached entry was redone
    wall_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.status in ("cached", "completed")


#: the derived record of a cache entry that passed :func:`entry_ok` in full
VERIFIED = "cache-entry"


def entry_ok(path: Path, key: str, solver_code: str) -> bool:
    """True when ``path`` holds a complete, readable run with this key: a
    finished run as :func:`dgem.run.served` serves it (its manifest's
    checksums all match, and meta.json gives the key with the solver code
    ``solver_code``, ``Backend.code``), the samples it promises with tau in
    every one, and at least two trajectory frames (campaign runs record a
    trajectory).

    The full check reads every file of the run; once passed, it is recorded
    in the run (``RunFolder.write_derived``) and later checks accept the
    entry while its fingerprint (meta.json's checksum, every file's size,
    inode, modification and change time) is unchanged: no file was written
    since it was verified, so a cached campaign is not read in full again."""
    folder = RunFolder(path)
    code = entry_code()
    if folder.derived(VERIFIED, code) == key:
        return True
    try:
        done = served(folder, key, solver_code)[0]
        if done is None or done[1]["tau"].isna().any():
            return False
        traj = folder.trajectory()
        if not (traj.frames >= 2 and traj.x.shape[0] == traj.frames):
            return False
    except (OSError, ValueError, KeyError):
        return False
    try:
        folder.write_derived(VERIFIED, code, key)
    except OSError:
        pass  # a read-only cache: checked in full every time
    return True


def entry_code() -> str:
    """Hash of the code that decides what a complete entry is (the run
    folder's checks and this module's)."""
    return source_hash(("dgem", "comparisons"))


def run_one(spec: RunSpec, cache: str, threads: int | None = None) -> Outcome:
    """Run one spec into the cache (a Dask task; never raises).  ``threads``:
    the native kernels' thread count for this task (campaign workers: 1, one
    worker per core; None leaves it as it is).  Results do not depend on it."""
    if threads is not None:
        set_threads(threads)
    try:
        scene = spec.scene()
        key = spec.key(scene)
    except ValueError as e:  # a spec the builder or the run validation refuses
        return Outcome(spec, "", Path(cache), "failed", f"refused before running: {e}")
    path = Path(cache) / key
    code = spec.backend.code
    if entry_ok(path, key, code):
        return Outcome(spec, key, path, "cached")
    redone, force = "", False
    if path.exists():
        # partial or corrupt: the run clears it (keeping a native checkpoint of this key, so it resumes);
        # a finished run without what a campaign needs (tau, trajectory frames) is recomputed outright
        done, why = served(RunFolder(path), key, code)
        force = done is not None
        redone = "finished, but without tau in every sample or a trajectory" if force else \
            (why or "incomplete (no finished run)")
    try:
        res = spec.backend.run(scene, path, force=force, allow_unstable_dt=spec.allow_unstable_dt)
        entry_ok(path, key, code)  # checked in full once and recorded: the next campaign does not read it again
        return Outcome(spec, key, path, "completed", f"redone: {redone}" if redone else "",
                       wall_s=float(res.meta["wall_s"]))
    except EngineUnavailable as e:
        return Outcome(spec, key, path, "unavailable", str(e))
    except (RunFailed, EngineError, FolderBusy) as e:  # FolderBusy: another campaign runs this entry now
        return Outcome(spec, key, path, "failed", str(e))
    except OSError as e:
        why = "disk full" if e.errno == errno.ENOSPC else "I/O error"
        return Outcome(spec, key, path, "failed", f"{why}: {e}")
    except Exception as e:  # a bug must not take the other runs down; keep its trace
        return Outcome(spec, key, path, "failed", f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=5)}")


def warm_up() -> None:
    """Compile the native kernels once before workers start (numba's on-disk
    cache is then shared instead of being built by every worker at once)."""
    scene = two_discs(0.006, 0.006, 1.0, 30.0)
    with tempfile.TemporaryDirectory() as tmp:
        for name in INTEGRATORS:
            run_native(scene, name, Path(tmp) / name, progress=False)
        paper_cell("paper-A", 0.5, 10.0, strain=0.05)


def check_workers(workers) -> None:
    """A one-line ValueError unless ``workers`` is None (one per core) or an
    integer in [0, config.MAX_WORKERS] (0: in this process, no Dask)."""
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or not 0 <= workers <= config.MAX_WORKERS):
        raise ValueError(f"workers = {workers!r}: must be an integer in [0, {config.MAX_WORKERS}] "
                         "(0: in this process, no Dask)")


def execute(specs: list[RunSpec], cache: str | Path, *, scheduler: str | None = None, workers: int | None = None,
            progress: bool = True) -> list[Outcome]:
    """Run every spec (cached ones are not recomputed); outcomes in spec order.

    Specs with the same run key (two backend names for one configuration)
    are run once; each gets that run's outcome.  ``workers``: local worker
    processes (default one per core), 0 to run in this process."""
    check_workers(workers)
    cache = Path(cache)
    cache.mkdir(parents=True, exist_ok=True)
    outcomes: list[Outcome | None] = []
    todo = []
    keyed = []
    first: dict[str, int] = {}  # run key -> index of the spec that runs it
    for i, s in enumerate(specs):
        try:
            k = s.key()
        except ValueError as e:
            keyed.append((s, ""))
            outcomes.append(Outcome(s, "", cache, "failed", f"refused before running: {e}"))
            continue
        keyed.append((s, k))
        if entry_ok(cache / k, k, s.backend.code):
            outcomes.append(Outcome(s, k, cache / k, "cached"))
        else:
            outcomes.append(None)
            if k not in first:
                first[k] = i
                todo.append((i, s))
    if todo and workers == 0:
        for i, s in todo:
            outcomes[i] = run_one(s, str(cache))
    elif todo:
        warm_up()
        from dask.distributed import Client, LocalCluster, as_completed
        from tqdm import tqdm

        address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")
        if address:
            client, cluster = Client(address), None
        else:
            n = workers or os.cpu_count() or 1
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                   silence_logs=logging.CRITICAL)  # no shutdown-race tracebacks
            client = Client(cluster)
        try:
            # one kernel thread per task: the workers already fill the cores
            futures = {client.submit(run_one, s, str(cache), 1, pure=False): i for i, s in todo}
            # disable=None: a bar on a terminal, quiet in a CI log
            bar = tqdm(total=len(futures), unit="run", disable=None if progress else True, desc="campaign")
            for fut in as_completed(futures):
                i = futures[fut]
                try:
                    outcomes[i] = fut.result()
                except Exception as e:  # a worker died (killed, out of memory)
                    s, k = keyed[i]
                    outcomes[i] = Outcome(s, k, cache / k, "failed", f"worker lost: {type(e).__name__}: {e}")
                bar.update(1)
                bar.set_postfix_str(outcomes[i].spec.label()[:40])
            bar.close()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    for i, o in enumerate(outcomes):
        if o is None:  # a duplicate key: the outcome of the spec that ran it, under this spec
            o0 = outcomes[first[keyed[i][1]]]
            outcomes[i] = Outcome(specs[i], o0.key, o0.path, o0.status, o0.reason, o0.wall_s)
    return outcomes  # type: ignore[return-value]
