"""baselines/common.py: the readers of engine output, on logs and dumps the
real engines wrote (tests/golden/*-two-discs.log and .lammpstrj: LAMMPS 22
Jul 2025 and LIGGGHTS 3.8.0, an oblique two-disc impact with a spin,
dt 2e-6 s, 80 steps sampled every 10), each against a plain transcription
of the file; a number written into a deck reads back exactly."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from baselines.common import AVERAGED, END, num, read_dump, read_loop_time, read_thermo

GOLDEN = Path(__file__).parent / "golden"
ENGINES = ("lammps", "liggghts")
VERSION = {"lammps": "LAMMPS (22 Jul 2025", "liggghts": "LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0"}


def _table(log):
    """The last thermo table by hand: the rows after the last header line
    that starts with Step, up to its Loop time line."""
    lines = log.read_text().splitlines()
    start = max(k for k, line in enumerate(lines) if line.split()[:1] == ["Step"])
    rows = []
    for line in lines[start + 1:]:
        if line.startswith("Loop time of"):
            return np.array(rows), float(line.split()[3]), int(line.split()[8])
        rows.append([float(w) for w in line.split()])
    raise AssertionError("no loop time")


@pytest.mark.parametrize("name", ENGINES)
def test_the_thermo_table_is_read_as_written(name):
    log = GOLDEN / f"{name}-two-discs.log"
    got = read_thermo(log)
    rows, loop_s, steps = _table(log)
    assert got.version.startswith(VERSION[name])
    np.testing.assert_array_equal(got.steps, np.arange(0, 81, 10))
    assert got.values.shape == (9, len(AVERAGED) + len(END) + 1)
    np.testing.assert_array_equal(np.c_[got.steps, got.values], rows)
    assert got.loop_s == loop_s and read_loop_time(log) == (loop_s, steps) and steps == 80
    assert (got.values[1:, len(AVERAGED) - 1] > 0).any()  # contacts counted: the fixture holds the impact


@pytest.mark.parametrize("name", ENGINES)
def test_the_dump_is_read_as_written(name):
    path = GOLDEN / f"{name}-two-discs.lammpstrj"
    frames = read_dump(path)
    lines = path.read_text().splitlines()
    heads = [k for k, line in enumerate(lines) if line.startswith("ITEM: ATOMS")]
    columns = lines[heads[0]].split()[2:]
    want = {c: [] for c in columns}
    for k in heads:
        atoms = sorted((line.split() for line in lines[k + 1:k + 3]), key=lambda w: int(w[columns.index("id")]))
        for c in columns:
            want[c].append([float(w[columns.index(c)]) for w in atoms])
    steps = [int(lines[k + 1]) for k, line in enumerate(lines) if line == "ITEM: TIMESTEP"]
    np.testing.assert_array_equal(frames.step, steps)
    for field, column in (("x", "x"), ("y", "y"), ("vx", "vx"), ("vy", "vy"), ("omega", "omegaz"),
                          ("radius", "radius"), ("mass", "mass")):
        np.testing.assert_array_equal(getattr(frames, field), np.array(want[column]), err_msg=field)
    assert len(steps) == 9 and np.abs(np.diff(frames.vx[:, 0])).max() > 0  # the impact changes the velocities


def test_a_log_without_its_table_or_loop_time_is_refused(tmp_path):
    text = (GOLDEN / "lammps-two-discs.log").read_text()
    cut = tmp_path / "cut.log"
    cut.write_text(text[:text.index("f_samp[1]")])
    with pytest.raises(ValueError, match=r"cut.log: no sample table found"):
        read_thermo(cut)
    bare = tmp_path / "bare.log"
    bare.write_text("\n".join(line for line in text.splitlines() if not line.startswith("Loop time")))
    with pytest.raises(ValueError, match=r"bare.log: no loop time found"):
        read_loop_time(bare)


def test_a_number_in_a_deck_reads_back_exactly():
    rng = np.random.default_rng(2)
    values = [0.0, -0.0, 5e-324, 2.2250738585072014e-308, 1e300, math.pi, 1e-5, 0.1 + 0.2,
              *rng.normal(size=200) * 10.0 ** rng.integers(-12, 12, 200)]
    for v in values:
        assert float(num(v)) == v and math.copysign(1.0, float(num(v))) == math.copysign(1.0, v)
