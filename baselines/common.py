"""What the LAMMPS and LIGGGHTS backends share: errors, the in-engine sample
block (its deck text and its parsing), dump reading, and raw quantities.

Every engine run reduces in-engine every step (row forces, Reynolds sums,
kinetic energies, contact counts), averages over each sample interval with
``fix ave/time`` and prints the averages in the thermo table with full
precision (``%.17g``).  The reader turns that table into the same per-sample
raw quantities as a native run (:data:`dgem.observables.RAW_FIELDS`), so that
one function (:func:`dgem.observables.series_row`) computes every observable
for every backend.
"""
from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dgem.scene import Scene, name_error


class EngineError(RuntimeError):
    """An engine failed or refused the scene; the message names the engine and
    the cause, and the engine's log is kept in the run folder."""


class EngineUnavailable(EngineError):
    """The engine is not installed on this machine."""


class CannotExpress(EngineError):
    """The scene uses a feature the engine cannot express."""


def num(v: float) -> str:
    """A float as the engines read it back exactly (shortest round-trip repr)."""
    return repr(float(v))


# --------------------------------------------------------------------------
# The sample block: per-step reductions averaged in-engine per sample
# --------------------------------------------------------------------------
#: (thermo column, meaning) of the averaged per-step values, in order
AVERAGED = (
    ("f_samp[1]", "x force on the lower row"),
    ("f_samp[2]", "y force on the lower row"),
    ("f_samp[3]", "x force on the upper row"),
    ("f_samp[4]", "y force on the upper row"),
    ("f_samp[5]", "sum m (vx - gammadot y) vy"),
    ("f_samp[6]", "sum m vx vy"),
    ("f_samp[7]", "translational kinetic energy"),
    ("f_samp[8]", "rotational kinetic energy"),
    ("f_samp[9]", "sum of interior contact counts"),
)
#: instantaneous values at the sample's last step
END = ("c_ke", "c_erot", "v_px", "v_py", "c_gxy")
#: the last column: the sample's extreme of the per-step contact guard (its
#: minimum or its maximum, see :func:`guard_block`)
GUARD_COLUMNS = ("f_guard[3]", "f_guard[4]")


def guard_block(every: int, per_pair: str, reduce: str, extreme: int) -> tuple[str, str]:
    """Deck text of the per-step contact guard: a per-pair quantity
    (``per_pair``: the compute's style and arguments) reduced over the pairs
    every step (``reduce``: "min" or "max" and the column), and its extreme
    over each sample by ``fix ave/histo`` (entry ``extreme``: 3 the minimum,
    4 the maximum of the values it saw; the thermo column of
    :data:`GUARD_COLUMNS`).  An empty pair list reduces to +-1e20.  What the
    value bounds is in docs/engines.md.  Returns (deck text, column)."""
    return (f"compute         gpair all {per_pair}\n"
            f"compute         gred all reduce {reduce}\n"
            f"fix             guard all ave/histo 1 {every} {every} 0.0 1.0 1 c_gred mode scalar\n",
            GUARD_COLUMNS[extreme - 3])


def sample_block(scene: Scene, every: int, ramp: bool, guard: tuple[str, str]) -> str:
    """Deck text of the in-engine reductions and the sample thermo table.

    Requires groups ``lower``, ``upper`` and ``interior``.  Only built-in
    computes run every step (atom-style variables evaluated every step made
    LAMMPS 7x slower): row forces by ``compute reduce``; kinetic energies by
    ``compute ke`` and ``compute erotate/sphere`` (sphere inertia 0.4 m r^2,
    eq. 25); ``sum m vx vy`` as the xy entry of the ``compute temp`` tensor
    and ``sum m (vx - gammadot y) vy`` as that of ``compute temp/ramp``, which
    subtracts the imposed profile ``vx = gammadot y`` (eq. 49); LIGGGHTS has
    no temp/ramp (``ramp`` False), so there it is ``sum m vx vy - gammadot
    sum m y vy`` with one atom variable for ``m y vy``.  Contacts are
    counted over all atoms and reduced over the interior: LIGGGHTS'
    contact/atom skips a pair whose first atom is outside the compute's
    group, which would lose disc-row contacts listed from the row.  The
    interior's ``sum m y vx`` (observables ``moment_xy``), by an atom
    variable, is evaluated at each sample's last step only (a thermo value,
    not a per-step one).  ``guard``: the engine's :func:`guard_block`.
    """
    cols = " ".join([c for c, _ in AVERAGED] + list(END) + [guard[1]])
    rate = scene.boundary.rate
    if not (scene.n_boundary and rate != 0.0):  # no imposed profile: the fluctuation is the velocity
        profile, rs = "", "c_T[4]"
    elif ramp:
        h2, vu = 0.5 * scene.boundary.height, scene.wall_speed
        profile = f"compute         Tr interior temp/ramp vx {num(-vu)} {num(vu)} y {num(-h2)} {num(h2)} units box\n"
        rs = "c_Tr[4]"
    else:
        profile = ("variable        myvy atom mass*y*vy\n"
                   "compute         myvy interior reduce sum v_myvy\n"
                   f"variable        rs equal c_T[4]-{num(rate)}*c_myvy\n")
        rs = "v_rs"
    return f"""\
# per-step reductions (dgem-harness docs/physics.md), averaged over each sample in-engine
compute         fL lower reduce sum fx fy
compute         fU upper reduce sum fx fy
compute         ke interior ke
compute         erot interior erotate/sphere
compute         T interior temp
{profile}compute         cc all contact/atom
compute         ccs interior reduce sum c_cc
fix             samp all ave/time 1 {every} {every} c_fL[1] c_fL[2] c_fU[1] c_fU[2] {rs} c_T[4] c_ke c_erot c_ccs
{guard[0]}variable        px equal vcm(interior,x)*mass(interior)
variable        py equal vcm(interior,y)*mass(interior)
variable        gxy atom mass*y*vx
compute         gxy interior reduce sum v_gxy
thermo          {every}
thermo_style    custom step {cols}
thermo_modify   norm no lost error format float %.17g
"""


def mass_check(density: float) -> str:
    """Deck text that stops the engine (exit 3) unless every mass is the
    sphere mass 4/3 pi r^3 rho of eq. 24 to 1e-12.  Its zero-step run
    integrates nothing and updates no history."""
    return f"""\
# sphere masses (eq. 24), checked after reading
compute         rad all property/atom radius
variable        merr atom abs(mass-4.0*PI/3.0*c_rad*c_rad*c_rad*{num(density)})/mass
compute         merr all reduce max v_merr
thermo_style    custom step c_merr
run             0
variable        mcheck equal c_merr
if "${{mcheck}} > 1e-12" then "print 'DGEM-HARNESS: MASS CHECK FAILED ${{mcheck}}'" "quit 3"
print           "DGEM-HARNESS: MASS CHECK OK ${{mcheck}}"
uncompute       merr
"""


_LOOP = re.compile(r"^Loop time of ([0-9.eE+-]+) on \d+ procs? for (\d+) steps")


@dataclass
class Thermo:
    """The sample table of a finished engine run."""

    steps: np.ndarray  # (S,) step numbers
    values: np.ndarray  # (S, len(AVERAGED) + len(END) + 1): the guard last
    loop_s: float  # engine's own run time (s)
    version: str


def read_loop_time(log: str | Path) -> tuple[float, int]:
    """The engine's own "Loop time" (s) and step count of the last ``run`` in a log."""
    found = None
    for line in Path(log).read_text(errors="replace").splitlines():
        m = _LOOP.match(line.strip())
        if m:
            found = (float(m.group(1)), int(m.group(2)))
    if found is None:
        raise ValueError(f"{log}: no loop time found")
    return found


def read_thermo(log: str | Path) -> Thermo:
    """Parse the thermo table of the sample block from an engine log."""
    lines = Path(log).read_text(errors="replace").splitlines()
    version = lines[0].strip() if lines else ""
    # LIGGGHTS prints the header without the f_/c_ prefixes
    bare = lambda w: re.sub(r"^[fcv]_", "", w)  # noqa: E731
    want = [bare(w) for w in ("Step", *[c for c, _ in AVERAGED], *END)]
    guards = [bare(w) for w in GUARD_COLUMNS]
    rows, loop_s, inside = [], math.nan, False
    for line in lines:
        words = line.split()
        if len(words) == len(want) + 1 and [bare(w) for w in words[:-1]] == want and bare(words[-1]) in guards:
            inside = True
            continue
        m = _LOOP.match(line.strip())
        if m:
            loop_s = float(m.group(1))
            inside = False
            continue
        if inside and len(words) == len(want) + 1:
            try:
                rows.append([float(w) for w in words])
            except ValueError:
                inside = False
    if not rows:
        raise ValueError(f"{log}: no sample table found")
    a = np.array(rows)
    return Thermo(a[:, 0].astype(np.int64), a[:, 1:], loop_s, version)


def raw_samples(scene: Scene, th: Thermo, every: int, dt: float) -> tuple[list[int], list[dict]]:
    """Per-sample raw quantities (``RAW_FIELDS``) from an engine's sample table.

    Forces on the interior by a row are minus the forces on the row.  Work and
    impulse accumulate by the rectangle rule over the sample means; the
    engines report no elastic energy or dissipation, so those are NaN.
    """
    vu = scene.wall_speed
    work = jx = jy = 0.0
    steps, out = [], []
    nan = math.nan
    for step, v in zip(th.steps, th.values):
        if step <= 0 or step % every:
            continue  # set-up line, or the run's last line off the sample grid
        n = float(every)
        fxl, fyl, fxu, fyu = (-n * v[k] for k in range(4))
        work += dt * (vu * fxu - vu * fxl)
        jx += dt * (fxu + fxl)
        jy += dt * (fyu + fyl)
        out.append({
            "steps": n, "fxu": fxu, "fxl": fxl, "fyu": fyu, "fyl": fyl,
            "rs": n * v[4], "rst": n * v[5], "kt_sum": n * v[6], "kr_sum": n * v[7], "contact_ends": n * v[8],
            "ke_trans": v[9], "ke_rot": v[10], "px": v[11], "py": v[12], "moment_xy": v[13], "virial_xy": nan,
            "work": work, "elastic": nan, "diss_viscous": nan, "diss_friction": nan, "ke0": nan, "elastic0": nan,
            "impulse_x": jx, "impulse_y": jy, "overlap_max": nan, "its": n, "itmax": 1.0, "unconv": 0.0,
            "resmax": 0.0, "stale": nan, "matvecs": 0.0, "frozen": 0.0, "guard": v[14],
        })
        steps.append(int(step))
    return steps, out


# --------------------------------------------------------------------------
# Dumps
# --------------------------------------------------------------------------
DUMP_COLUMNS = ("id", "type", "x", "y", "z", "vx", "vy", "vz", "omegaz", "radius", "mass")


DUMP_FORMAT = " ".join(["%d", "%d"] + ["%.17g"] * (len(DUMP_COLUMNS) - 2))


def dump_commands(name: str, every: int, path: str, format_kw: str) -> str:
    """A full-precision ``dump custom`` sorted by id.  ``format_kw`` is how the
    engine's dump_modify takes a whole-line format: "format line" (LAMMPS
    since 2016) or "format" (LIGGGHTS 3.8)."""
    return (f"dump            {name} all custom {every} {path} {' '.join(DUMP_COLUMNS)}\n"
            f'dump_modify     {name} sort id {format_kw} "{DUMP_FORMAT}"\n')


@dataclass
class Frames:
    """Per-particle frames of a dump, ordered by atom id: arrays (F, N)."""

    step: np.ndarray
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    omega: np.ndarray
    radius: np.ndarray
    mass: np.ndarray


def read_dump(path: str | Path) -> Frames:
    """Read a ``dump custom`` with MDAnalysis.

    MDAnalysis keeps positions and velocities in float32 and shifts positions
    to the box origin; reading the columns as ``additional_columns`` gives the
    engine's own float64 values, unshifted.  Its frame time is the step
    number (a default dt of 1), so times are ``step * dt`` computed by the
    caller.
    """
    import MDAnalysis as mda

    cols = ["x", "y", "vx", "vy", "omegaz", "radius", "mass"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u = mda.Universe(str(path), format="LAMMPSDUMP", additional_columns=cols,
                         lammps_coordinate_convention="unscaled")
        order = np.argsort(u.atoms.ids)
        data = {c: [] for c in cols}
        steps = []
        for ts in u.trajectory:
            steps.append(int(ts.data["step"]))
            for c in cols:
                data[c].append(np.asarray(ts.data[c], dtype=np.float64)[order])
    a = {c: np.array(v) for c, v in data.items()}
    return Frames(np.array(steps), a["x"], a["y"], a["vx"], a["vy"], a["omegaz"], a["radius"], a["mass"])


def deck_name(scene: Scene) -> str:
    """The scene's name as a deck may carry it, checked again here (a Scene
    can be made without validation): text from a scene never reaches an
    engine unchecked."""
    why = name_error(scene.name)
    if why:
        raise CannotExpress(f"{why} (refused before it reaches an engine deck)")
    return scene.name


def data_text(scene: Scene, *, zhalf: float, atoms_header: str, version: str) -> str:
    """A data file: the box of :func:`box`, three atom types, Atoms and Velocities."""
    (x0, x1), (y0, y1), (z0, z1) = box(scene, zhalf)
    atoms, vel = data_atoms(scene)
    return "\n".join([
        f"dgem-harness {version}: {deck_name(scene)}", "",
        f"{len(atoms)} atoms", "3 atom types", "",
        f"{num(x0)} {num(x1)} xlo xhi", f"{num(y0)} {num(y1)} ylo yhi", f"{num(z0)} {num(z1)} zlo zhi", "",
        atoms_header, "", *atoms, "", "Velocities", "", *vel, ""])


def replay_dump(windows: list[tuple[int, int]], format_kw: str) -> str:
    """Deck text of a dump at every step in each of ``windows`` ((first, last)
    step, sorted, disjoint) and at no other step, for an exact replay of
    the guard (docs/engines.md).  ``dump_modify every v_`` asks for the next
    dump step: the next step inside a window, else the next window's first."""
    s = "step"
    inside = "+".join(f"({s}+1>={a})*({s}+1<={b})" for a, b in windows)
    nxt = "+".join(f"({s}>={prev})*({s}<{a})*{a}" for prev, (a, _) in zip([-1] + [b for _, b in windows], windows))
    big = windows[-1][1] + 10 ** 9  # after the last window: never again
    return (f'variable        replay equal "({inside})*({s}+1)+(1-({inside}))*(({nxt})+({s}>={windows[-1][1]})*{big})"\n'
            f"{dump_commands('replay', 1, 'replay.lammpstrj', format_kw)}"
            f"dump_modify     replay every v_replay\n")


def run_block(scene: Scene, *, steps: int, every: int, dump_every: int, format_kw: str, ramp: bool,
              guard: tuple[str, str],
              replay: list[tuple[int, int]] | None = None, reductions: bool = True) -> str:
    """The deck's tail: sample block, optional trajectory dump, the initial and
    final states around the one ``run`` (``format_kw`` as in :func:`dump_commands`,
    ``ramp`` and ``guard`` as in :func:`sample_block`; ``replay``: the
    windows of :func:`replay_dump`).  ``reductions`` False: the bare deck of
    ``make bench``'s throughput, with no per-step reduction, guard or sample
    table (a thermo line at the start and the end only): the engine's own
    speed, read from its loop time (:func:`read_loop_time`)."""
    dump = dump_commands("traj", dump_every, "traj.lammpstrj", format_kw) if dump_every else ""
    if replay:
        dump += replay_dump(replay, format_kw)
    state = f'id type x y z vx vy vz omegaz radius mass modify sort id {format_kw} "{DUMP_FORMAT}"'
    sample = (sample_block(scene, every, ramp, guard) if reductions else
              f"# bare deck: no per-step reductions (make bench's engine throughput)\n"
              f"thermo          {steps}\nthermo_style    custom step\n")
    return (f"{sample}{dump}"
            f"write_dump      all custom initial.lammpstrj {state}\n"
            f"run             {steps}\n"
            f"write_dump      all custom final.lammpstrj {state}\n")


def data_atoms(scene: Scene) -> tuple[list[str], list[str]]:
    """Atoms (id type diameter density x y z) and Velocities lines of a data file.

    Types: 1 interior, 2 lower row, 3 upper row.  x is wrapped into [0, L).
    """
    p = scene.particles.arrays()
    L = scene.domain.length
    x = np.mod(p["x"], L) if L > 0 else p["x"]
    types = np.where(p["wall"] == 0, 1, np.where(p["wall"] < 0, 2, 3))
    rho = scene.material.density
    atoms = [f"{k + 1} {types[k]} {num(p['d'][k])} {num(rho)} {num(x[k])} {num(p['y'][k])} 0.0"
             for k in range(len(x))]
    vel = [f"{k + 1} {num(p['vx'][k])} {num(p['vy'][k])} 0.0 0.0 0.0 {num(p['omega'][k])}" for k in range(len(x))]
    return atoms, vel


def in_plane_boundary(scene: Scene) -> str:
    """The x and y boundary styles: periodic x for a periodic scene, fixed y
    just outside the rows of a sheared cell, and otherwise shrink-wrapped
    (``m``: the box follows the discs, with :func:`box` as its minimum, so
    no free disc is lost)."""
    return f"{'p' if scene.domain.periodic else 'm'} {'f' if scene.n_boundary else 'm'}"


def box(scene: Scene, zhalf: float) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
    """Simulation box: [0, L) in x for periodic scenes, the rows plus a margin
    in y; free scenes get a generous box around the discs (shrink-wrapped)."""
    p = scene.particles.arrays()
    r = 0.5 * p["d"]
    if scene.domain.periodic:
        xb = (0.0, scene.domain.length)
    else:
        xb = (float((p["x"] - r).min() - 4 * r.max()), float((p["x"] + r).max() + 4 * r.max()))
    if (p["wall"] != 0).any():
        h, db = scene.boundary.height, float(p["d"][p["wall"] != 0].max())
        yb = (-0.5 * h - db, 0.5 * h + db)
    else:
        yb = (float((p["y"] - r).min() - 4 * r.max()), float((p["y"] + r).max() + 4 * r.max()))
    return xb, yb, (-zhalf, zhalf)
