"""dgem/__init__.py: numba's on-disk cache of the kernels (keyed by the package's
sources, the thread pool started at import).
"""
from __future__ import annotations

import os


def test_a_kernel_compiled_over_cached_parallel_kernels_runs_from_the_cache(tmp_path):
    """numba 0.68 does not record, in a kernel compiled where the parallel
    kernels it calls were loaded from the cache, that loading it must start
    the thread pool: in a later process its first parallel region crashed
    (builders._relax over neighbours._build).  dgem starts the pool at
    import (docs/architecture.md, "Threads").  Three processes on a fresh
    cache: the build alone, a paper cell (which compiles _relax over the
    cached build), and the paper cell again (which loads _relax)."""
    import subprocess
    import sys

    env = dict(os.environ, DGEM_NUMBA_CACHE=str(tmp_path))
    build = ("import numpy as np; from dgem.neighbours import pairs_within; "
             "print(len(pairs_within(np.arange(6.0) * 0.01, np.zeros(6), np.full(6, 0.006), np.zeros(6, int), 0.0)[0]))")
    cell = ("from dgem import builders; "
            "print(builders.paper_cell('paper-A', 0.7, 10.0, strain=0.03, seed=3, sample_strain=0.01).particles.n)")
    for code, out in ((build, "5"), (cell, "52"), (cell, "52")):
        proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, (code, proc.returncode, proc.stderr[-3000:])
        assert proc.stdout.split() == [out]
