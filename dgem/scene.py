"""Scenes: a validated, frozen description of one simulation, with TOML I/O.

A scene holds everything every backend needs to run the same experiment:
material, contact law, periodic domain, the explicit initial state of every
disc (interior and boundary), the boundary rows' motion, the run length, the
sampling interval and the observables wanted.  Builders (``builders.py``)
make scenes; ``dgem run`` and the engine baselines read them.

Conventions (docs/physics.md): SI units; ``x`` periodic with period
``domain.length`` (0 = free, not periodic); ``y = 0`` is the mid-plane; the
boundary rows are the particles with ``wall = -1`` (lower) and ``+1`` (upper),
moved at ``vx = wall * boundary.rate * boundary.height / 2``: [boundary] is
the one source of their motion, and loading a scene sets their entries in
[particles] from it.

TOML layout (same field names as the dataclasses)::

    [scene]      name, law, observables, build (table: provenance only)
    [material]   density, kn, kt, cn, ct, friction_deg
    [domain]     length
    [boundary]   rate, height
    [run]        duration | strain, dt, sample_interval | sample_strain,
                 stop_at_separation, trajectory_every, until_ci
    [particles]  x, y, d, vx, vy, omega, wall   (arrays, one entry per disc)
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from . import config
from .contact import LAWS
from .neighbours import max_overlap


class SceneError(ValueError):
    """An invalid scene; the message names each bad field and its allowed range."""


@dataclass(frozen=True)
class Material:
    """Contact and bulk parameters (paper Table 1).

    density kg/m^3; kn, kt N/m; cn, ct N s/m; friction_deg degrees.
    """

    density: float = config.DENSITY
    kn: float = config.KN
    kt: float = config.KT
    cn: float = config.CN
    ct: float = config.CT
    friction_deg: float = config.FRICTION_DEG

    @property
    def mu(self) -> float:
        """Friction coefficient tan(phi) (eq. 22)."""
        return math.tan(math.radians(self.friction_deg))


@dataclass(frozen=True)
class Domain:
    """x period ``length`` (m); 0 means no periodicity (free space)."""

    length: float = 0.0

    @property
    def periodic(self) -> bool:
        return self.length > 0.0


@dataclass(frozen=True)
class Boundary:
    """Boundary rows: shear rate (1/s) and centre-line gap ``height`` h (m)."""

    rate: float = 0.0
    height: float = 0.0


@dataclass(frozen=True)
class Run:
    """Run length and sampling.

    The length is given either as ``duration`` (s) or as shear ``strain``
    (gammadot t, needs ``boundary.rate > 0``), exactly one of them non-zero;
    the averaging interval likewise as ``sample_interval`` (s) or
    ``sample_strain``, both 0 meaning one sample per step.  A paper scene
    stores strains, so that editing its rate keeps its strain.
    ``stop_at_separation`` ends the run once every contact made has opened
    again (two-disc tests).  ``dt`` is the default step (s).
    ``trajectory_every``: samples between the frames of the "trajectory"
    observable (the initial state is always a frame).
    ``until_ci`` > 0 makes the length a cap (native methods only): the run
    stops at the first sample at which the steady mean of tau has reached
    this relative 95% half-width with no resolved drift
    (``dgem.stats.precise_enough``; the steady window starts where the
    capped run's would, docs/architecture.md "Adaptive run length").
    """

    duration: float = 0.0
    strain: float = 0.0
    dt: float = config.DT
    sample_interval: float = 0.0
    sample_strain: float = 0.0
    stop_at_separation: bool = False
    trajectory_every: int = 1
    until_ci: float = 0.0


@dataclass(frozen=True)
class Particles:
    """Initial state of every disc, shape (N,) each.

    x, y m; d diameter m; vx, vy m/s; omega rad/s (counter-clockwise);
    wall -1 lower row, 0 interior, +1 upper row.
    """

    x: tuple[float, ...]
    y: tuple[float, ...]
    d: tuple[float, ...]
    vx: tuple[float, ...]
    vy: tuple[float, ...]
    omega: tuple[float, ...]
    wall: tuple[int, ...]

    @property
    def n(self) -> int:
        return len(self.x)

    def arrays(self) -> dict[str, np.ndarray]:
        """Fresh NumPy copies (float64; ``wall`` int64)."""
        out = {k: np.array(getattr(self, k), dtype=np.float64) for k in ("x", "y", "d", "vx", "vy", "omega")}
        out["wall"] = np.array(self.wall, dtype=np.int64)
        return out

    @classmethod
    def from_arrays(cls, **a: Any) -> "Particles":
        f = lambda k: tuple(float(v) for v in np.asarray(a[k], dtype=np.float64))  # noqa: E731
        return cls(x=f("x"), y=f("y"), d=f("d"), vx=f("vx"), vy=f("vy"), omega=f("omega"),
                   wall=tuple(int(v) for v in np.asarray(a["wall"])))


@dataclass(frozen=True)
class Scene:
    """One complete, frozen simulation description (see module docstring)."""

    name: str
    particles: Particles
    law: str = config.DEFAULT_LAW
    material: Material = field(default_factory=Material)
    domain: Domain = field(default_factory=Domain)
    boundary: Boundary = field(default_factory=Boundary)
    run: Run = field(default_factory=Run)
    observables: tuple[str, ...] = config.DEFAULT_OBSERVABLES
    #: provenance (builder name and its arguments); informative only
    build: tuple[tuple[str, Any], ...] = ()

    # ---- derived quantities (docs/physics.md) -------------------------
    @property
    def n_interior(self) -> int:
        return sum(1 for w in self.particles.wall if w == 0)

    @property
    def n_boundary(self) -> int:
        return self.particles.n - self.n_interior

    @property
    def wall_speed(self) -> float:
        """Speed of the upper row (m/s); the lower row moves at minus this."""
        return 0.5 * self.boundary.rate * self.boundary.height

    @property
    def duration(self) -> float:
        """Run length in seconds."""
        r = self.run
        return r.duration if r.duration > 0 else r.strain / self.boundary.rate

    @property
    def sample_interval(self) -> float:
        """Averaging interval in seconds; 0 = every step."""
        r = self.run
        return r.sample_interval if r.sample_interval > 0 else (
            r.sample_strain / self.boundary.rate if r.sample_strain > 0 else 0.0)

    @property
    def region_area(self) -> float:
        """V = L (h - d_b) (m^2): band between the rows' inner tangent lines.

        Returns the bounding area of the interior discs for scenes without rows.
        """
        p = self.particles.arrays()
        wall = p["wall"] != 0
        if wall.any() and self.domain.periodic:
            d_b = float(p["d"][wall].max())
            return self.domain.length * (self.boundary.height - d_b)
        r = 0.5 * p["d"]
        span = lambda c: float((c + r).max() - (c - r).min())  # noqa: E731
        return span(p["x"]) * span(p["y"])

    @property
    def packing(self) -> float:
        """Interior disc area / V."""
        p = self.particles.arrays()
        d = p["d"][p["wall"] == 0]
        return float(np.pi / 4.0 * np.sum(d * d) / self.region_area)

    # ---- I/O ---------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "scene": {"name": self.name, "law": self.law, "observables": list(self.observables),
                      "build": dict(self.build)},
            "material": dataclasses.asdict(self.material),
            "domain": dataclasses.asdict(self.domain),
            "boundary": dataclasses.asdict(self.boundary),
            "run": dataclasses.asdict(self.run),
            "particles": {k: list(getattr(self.particles, k)) for k in
                          ("x", "y", "d", "vx", "vy", "omega", "wall")},
        }
        return d

    def to_toml(self) -> str:
        return tomli_w.dumps(self.to_dict())

    def replace(self, **sections: Any) -> "Scene":
        """A copy with whole fields or sub-fields replaced, e.g.
        ``replace(run={"dt": 1e-6}, law="lammps")``; the result is validated."""
        kw: dict[str, Any] = {}
        for k, v in sections.items():
            cur = getattr(self, k)
            kw[k] = dataclasses.replace(cur, **v) if isinstance(v, dict) and dataclasses.is_dataclass(cur) else v
        out = dataclasses.replace(self, **kw)
        validate(out)
        return out


# --------------------------------------------------------------------------
# Parsing and validation
# --------------------------------------------------------------------------
_SECTIONS = {"scene", "material", "domain", "boundary", "run", "particles"}
#: fields a scene file must give: each changes the physics, so none is filled
#: in silently (the others are sampling and bookkeeping, defaults documented)
REQUIRED = {"material": ("density", "kn", "kt", "cn", "ct", "friction_deg"), "domain": ("length",),
            "boundary": ("rate", "height"), "run": ("dt",)}


def _section(data: dict, name: str, cls: type, errors: list[str]) -> Any:
    if name not in data and name in REQUIRED:
        errors.append(f"[{name}]: missing (give {', '.join(name + '.' + f for f in REQUIRED[name])})")
        return cls()
    raw = data.get(name, {})
    if not isinstance(raw, dict):
        errors.append(f"[{name}] must be a table")
        return cls()
    known = {f.name: f for f in dataclasses.fields(cls)}
    for k in REQUIRED.get(name, ()):
        if k not in raw:
            errors.append(f"{name}.{k}: missing (no default is assumed; e.g. {getattr(cls(), k)!r})")
    kw = {}
    for k, v in raw.items():
        if k not in known:
            errors.append(f"{name}.{k}: unknown field (allowed: {', '.join(known)})")
            continue
        want = known[k].type
        if want in ("float", float):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                errors.append(f"{name}.{k} = {v!r}: must be a number")
                continue
            v = float(v)
        elif want in ("bool", bool) and not isinstance(v, bool):
            errors.append(f"{name}.{k} = {v!r}: must be true or false")
            continue
        elif want in ("int", int) and (isinstance(v, bool) or not isinstance(v, int)):
            errors.append(f"{name}.{k} = {v!r}: must be an integer")
            continue
        kw[k] = v
    return cls(**kw)


def from_dict(data: dict[str, Any]) -> Scene:
    """Build and validate a scene from its TOML dictionary."""
    errors: list[str] = []
    for k in data:
        if k not in _SECTIONS:
            errors.append(f"[{k}]: unknown section (allowed: {', '.join(sorted(_SECTIONS))})")
    head = data.get("scene", {})
    if not isinstance(head, dict):
        raise SceneError("[scene] must be a table")
    material = _section(data, "material", Material, errors)
    domain = _section(data, "domain", Domain, errors)
    boundary = _section(data, "boundary", Boundary, errors)
    run = _section(data, "run", Run, errors)
    praw = data.get("particles")
    particles = None
    if not isinstance(praw, dict):
        errors.append("[particles]: missing (arrays x, y, d, vx, vy, omega, wall)")
    else:
        cols = ("x", "y", "d", "vx", "vy", "omega", "wall")
        missing = [c for c in cols if c not in praw]
        unknown = [c for c in praw if c not in cols]
        if unknown:
            errors.append(f"particles.{unknown[0]}: unknown field (allowed: {', '.join(cols)})")
        if missing:
            errors.append(f"particles.{missing[0]}: missing (each of {', '.join(cols)} is required)")
        else:
            lens = {c: len(praw[c]) if isinstance(praw[c], list) else -1 for c in cols}
            if any(v < 0 for v in lens.values()):
                bad = [c for c, v in lens.items() if v < 0][0]
                errors.append(f"particles.{bad}: must be an array")
            elif len(set(lens.values())) != 1:
                errors.append(f"particles: arrays differ in length ({lens})")
            elif bad := _non_numeric(praw, cols):
                errors.append(bad)
            else:
                try:
                    particles = Particles.from_arrays(**{c: praw[c] for c in cols})
                except (TypeError, ValueError) as e:
                    errors.append(f"particles: non-numeric entry ({e})")
    for k in head:
        if k not in ("name", "law", "observables", "build"):
            errors.append(f"scene.{k}: unknown field (allowed: name, law, observables, build)")
    build = head.get("build", {})
    if not isinstance(build, dict) or not all(isinstance(v, (str, int, float, bool)) for v in build.values()):
        errors.append(f"scene.build = {build!r}: must be a table of plain values (the builder and its arguments)")
    obs = head.get("observables", list(config.DEFAULT_OBSERVABLES))
    if not isinstance(obs, list) or not all(isinstance(o, str) for o in obs):
        errors.append(f"scene.observables = {obs!r}: must be a list of names ({', '.join(config.OBSERVABLES)})")
    if errors:
        raise SceneError("invalid scene:\n  " + "\n  ".join(errors))
    particles = _prescribe_rows(particles, boundary)
    scene = Scene(
        name=head.get("name", "unnamed"),
        law=head.get("law", config.DEFAULT_LAW),
        material=material, domain=domain, boundary=boundary, run=run,
        particles=particles,
        observables=tuple(obs),
        build=tuple(sorted(build.items())),
    )
    validate(scene)
    return scene


def _non_numeric(praw: dict, cols: tuple[str, ...]) -> str:
    """The first particle entry that is not a plain number ("" when none):
    no strings, booleans or fractional wall flags are coerced."""
    for c in cols:
        for i, v in enumerate(praw[c]):
            if c == "wall":
                if isinstance(v, bool) or not isinstance(v, int):
                    return f"particles.wall[{i}] = {v!r}: must be the integer -1, 0 or 1"
            elif isinstance(v, bool) or not isinstance(v, (int, float)):
                return f"particles.{c}[{i}] = {v!r}: must be a number"
    return ""


def _prescribe_rows(particles: Particles, boundary: Boundary) -> Particles:
    """Set the boundary discs' velocities from [boundary]: vx = wall * rate h / 2,
    vy = omega = 0 (the particle list's entries for them are informative)."""
    p = particles.arrays()
    wall = p["wall"] != 0
    if not wall.any():
        return particles
    p["vx"] = np.where(wall, p["wall"] * 0.5 * boundary.rate * boundary.height, p["vx"])
    p["vy"] = np.where(wall, 0.0, p["vy"])
    p["omega"] = np.where(wall, 0.0, p["omega"])
    return Particles.from_arrays(**p)


def loads(text: str, source: str = "<string>") -> Scene:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"{source}: malformed TOML: {e}") from None
    except RecursionError:  # tomllib recurses per nesting level
        raise SceneError(f"{source}: malformed TOML: arrays or tables nested too deep for a scene") from None
    return from_dict(data)


def load(path: str | Path) -> Scene:
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")  # a byte-order mark, as some editors write, is not content
    except OSError as e:
        raise SceneError(f"scene file {path}: cannot read ({e.strerror})") from None
    except UnicodeDecodeError as e:
        raise SceneError(f"scene file {path}: not UTF-8 text (byte {e.start}); a scene is a TOML file") from None
    return loads(text, str(path))


def save(scene: Scene, path: str | Path) -> None:
    from .io import atomic_write_text

    atomic_write_text(path, scene.to_toml())


def _positive(errors: list[str], name: str, v: float) -> None:
    if not (math.isfinite(v) and v > 0):
        errors.append(f"{name} = {v!r}: must be a finite number > 0")


def _nonneg(errors: list[str], name: str, v: float) -> None:
    if not (math.isfinite(v) and v >= 0):
        errors.append(f"{name} = {v!r}: must be a finite number >= 0")


def name_error(name: Any) -> str:
    """Why ``name`` cannot be a scene's name ("" when it can): it goes into
    engine decks, so one line of printable ASCII, bounded, without the
    characters decks treat specially (``config.SCENE_NAME_FORBIDDEN``)."""
    rule = (f"must be 1-{config.SCENE_NAME_MAX} printable ASCII characters on one line, none of "
            f"{' '.join(config.SCENE_NAME_FORBIDDEN)}")
    if not isinstance(name, str):
        return f"scene.name = {name!r}: {rule}"
    shown = repr(name if len(name) <= 40 else name[:40] + "...")
    if not (1 <= len(name) <= config.SCENE_NAME_MAX) or not all(" " <= c <= "~" for c in name) \
            or any(c in config.SCENE_NAME_FORBIDDEN for c in name):
        return f"scene.name = {shown} ({len(name)} characters): {rule}"
    return ""


def validate(scene: Scene) -> None:
    """Raise :class:`SceneError` naming every invalid field and its allowed range."""
    e: list[str] = []
    if why := name_error(scene.name):
        e.append(why)
    m = scene.material
    _positive(e, "material.density", m.density)
    _positive(e, "material.kn", m.kn)
    _positive(e, "material.kt", m.kt)
    _nonneg(e, "material.cn", m.cn)
    _nonneg(e, "material.ct", m.ct)
    if not (math.isfinite(m.friction_deg) and 0.0 <= m.friction_deg < 90.0):
        e.append(f"material.friction_deg = {m.friction_deg!r}: must be in [0, 90)")
    if scene.law not in LAWS:
        e.append(f"scene.law = {scene.law!r}: unknown contact law (allowed: {', '.join(LAWS)})")
    if not isinstance(scene.observables, tuple) or any(o not in config.OBSERVABLES for o in scene.observables):
        e.append(f"scene.observables = {scene.observables!r}: allowed entries are {', '.join(config.OBSERVABLES)}")
    _nonneg(e, "domain.length", scene.domain.length)
    b = scene.boundary
    if not math.isfinite(b.rate):
        e.append(f"boundary.rate = {b.rate!r}: must be finite")
    _nonneg(e, "boundary.height", b.height)
    r = scene.run
    _nonneg(e, "run.duration", r.duration)
    _nonneg(e, "run.strain", r.strain)
    _positive(e, "run.dt", r.dt)
    _nonneg(e, "run.sample_interval", r.sample_interval)
    _nonneg(e, "run.sample_strain", r.sample_strain)
    if (r.duration > 0) == (r.strain > 0):
        e.append(f"run.duration = {r.duration!r}, run.strain = {r.strain!r}: give exactly one of them (> 0)")
    if r.sample_interval > 0 and r.sample_strain > 0:
        e.append("run.sample_interval, run.sample_strain: give at most one of them")
    if not (math.isfinite(r.until_ci) and 0.0 <= r.until_ci < 1.0):
        e.append(f"run.until_ci = {r.until_ci!r}: must be in [0, 1) (0: run the whole length)")
    elif r.until_ci > 0 and "stress" not in scene.observables:
        e.append(f"run.until_ci = {r.until_ci!r}: stops on tau, which needs the 'stress' observable")
    if not (isinstance(r.trajectory_every, int) and r.trajectory_every >= 1):
        e.append(f"run.trajectory_every = {r.trajectory_every!r}: must be an integer >= 1")
    if (r.strain > 0 or r.sample_strain > 0) and not (math.isfinite(b.rate) and b.rate > 0):
        e.append(f"boundary.rate = {b.rate!r}: must be > 0 when the run is given in strain")
    length = f"run.strain = {r.strain!r}" if r.strain > 0 else f"run.duration = {r.duration!r} s"
    if not e and scene.sample_interval > scene.duration * (1.0 + 1e-12):
        # the builders' rule too (sample_strain in (0, strain]): a sample no longer than the run
        given = ("run.sample_strain", r.sample_strain) if r.sample_strain > 0 else ("run.sample_interval",
                                                                                  r.sample_interval)
        e.append(f"{given[0]} = {given[1]!r}: a sample must not be longer than the run ({length})")
    if not e and not scene.duration / r.dt <= config.MAX_STEPS:  # the run's rule too (dgem.run.resolve), at its dt
        e.append(f"{length}: takes {scene.duration / r.dt:.3g} steps of run.dt = {r.dt!r} s, above the limit "
                 f"of {config.MAX_STEPS:.0e} (config.MAX_STEPS)")
    if e:
        raise SceneError("invalid scene:\n  " + "\n  ".join(e))
    _validate_particles(scene, e)
    if e:
        raise SceneError("invalid scene:\n  " + "\n  ".join(e))


def _validate_particles(scene: Scene, e: list[str]) -> None:
    p = scene.particles.arrays()
    n = len(p["x"])
    if n == 0:
        e.append("particles: at least one disc is required")
        return
    for k in ("x", "y", "vx", "vy", "omega"):
        bad = np.flatnonzero(~np.isfinite(p[k]))
        if bad.size:
            e.append(f"particles.{k}[{bad[0]}] = {float(p[k][bad[0]])!r}: must be finite")
    bad = np.flatnonzero(~(np.isfinite(p["d"]) & (p["d"] > 0)))
    if bad.size:
        e.append(f"particles.d[{bad[0]}] = {float(p['d'][bad[0]])!r}: diameters must be finite and > 0")
    bad = np.flatnonzero(~np.isin(p["wall"], (-1, 0, 1)))
    if bad.size:
        e.append(f"particles.wall[{bad[0]}] = {p['wall'][bad[0]]}: must be -1 (lower row), 0 (interior) or 1 (upper row)")
    if e:
        return
    wall = p["wall"]
    if not (wall == 0).any():
        e.append("particles.wall: at least one interior disc (wall = 0) is required")
    L = scene.domain.length
    if L > 0:
        bad = np.flatnonzero((p["x"] < 0) | (p["x"] >= L))
        if bad.size:
            e.append(f"particles.x[{bad[0]}] = {float(p['x'][bad[0]])!r}: must lie in [0, domain.length = {L!r})")
        # minimum-image interactions need the period to exceed twice the
        # largest interaction range
        if L <= 2.0 * float(p["d"].max()):
            e.append(f"domain.length = {L!r}: must exceed twice the largest diameter ({float(2 * p['d'].max())!r})")
    if (wall != 0).any():
        b = scene.boundary
        if L <= 0:  # rows moving through free space leave it, and eq. 48 divides by the cell's length
            e.append("domain.length = 0: a cell with boundary rows must be periodic (domain.length > 0)")
        if b.height <= 0:
            e.append("boundary.height: must be > 0 when the scene has boundary rows")
        else:
            for side, name in ((-1, "lower"), (1, "upper")):
                yw = p["y"][wall == side]
                if yw.size and np.max(np.abs(yw - side * 0.5 * b.height)) > 1e-9 * b.height:
                    e.append(f"particles.y: {name}-row discs must lie at y = {side * 0.5 * b.height!r} (boundary.height / 2)")
            ylo, yhi = -0.5 * b.height, 0.5 * b.height
            bad = np.flatnonzero((wall == 0) & ((p["y"] <= ylo) | (p["y"] >= yhi)))
            if bad.size:
                e.append(f"particles.y[{bad[0]}] = {float(p['y'][bad[0]])!r}: interior discs must lie between the rows ({ylo!r}, {yhi!r})")
    if e:
        return
    # overlaps (interior-interior and interior-boundary): round-off only
    ovl, i, j = max_overlap(p["x"], p["y"], 0.5 * p["d"], wall, L)
    tol = config.INITIAL_OVERLAP_TOL * float(p["d"].min())
    if ovl > tol:
        e.append(f"particles: discs {i} and {j} overlap by {ovl:.3e} m (allowed <= {tol:.3e} m, "
                 f"{config.INITIAL_OVERLAP_TOL:g} of the smallest diameter)")
    # row discs never interact with each other, but overlapping ones are a wrong row
    for side in (-1, 1):
        ids = np.flatnonzero(wall == side)
        if ids.size < 2:
            continue
        ids = ids[np.argsort(p["x"][ids], kind="stable")]
        x, r = p["x"][ids], 0.5 * p["d"][ids]
        gap = np.diff(x) if L <= 0 else np.diff(np.r_[x, x[0] + L])
        nxt = np.roll(ids, -1)[: len(gap)]
        ovl = r[: len(gap)] + 0.5 * p["d"][nxt] - gap
        k = int(np.argmax(ovl))
        # round-off of the row's own sizes: an interior disc however small does not tighten it
        row_tol = config.INITIAL_OVERLAP_TOL * float(p["d"][ids].min())
        if ovl[k] > row_tol:
            e.append(f"particles: row discs {ids[k]} and {nxt[k]} overlap by {ovl[k]:.3e} m (allowed <= "
                     f"{row_tol:.3e} m, {config.INITIAL_OVERLAP_TOL:g} of the row's smallest diameter)")


def particle_params(scene: Scene) -> dict[str, np.ndarray]:
    """Radius, sphere mass (eq. 24) and sphere rotary inertia (eq. 25), shape (N,).

    Masses are those of spheres even in 2D, ``m = 4/3 pi rho r^3`` and
    ``I = 2/5 m r^2``, as in the paper.
    """
    d = np.array(scene.particles.d, dtype=np.float64)
    r = 0.5 * d
    # evaluated in LAMMPS' and LIGGGHTS' order (rho * (4 pi / 3 r r r)), so
    # that every backend holds the same bits
    m = scene.material.density * (4.0 * np.pi / 3.0 * r * r * r)
    return {"r": r, "m": m, "inertia": 0.4 * m * r * r}
