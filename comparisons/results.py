"""``docs/results.md``: the measured results, written from ``make bench``'s
and ``make stress``'s own output, never by hand.

``run_bench`` and ``run_stress`` end by writing ``provenance.json`` into
their output folder (the command, the profile, the date and the machine):
written last, it marks the folder's tables as complete.  The page has one
section per command, between marker comments; each command rewrites its
own section from its folder's CSVs and leaves the other one as it was, so
``make bench`` and ``make stress`` can run at different times.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import re
from pathlib import Path

import pandas as pd

from dgem.io import atomic_write_json, atomic_write_text
from dgem.run import versions

PROVENANCE = "provenance.json"
SECTIONS = ("bench", "stress")

HEAD = """# Measured results

Written by `dgem bench --page` and `dgem stress --page` (`make bench`, `make
stress`) from their own CSVs; do not edit by hand. Each section names the
machine, the date and the profile it was measured with. Speed is only ever
compared within one section: every cost there was measured serially in one
process, side by side. What the numbers mean is in `comparisons/bench.py`
and `comparisons/stress.py` (module docstrings) and in docs/physics.md.
"""


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> dict:
    """What a measurement ran on: CPU model, core count, OS, the load average
    over the last minute (other work on the machine slows every timing),
    Python and the project's numerical packages."""
    return {"cpu": _cpu_model(), "cores": os.cpu_count() or 1, "system": platform.platform(),
            "load_1min": round(os.getloadavg()[0], 2), **versions()}


def write_provenance(out: str | Path, command: str, profile: str, seconds: float) -> Path:
    """``out``/provenance.json: written last by ``command`` (bench or stress)."""
    return atomic_write_json(Path(out) / PROVENANCE, {
        "command": command, "profile": profile, "seconds": round(float(seconds), 1),
        "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "machine": machine()})


def _cell(v) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return ""
        return f"{v:.4g}"
    return str(v).replace("|", "/").replace("\n", " ")


def markdown_table(frame: pd.DataFrame, columns: list[str] | None = None) -> list[str]:
    """Rows of a Markdown table of ``frame`` (floats to 4 significant
    digits, NaN as an empty cell)."""
    columns = [c for c in (columns or list(frame.columns)) if c in frame.columns]
    rows = [" | ".join(columns), " | ".join("---" for _ in columns)]
    rows += [" | ".join(_cell(v) for v in r) for r in frame[columns].itertuples(index=False)]
    return ["| " + r + " |" for r in rows]


def _provenance_line(p: dict) -> str:
    m = p["machine"]
    return (f"Profile `{p['profile']}`, {p['date']}, {p['seconds']:.0f} s; {m['cpu']}, {m['cores']} cores, "
            f"load average {m['load_1min']:g} at the end; {m['system']}; Python {m['python']}, numpy {m['numpy']}, numba {m['numba']}, "
            f"dgem-harness {m['dgem']}.")


def _read(folder: Path, name: str) -> pd.DataFrame | None:
    path = folder / f"{name}.csv"
    if not path.exists() or path.stat().st_size == 0:
        return None
    try:
        return pd.read_csv(path)
    except pd.errors.EmptyDataError:
        return None


def bench_section(folder: str | Path) -> list[str]:
    """The bench's tables, from ``folder`` (``dgem bench --out``)."""
    folder = Path(folder)
    p = json.loads((folder / PROVENANCE).read_text())
    out = ["## make bench", "", _provenance_line(p), ""]
    parts = (
        ("summary", "Cheapest configuration per target error (`summary.csv`): for each problem and "
                    "target, each method's cheapest dt reaching it and its cost relative to LAMMPS's cheapest.",
         None),
        ("throughput", "Throughput (`throughput.csv`, section (d)): ns per particle-step on one kernel thread "
                       "unless `threads` says otherwise.", None),
        ("specialised", "Specialised kernels against the general one (`specialised.csv`, section (e)): "
                        "medians and bests of interleaved repeats.", None),
        ("threads", "Thread scaling of native Verlet (`threads.csv`, section (f)): interleaved repeats on one "
                    "thread and on every core.", None),
    )
    for name, text, columns in parts:
        frame = _read(folder, name)
        out += [f"### {name}", "", text, ""]
        out += (markdown_table(frame, columns) if frame is not None and len(frame) else ["(no rows)"]) + [""]
    return out


def stress_section(folder: str | Path) -> list[str]:
    """The stress test's pass/fail table, from ``folder`` (``dgem stress --out``)."""
    folder = Path(folder)
    p = json.loads((folder / PROVENANCE).read_text())
    frame = _read(folder, "table")
    out = ["## make stress", "", _provenance_line(p), "",
           "Largest stable dt per method and scene against theory, grazing impacts, and the energy ledger's "
           "drift over a long run (`table.csv`; the bisections in `stability.csv`).", ""]
    if frame is not None and len(frame):
        frame = frame.assign(**{"pass": frame["pass"].map(lambda v: "pass" if bool(v) else "FAIL")})
    out += (markdown_table(frame, ["test", "method", "pass", "numbers"]) if frame is not None and len(frame)
            else ["(no rows)"]) + [""]
    return out


def _marker(name: str, end: bool = False) -> str:
    return f"<!-- {'/' if end else ''}{name}: generated -->"


def update_page(page: str | Path, section: str, folder: str | Path) -> Path:
    """Rewrite ``section`` (bench or stress) of the results page ``page``
    from ``folder``, keeping the other section as it stands.  Refuses a
    folder without provenance.json (a run that did not finish)."""
    if section not in SECTIONS:
        raise ValueError(f"section = {section!r}: allowed {', '.join(SECTIONS)}")
    folder = Path(folder)
    if not (folder / PROVENANCE).exists():
        raise ValueError(f"{folder}: no {PROVENANCE}, so its {section} did not finish")
    page = Path(page)
    old = page.read_text() if page.exists() else ""
    blocks = {}
    for name in SECTIONS:
        m = re.search(re.escape(_marker(name)) + r"\n(.*?)" + re.escape(_marker(name, True)), old, re.S)
        blocks[name] = m.group(1) if m else f"## make {name}\n\nNot run yet.\n"
    lines = bench_section(folder) if section == "bench" else stress_section(folder)
    blocks[section] = "\n".join(lines).rstrip("\n") + "\n"
    text = HEAD + "".join(f"\n{_marker(n)}\n{blocks[n]}{_marker(n, True)}\n" for n in SECTIONS)
    page.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write_text(page, text)
