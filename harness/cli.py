"""Command line: ``dgem scene ...``, ``dgem run ...``, ``dgem compare``,
``dgem bench``, ``dgem stress``, ``dgem test``.

The forms ``dgem scene paper-A|paper-B --packing P --rate G [--strain S]
[--seed N] [--law L]``, ``dgem scene scaled --n N --packing P --rate G``,
``dgem scene two-discs --d1 D --d2 D --speed V --angle
DEG [--spin1 W] [--spin2 W] [--friction-deg F] [--law L]`` and ``dgem run
SCENE.toml --method dgem|verlet|lammps|liggghts [--dt S] [--tol X] --out DIR`` are a contract
(other tools and tests call them).  Errors print one line naming the field and
the allowed range, and exit with status 2 (bad input, a missing engine, a
scene an engine cannot express), 3 (run unstable), 4 (an engine failed;
its log stays in OUT/engine), 5 (the disk is full; the message names the
file) or 130 (interrupted).
"""
from __future__ import annotations

import errno
import importlib
import importlib.util
import os
import re
import sys
from pathlib import Path

import click
from click.core import ParameterSource

from baselines.backend import run as run_solver
from baselines.common import CannotExpress, EngineError, EngineUnavailable
from baselines.engine import ENGINES
from dgem import builders, config
from dgem.contact import LAWS
from dgem.integrators import INTEGRATORS
from dgem.registry import UnknownName
from dgem.run import RunError, RunFailed, RunInterrupted
from dgem.io import check_named_file, write_named_file
from dgem.runfolder import FolderBusy
from dgem.scene import SceneError, load

from .signals import EXIT_INTERRUPTED, signal_name
from .registry import BACKENDS

EXIT_INPUT, EXIT_UNSTABLE, EXIT_ENGINE, EXIT_DISK_FULL = 2, 3, 4, 5


def _fail(msg: str, code: int = EXIT_INPUT) -> None:
    ctx = click.get_current_context(silent=True)
    if ctx is not None:  # inside a command: name the flags typed there
        msg = _name_flags(msg, ctx)
    click.echo(f"error: {msg}", err=True)
    sys.exit(code)


class _Typed(Exception):
    """An input error whose message names the flag the user typed."""


def _name_flags(message: str, ctx: click.Context) -> str:
    """``message`` with a leading internal field name (``max_iter = 0: ...``)
    (or ``run.until_ci = ...``) replaced by the flag the user typed for it on
    this command line (``--max-iter = 0: ...``); a value from a scene file
    keeps its field's name."""
    for p in ctx.command.params:
        if isinstance(p, click.Option) and p.name and ctx.get_parameter_source(p.name) is ParameterSource.COMMANDLINE:
            message = re.sub(rf"^(\s*)(?:[a-z_]+\.)?{re.escape(p.name)}(?= =|:)", rf"\g<1>{max(p.opts, key=len)}",
                             message, flags=re.M)
    return message


class _UsageLine(click.ClickException):
    """A usage error of click's own (a value that is not a number, an
    unknown or missing option) shown as every input error here is: one line,
    exit 2, instead of click's usage block."""

    exit_code = EXIT_INPUT

    def show(self, file=None) -> None:
        click.echo(f"error: {self.format_message()}", err=True)


def _one_line(make_context):
    """``make_context`` (where click parses and converts the arguments) with
    its usage errors as :class:`_UsageLine`; a bare group still shows its help."""

    def parse(self, info_name, args, parent=None, **extra):
        try:
            return make_context(self, info_name, args, parent, **extra)
        except click.exceptions.NoArgsIsHelpError:
            raise
        except click.UsageError as e:
            raise _UsageLine(e.format_message()) from e

    return parse


class _Command(click.Command):
    """A command whose input errors name the flags typed, not the fields
    behind them, each in one line."""

    make_context = _one_line(click.Command.make_context)

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except (SceneError, RunError, UnknownName) as e:
            raise _Typed(_name_flags(str(e), ctx)) from e


class _Group(click.Group):
    """Turns the package's input errors into one-line messages, no traceback."""

    command_class = _Command
    make_context = _one_line(click.Group.make_context)

    def resolve_command(self, ctx, args):
        try:
            return super().resolve_command(ctx, args)
        except click.UsageError as e:  # no such command
            raise _UsageLine(e.format_message()) from e

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except (_Typed, SceneError, RunError, UnknownName, CannotExpress, EngineUnavailable, FolderBusy) as e:
            _fail(str(e))
        except RunFailed as e:
            _fail(str(e), EXIT_UNSTABLE)
        except RunInterrupted as e:
            _fail(str(e), EXIT_INTERRUPTED)
        except KeyboardInterrupt as e:  # outside a native run's own handler (entry.py: SIGTERM too)
            _fail(f"interrupted ({signal_name(e)}): the runs that finished are kept, and the same command again "
                  "goes on from them", EXIT_INTERRUPTED)
        except EngineError as e:
            _fail(str(e), EXIT_ENGINE)
        except OSError as e:  # a path that cannot be read or written: the user's input, unless the disk is full
            where = f"{e.filename}: " if e.filename else ""
            full = e.errno in (errno.ENOSPC, errno.EDQUOT)
            _fail(f"{where}{e.strerror or e}", EXIT_DISK_FULL if full else EXIT_INPUT)


@click.group(cls=_Group)
@click.version_option(package_name="dgem-harness")
def main() -> None:
    """DGEM vs explicit DEM harness (Kishino, Tomiyama and Tsuchikura's sheared cells)."""


# ---------------------------------------------------------------- scene ----
@main.group(cls=_Group)
def scene() -> None:
    """Print a scene TOML on stdout (or to -o FILE)."""


_law = click.option("--law", type=click.Choice(list(LAWS)), default=config.DEFAULT_LAW, show_default=True,
                    help="contact law")
_output = click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
                       help="write the TOML here instead of stdout")
_dt = click.option("--dt", type=float, default=config.DT, show_default=True, help="time step stored in the scene (s)")


def _emit(scene, output: Path | None) -> None:
    if output is None:
        click.echo(scene.to_toml(), nl=False)
        return
    try:
        write_named_file(output, scene.to_toml())
    except ValueError as e:
        _fail(f"--output {e}")


def _folder(ctx, param, value: Path | None) -> Path | None:
    """An output folder option: a new path or a directory; a file or a
    device is refused before any work (it would fail later as "File exists")."""
    if value is not None and (value.exists() or value.is_symlink()) and not value.is_dir():
        _fail(f"{max(param.opts, key=len)} {value}: exists and is not a directory")
    return value


_FOLDER = click.Path(file_okay=False, path_type=Path)


def _cell_options(fn):
    """The options every sheared-cell builder takes (packing, rate, run length, seed, law, dt, output)."""
    for opt in reversed((
            click.option("--packing", type=float, required=True, help=f"packing fraction, (0, {config.PACKING_MAX}]"),
            click.option("--rate", type=float, required=True, help="shear rate gammadot (1/s), > 0"),
            click.option("--strain", type=float, default=config.DEFAULT_STRAIN, show_default=True,
                         help="run length as shear strain"),
            click.option("--sample-strain", type=float, default=None,
                         help=f"averaging interval as shear strain [default: {config.DEFAULT_SAMPLE_STRAIN:g}, or "
                              "the run's strain if that is shorter]"),
            click.option("--seed", type=int, default=config.DEFAULT_SEED, show_default=True, help="packing seed"),
            _law, _dt, _output)):
        fn = opt(fn)
    return fn


def _sample(sample_strain: float | None, strain: float) -> float:
    """The averaging interval: as given, else the default or the whole run if shorter."""
    if sample_strain is not None:
        return sample_strain
    return min(config.DEFAULT_SAMPLE_STRAIN, strain) if strain > 0 else config.DEFAULT_SAMPLE_STRAIN


def _paper_command(model: str):
    @scene.command(model, help=f"The paper's Model {model[-1]} shear cell (Table 1); h is solved from the "
                              "packing.")
    @_cell_options
    def cmd(packing, rate, strain, sample_strain, seed, law, dt, output):
        _emit(builders.paper_cell(model, packing, rate, strain=strain, sample_strain=_sample(sample_strain, strain),
                                  seed=seed, law=law, dt=dt), output)

    return cmd


for _m in config.PRESETS:
    _paper_command(_m)


@scene.command("scaled")
@click.option("--n", "n_interior", type=int, required=True, help="interior discs (about), >= 10")
@_cell_options
def scaled_cmd(n_interior, packing, rate, strain, sample_strain, seed, law, dt, output):
    """Model B scaled to about N interior discs at the same packing (the bench's 1e3-1e5 disc cells)."""
    _emit(builders.scaled_cell(n_interior, packing, rate, strain=strain, sample_strain=_sample(sample_strain, strain),
                               seed=seed, law=law, dt=dt), output)


@scene.command("two-discs")
@click.option("--d1", type=float, required=True, help="diameter of disc 0 (m)")
@click.option("--d2", type=float, required=True, help="diameter of disc 1 (m)")
@click.option("--speed", type=float, required=True, help="relative approach speed (m/s)")
@click.option("--angle", type=float, required=True, help="impact angle from the line of centres (deg), [0, 90)")
@click.option("--spin1", type=float, default=0.0, show_default=True, help="spin of disc 0 (rad/s)")
@click.option("--spin2", type=float, default=0.0, show_default=True, help="spin of disc 1 (rad/s)")
@click.option("--friction-deg", type=float, default=config.FRICTION_DEG, show_default=True,
              help="friction angle (deg), [0, 90)")
@_law
@_dt
@_output
def two_discs_cmd(d1, d2, speed, angle, spin1, spin2, friction_deg, law, dt, output):
    """Two free discs a small gap apart; the run ends once they separate."""
    _emit(builders.two_discs(d1, d2, speed, angle, spin1=spin1, spin2=spin2, friction_deg=friction_deg, law=law, dt=dt),
          output)


# ------------------------------------------------------------------ run ----
def _solver_params(fn):
    """One option per integrator parameter, from the descriptors (flag, help, default)."""
    seen = {}
    for integrator in INTEGRATORS.values():
        for p in integrator.params:
            seen.setdefault(p.name, (p, {}))[1].setdefault(p.default, []).append(integrator.name)
    for name, (p, defaults) in reversed(list(seen.items())):
        kind = int if p.integer else float
        told = "; ".join(f"{int(d) if p.integer else d:g} ({', '.join(owners)})" for d, owners in defaults.items())
        fn = click.option(p.option or "--" + name.replace("_", "-"), name, type=kind, default=None,
                          help=f"{p.help}, {p.allowed()}; default {told}; other methods do not take it")(fn)
    return fn


def _backend_solver(name: str, scene, params: dict) -> tuple[str, dict]:
    """The solver and parameters ``dgem run --method NAME`` runs: a solver's
    own name (an integrator or an engine) as it is, with the scene's law; a
    backend variant (``dgem-1e-6``, ``verlet-lammps``) its solver, with its
    parameters wherever no flag gives one, on a scene whose law is the
    variant's (never silently another law)."""
    if name in INTEGRATORS or name in ENGINES or name in INTEGRATORS.renamed:
        return name, params  # the solver's own checks refuse a renamed name
    if name not in BACKENDS:
        _fail(BACKENDS.unknown(name, "method"))
    backend = BACKENDS[name]
    if backend.contact_law != scene.law:
        _fail(f"method = {name!r}: runs the {backend.contact_law} law, the scene's is {scene.law} (set the "
              f"scene's law, or use --method {backend.solver})")
    given = {k: v for k, v in params.items() if v is not None}
    return backend.solver, {**params, **dict(backend.params), **given}


@main.command("run")
@click.argument("scene_file", type=click.Path(path_type=Path))
@click.option("--method", required=True, help=f"a backend, as dgem compare --backends names them "
              f"({', '.join(BACKENDS)}): a solver by its own name runs the scene's law; a variant adds its "
              "parameters, and its law must be the scene's")
@click.option("--dt", type=float, default=None, help="time step (s); default the scene's run.dt")
@_solver_params
@click.option("--out", type=_FOLDER, callback=_folder, required=True, help="run folder")
@click.option("--allow-unstable-dt", is_flag=True, help="run even above the stability estimate")
@click.option("--force", is_flag=True, help="recompute even if OUT holds this finished run")
@click.option("--no-resume", is_flag=True, help="ignore a checkpoint in OUT")
@click.option("--until-ci", type=float, default=None,
              help="stop once tau's steady mean reaches this relative 95% CI, in [0, 1); the scene's length is "
                   "then a cap (native methods); default the scene's run.until_ci")
@click.option("-q", "--quiet", is_flag=True, help="no progress bar or summary")
def run_cmd(scene_file, method, dt, out, allow_unstable_dt, force, no_resume, until_ci, quiet, **params):
    """Run SCENE_FILE; write series.csv, states and meta.json to OUT.

    The engines use their own contact law (meta.json records it beside the
    scene's) and write their deck, log and dumps to OUT/engine."""
    scene = load(scene_file)
    if until_ci is not None:
        scene = scene.replace(run={"until_ci": until_ci})
    method, params = _backend_solver(method, scene, params)
    try:
        res = run_solver(scene, method, out, dt=dt, allow_unstable_dt=allow_unstable_dt, progress=not quiet,
                         resume=not no_resume, force=force, **params)
    except RunInterrupted:
        raise  # a native run's checkpoint, said by the group
    except KeyboardInterrupt as e:  # an engine run (no checkpoint), or any run before it stepped
        _fail(f"interrupted ({signal_name(e)}): nothing of this run is kept (an engine run has no checkpoint); "
              "the same command again starts it over", EXIT_INTERRUPTED)
    if res.discarded:
        click.echo(f"note: discarded what {out} held before: {res.discarded}", err=True)
    if not quiet:
        m = res.meta
        if res.reused:
            click.echo(f"{m['method']} {m['status']}: reused the finished run with the same key in {out} "
                       f"(--force to redo)")
        else:
            click.echo(f"{m['method']} {m['status']}: {m['steps']} steps, {m['particles']} discs, "
                       f"wall {m['wall_s']:.3f} s, setup {m['setup_s']:.2f} s -> {out}")
        adaptive = m.get("until_ci")
        if adaptive:
            reached = "not checked" if adaptive["reached"] is None else f"{adaptive['reached']:.3g}"
            click.echo(f"until-ci {adaptive['target']:g}: " + (
                f"stopped at step {m['steps']} of {adaptive['steps_cap']} "
                f"({1 - m['steps'] / adaptive['steps_cap']:.0%} of the strain saved), tau's relative CI {reached}"
                if adaptive["stopped"] else f"ran the whole length (tau's relative CI {reached} at the last check)"))
        if m.get("unconverged_steps"):
            click.echo(f"warning: {m['unconverged_steps']} DGEM steps reached max_iter without converging", err=True)


# -------------------------------------------------------------- compare ----
@main.command("compare")
@click.option("--profile", default="quick", show_default=True, help="campaign profile: quick, full, answer or fixed-time")
@click.option("--backends", default=None, help="comma-separated subset, e.g. dgem,lammps (default: the profile's)")
@click.option("--runs", type=_FOLDER, callback=_folder, default=Path("runs"), show_default=True,
              help="run cache folder")
@click.option("--reports", type=_FOLDER, callback=_folder, default=Path("reports"),
              show_default=True, help="report folder")
@click.option("--scheduler", default=None, help="Dask scheduler address (default: $DASK_SCHEDULER_ADDRESS, "
              "else a local cluster)")
@click.option("--workers", type=int, default=None,
              help="local worker processes, >= 0 (default: one per core; 0: in this process, no Dask)")
@click.option("--replicas", type=int, default=None,
              help="independent seeds per campaign point, >= 1 (default: the profile's; cached seeds are reused)")
@click.option("--until-ci", type=float, default=0.0, show_default=True,
              help="native runs stop once tau's steady mean reaches this relative 95% CI, in [0, 1) "
                   "(0: every run its profile's whole strain)")
@click.option("--answer-replicas", type=int, default=None,
              help="seeds of the answer ladder, >= 3 (default: the profile's; cached seeds are reused)")
def compare_cmd(profile, backends, runs, reports, scheduler, workers, replicas, until_ci, answer_replicas):
    """Run the paper's campaigns with every backend and write reports/index.html."""
    from comparisons.report import CompareError, compare

    try:
        names = backends.split(",") if backends is not None else None  # "" is a bad name, not "all"
        index, outcomes = compare(profile, registry=BACKENDS, backends=names, replicas=replicas, runs=runs,
                                  reports=reports, scheduler=scheduler, workers=workers, until_ci=until_ci,
                                  answer_replicas=answer_replicas)
    except CompareError as e:
        _fail(str(e))
    bad = [o for o in outcomes if not o.ok]
    click.echo(f"{len(outcomes) - len(bad)} of {len(outcomes)} runs available; report: {index}")
    for o in bad:  # above a stability estimate a failed run is a result (the report's above_estimate.csv)
        what = "unstable above its stability estimate (not fitted)" if o.spec.allow_unstable_dt else "missing"
        click.echo(f"{what}: {o.spec.label()}: {o.status}: {o.reason.splitlines()[0] if o.reason else ''}",
                   err=True)


# ---------------------------------------------------------------- limit ----
def _seed_range(text: str) -> tuple[int, ...]:
    """'1-96' or '1,5,9' or '1-8,20-24' -> the seeds (one-line error otherwise)."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            lo, _, hi = part.partition("-")
            a, b = int(lo), int(hi or lo)
            if b < a or b - a > 100_000:
                raise ValueError
            seeds.extend(range(a, b + 1))
    except ValueError:
        _fail(f"seeds = {text!r}: must be integers or ranges like 1-96, comma-separated")
    return tuple(seeds)


def _floats(name: str, text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        _fail(f"{name} = {text!r}: must be comma-separated numbers")
    return ()


def _paper_cell(fn):
    """The cell options of ``dgem limit`` and ``dgem pathwise``: --model, --packing, --rate."""
    for option in reversed((
            click.option("--model", default="paper-A", show_default=True, help="paper-A or paper-B"),
            click.option("--packing", type=float, required=True, help="packing fraction"),
            click.option("--rate", type=float, default=10.0, show_default=True, help="shear rate (1/s)"))):
        fn = option(fn)
    return fn


@main.command("limit")
@_paper_cell
@click.option("--methods", default=",".join(config.LIMIT_METHODS), show_default=True,
              help="native integrators, comma-separated (the last is compared against the first)")
@click.option("--levels", default=",".join(f"{k:g}" for k in config.LIMIT_LEVELS), show_default=True,
              help="dt levels as multiples of the paper's dt, comma-separated")
@click.option("--seeds", default="1-16", show_default=True, help="seeds, e.g. 1-96 or 1,3,5 (the same at every level)")
@click.option("--strain", type=float, default=config.LIMIT_STRAIN, show_default=True, help="strain of each run")
@click.option("--steady-strain", type=float, default=None,
              help="strain from which the steady means are taken (default: each run's second half)")
@click.option("--law", default=config.DEFAULT_LAW, show_default=True, help="contact law of every method")
@click.option("--runs", type=_FOLDER, callback=_folder, default=Path("runs"), show_default=True,
              help="run cache")
@click.option("--out", type=_FOLDER, callback=_folder, default=None,
              help="report folder (default reports/limit/MODEL-PACKING-RATE)")
@click.option("--workers", type=int, default=None, help="local worker processes (default: one per core; 0: in this process)")
@click.option("--scheduler", default=None, help="Dask scheduler address")
def limit_cmd(model, packing, rate, methods, levels, seeds, strain, steady_strain, law, runs, out, workers, scheduler):
    """The dt -> 0 ladder: do the methods of one contact law share their limit?"""
    from comparisons.executor import check_workers
    from comparisons.limit import Ladder, LimitError, run_ladder

    if law not in LAWS:
        _fail(f"law = {law!r}: must be one of {', '.join(LAWS)}")
    try:
        ladder = Ladder(model, packing, rate, methods=tuple(methods.split(",")), levels=_floats("levels", levels),
                        seeds=_seed_range(seeds), strain=strain, law=law, steady_strain=steady_strain)
        ladder.check()  # the cell and every (method, level) before any run
    except (LimitError, SceneError, ValueError) as e:
        _fail(str(e))
    try:
        check_workers(workers)
    except ValueError as e:
        _fail(str(e))
    out = out or Path("reports") / "limit" / f"{model}-{packing:g}-{rate:g}"
    try:
        summary = run_ladder(ladder, runs, out, workers=workers, scheduler=scheduler)
    except LimitError as e:
        _fail(str(e))
    click.echo(summary.read_text())
    click.echo(f"ladder report: {summary.parent}")


@main.command("pathwise")
@_paper_cell
@click.option("--methods", default=",".join(config.LIMIT_METHODS), show_default=True,
              help="two native integrators, comma-separated")
@click.option("--seeds", default="1-4", show_default=True, help="seeds of the shared starting states")
@click.option("--strains", default="5,15", show_default=True,
              help="strains at which Verlet at dt0 hands its state over, comma-separated")
@click.option("--horizon", type=float, default=config.PATHWISE_HORIZON, show_default=True,
              help="time each method runs from the shared state (s)")
@click.option("--levels", default=",".join(f"1/{round(1 / k)}" for k in config.PATHWISE_LEVELS), show_default=True,
              help="dt levels 1/n of the paper's dt, comma-separated")
@click.option("--law", default=config.DEFAULT_LAW, show_default=True, help="contact law of both methods")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), default=None, help="CSV of every state and level")
def pathwise_cmd(model, packing, rate, methods, seeds, strains, horizon, levels, law, out):
    """One trajectory? Both methods from one state of the sheared cell, at shrinking dt."""
    import pandas as pd

    from comparisons.limit import LimitError, pathwise, pathwise_orders

    pair = tuple(methods.split(","))
    if len(pair) != 2 or any(m not in INTEGRATORS for m in pair):
        _fail(f"methods = {methods!r}: must be two of {', '.join(INTEGRATORS)}, comma-separated")
    if law not in LAWS:
        _fail(f"law = {law!r}: must be one of {', '.join(LAWS)}")
    try:  # the cell, before anything that reads the rate
        builders.paper_cell(model, packing, rate, strain=1.0, sample_strain=1.0, seed=0, law=law)
    except (SceneError, ValueError) as e:
        _fail(str(e))
    ks = []
    for text in levels.split(","):
        num, _, den = text.partition("/")
        if num.strip() != "1" or not den.strip().isdigit() or not 1 <= int(den) <= 4096:
            _fail(f"levels = {levels!r}: each must be 1/n with n an integer in 1..4096 "
                  "(the shared state's time must be a whole number of steps)")
        ks.append(1.0 / int(den))
    if len(ks) < 2 or len(set(ks)) != len(ks):
        _fail(f"levels = {levels!r}: must be at least two distinct levels")
    if not 0 < horizon <= 0.05:
        _fail(f"horizon = {horizon!r}: must be in (0, 0.05] s (beyond a few ms the chaos separates any two codes)")
    starts = _floats("strains", strains)
    if not all(0 < s <= 1000 and s / rate >= config.DT for s in starts):
        _fail(f"strains = {strains!r}: each must be in (0, 1000] and at least one step of the paper's dt")
    if out is not None:
        try:
            check_named_file(out)
        except (OSError, ValueError) as e:
            _fail(f"--out {out}: {getattr(e, 'strerror', None) or e}")
    rows = []
    for seed in _seed_range(seeds):
        for s0 in starts:
            try:
                d = pathwise(model, packing, rate, seed=seed, strain0=s0, horizon=horizon, methods=pair,
                             levels=tuple(ks), law=law)
            except RunError as e:
                _fail(str(e))
            except LimitError as e:
                _fail(str(e), EXIT_UNSTABLE)
            rows.append(d.assign(seed=seed, strain0=s0))
    table = pd.concat(rows, ignore_index=True)
    if out is not None:
        write_named_file(out, table.to_csv(index=False))
    click.echo(table.to_string(index=False))
    for r in pathwise_orders(table).itertuples():
        click.echo(f"{r.channel}: order {r.median:.2f} (quartiles {r.q25:.2f}-{r.q75:.2f}) over {r.states} "
                   f"of {len(rows)} states")


# ------------------------------------------------------- bench, stress ----
def _study(name: str, default_out: str, summary: str, show):
    """``dgem bench`` / ``dgem stress``: run ``comparisons.<name>`` with a plan
    profile (checked before any work) and the backend registry."""
    @main.command(name, help=summary)
    @click.option("--profile", default="full", show_default=True, help="full or quick")
    @click.option("--out", type=_FOLDER, callback=_folder, default=Path(default_out),
                  show_default=True)
    @click.option("--page", type=click.Path(dir_okay=False, path_type=Path), default=None,
                  help=f"results page whose {name} section is rewritten from the output (make {name}: "
                       "docs/results.md)")
    def cmd(profile, out, page):
        study = importlib.import_module(f"comparisons.{name}")
        if profile not in study.PLANS:
            _fail(f"profile = {profile!r}: unknown {name} profile (allowed: {', '.join(study.PLANS)})")
        if page is not None and (page.is_symlink() or (page.exists() and not page.is_file())):
            _fail(f"--page {page}: must be a regular file or a new path")
        res = getattr(study, f"run_{name}")(out, profile, BACKENDS)
        show(res)
        if page is not None:
            from comparisons.results import update_page

            click.echo(f"results page: {update_page(page, name, res)}")

    return cmd


_study("bench", "bench/results", "Work-precision: error against wall time for every method over dt sweeps.",
       lambda res: click.echo(f"bench results: {res}"))
_study("stress", "bench/stress", "Largest stable dt per method and scene, grazing impacts, long-run drift.",
       lambda res: click.echo((res / "table.md").read_text()))


# ----------------------------------------------------------------- test ----
@main.command("test", context_settings={"ignore_unknown_options": True})
@click.argument("pytest_args", nargs=-1, type=click.UNPROCESSED)
def test_cmd(pytest_args):
    """Run the test suite (pytest) of this checkout."""
    try:
        import pytest
    except ImportError:
        _fail("pytest is not installed: pip install 'dgem-harness[test]' (make setup installs it)")

    root = Path(__file__).resolve().parents[1]
    tests = root / "tests"
    if not tests.is_dir():
        _fail(f"tests folder not found at {tests} (run from a source checkout)")
    # one pytest-xdist worker per core (at most config.TEST_WORKERS), whole modules to a worker so that a
    # module's shared campaign runs once; "-n 0" (or "-n K") in the arguments chooses otherwise
    parallel = []
    if not any(a == "-n" or a.startswith(("-n=", "--numprocesses")) for a in pytest_args):
        # found, not imported: pytest rewrites the asserts of a plugin it imports itself
        if importlib.util.find_spec("xdist") is None:
            click.echo("pytest-xdist is not installed: the suite runs on one core (make setup installs it)", err=True)
        else:
            parallel = ["-n", str(max(1, min(os.cpu_count() or 1, config.TEST_WORKERS))), "--dist", "loadfile"]
    # the slowest ten tests are listed at the end: the suite must stay a matter of minutes
    sys.exit(pytest.main([str(tests), "-q", "--durations=10", *parallel, *pytest_args]))


@main.command("fuzz")
@click.option("--examples", type=click.IntRange(min=0, max=config.MAX_COUNT), default=10_000, show_default=True,
              help="generated scenes per native method (tests/test_fuzz.py)")
@click.option("--differential", type=click.IntRange(min=0, max=config.MAX_COUNT), default=1000, show_default=True,
              help="generated scenes per installed engine against native Verlet (tests/test_differential.py)")
@click.option("--tamper", type=click.IntRange(min=0, max=config.MAX_COUNT), default=0, show_default=True,
              help="random edits of finished run folders, each followed by a rerun (tests/test_tamper.py)")
def fuzz_cmd(examples, differential, tamper):
    """Property-based tests on freshly drawn random scenes."""
    try:
        import pytest
    except ImportError:
        _fail("pytest is not installed: pip install 'dgem-harness[test]' (make setup installs it)")
    tests = Path(__file__).resolve().parents[1] / "tests"
    targets = [tests / name for name, n in (("test_fuzz.py", examples), ("test_differential.py", differential),
                                            ("test_tamper.py", tamper)) if n]
    for target in targets:
        if not target.is_file():
            _fail(f"{target} not found (run from a source checkout)")
    if not targets:
        _fail("--examples, --differential and --tamper are all 0: nothing to run")
    os.environ["DGEM_FUZZ_EXAMPLES"] = str(examples)
    os.environ["DGEM_DIFF_EXAMPLES"] = str(differential)
    os.environ["DGEM_TAMPER_EDITS"] = str(tamper)
    os.environ["DGEM_FUZZ_FRESH"] = "1"
    click.echo(f"{examples} fresh random scenes per native method, {differential} per engine against native Verlet, "
               f"{tamper} random edits of finished run folders")
    sys.exit(pytest.main([*map(str, targets), "-q", "-p", "no:cacheprovider", "-rs"]))


if __name__ == "__main__":  # the console script is harness.entry:main (python -m harness)
    main()
