"""The package's shape: layers that point one way, no import cycles, one
registry per concept, and a backend added through the registry alone.

The layer rule (docs/architecture.md): dgem <- baselines <- comparisons <-
harness.  Each package's opening docstring states what it may import; the
test reads that line and checks it against the rule and against every
import statement in the package, those inside functions included.
"""
from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import pandas as pd
import pytest

from baselines.backend import Backend
from comparisons.campaign import Profile
from comparisons.executor import execute
from comparisons.report import write_report
from dgem import builders
from dgem.contact import LAWS
from dgem.integrators import INTEGRATORS
from dgem.registry import Registry, UnknownName
from dgem.run import RunError, resolve, run_key
from dgem.runfolder import RunFolder
from harness.registry import BACKENDS

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("dgem", "baselines", "comparisons", "harness")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _is_module(name: str) -> bool:
    p = ROOT.joinpath(*name.split("."))
    return p.with_suffix(".py").exists() or (p / "__init__.py").exists()


def _imports(path: Path) -> set[str]:
    """Project modules imported anywhere in ``path`` (absolute and relative)."""
    me = _module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            names = [mod]
            # "from pkg import sub" imports the submodule pkg.sub
            names += [f"{mod}.{a.name}" for a in node.names if _is_module(f"{mod}.{a.name}")]
        else:
            continue
        for n in names:
            if n.split(".")[0] in LAYERS:
                while n and not _is_module(n):
                    n = n.rpartition(".")[0]
                if n and n != me:
                    out.add(n)
    return out


def _graph() -> dict[str, set[str]]:
    return {_module_name(p): _imports(p) for layer in LAYERS for p in sorted((ROOT / layer).rglob("*.py"))}


def test_each_package_states_what_it_may_import_and_it_is_the_layer_rule():
    for k, layer in enumerate(LAYERS):
        doc = importlib.import_module(layer).__doc__ or ""
        m = re.search(r"May import: ([a-z, ]+)\.", doc)
        assert m, f"{layer}/__init__.py does not say what it may import"
        assert {w.strip() for w in m.group(1).split(",")} == set(LAYERS[: k + 1]), layer


def test_no_module_imports_from_a_layer_above_it():
    bad = []
    for mod, deps in _graph().items():
        rank = LAYERS.index(mod.split(".")[0])
        bad += [(mod, d) for d in deps if LAYERS.index(d.split(".")[0]) > rank]
    assert not bad, bad


def test_the_import_graph_has_no_cycles():
    graph = _graph()
    state: dict[str, int] = {}
    cycles = []

    def visit(node, stack):
        state[node] = 1
        for dep in sorted(graph.get(node, ())):
            # a package's __init__ importing its own submodules is not a cycle with them
            if state.get(dep) == 1 and not dep.startswith(node + "."):
                cycles.append([*stack[stack.index(dep):], dep] if dep in stack else [node, dep])
            elif dep not in state:
                visit(dep, [*stack, dep])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert not cycles, cycles


def test_the_checker_sees_upward_and_lazy_imports(tmp_path):
    """The checker must be able to fail: a lazy upward import is found."""
    probe = ROOT / "dgem" / "_probe_layer_check.py"
    probe.write_text("def f():\n    from comparisons import report\n    from . import run\n")
    try:
        deps = _imports(probe)
    finally:
        probe.unlink()
    assert {"comparisons.report", "dgem.run"} <= deps


def test_no_comment_points_outside_the_repository():
    files = [p for layer in (*LAYERS, "tests", "docs", "baselines") for p in (ROOT / layer).rglob("*")
             if p.suffix in (".py", ".md", ".sh") and p.name != "test_architecture.py"]
    files += [ROOT / "README.md", ROOT / "Makefile", ROOT / "pyproject.toml"]
    hits = [str(p.relative_to(ROOT)) for p in files if re.search(r"DESIGN\.md|ENGINES\.md|shared/", p.read_text())]
    assert not hits, hits
    for name in ("physics.md", "dgem-step.md", "engines.md", "architecture.md"):
        assert (ROOT / "docs" / name).exists(), name


def _history_references(text: str) -> list[str]:
    """Commit hashes (7-40 hex digits, letters and digits both) and issue
    numbers: references to a history that a reader of the repository lacks."""
    hashes = [h for h in re.findall(r"\b[0-9a-f]{7,40}\b", text) if re.search(r"[a-f]", h) and re.search(r"\d", h)]
    return hashes + re.findall(r"\bissues? ?#?\d+\b", text, flags=re.I)


def test_the_user_documents_cite_no_commit_or_issue():
    assert _history_references("fixed in 3a541b4 (issue 14), see issues 12") == ["3a541b4", "issue 14", "issues 12"]
    assert _history_references("SHA-256, 1e-05 s, 0x1f, deadbeef") == []
    for p in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]:
        assert not _history_references(p.read_text()), p.name
    assert len((ROOT / "README.md").read_text().splitlines()) <= 220, "the README is a user's guide, not a log"


#: compiled functions of the step that may take more than KERNEL_ARGS
#: parameters (the pair loop's per-chunk pass: structs and its span)
WIDE_KERNELS = 3
KERNEL_ARGS = 12
KERNEL_ARGS_MAX = 24


def _kernel_widths(paths) -> dict[str, int]:
    """Parameter count of every numba-compiled function in ``paths``."""
    widths = {}
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef) and any("njit" in ast.unparse(d) for d in node.decorator_list):
                widths[f"{path.name}:{node.name}"] = len(node.args.args)
    return widths


def test_the_step_kernels_take_named_structs_not_dozens_of_arrays(tmp_path):
    widths = _kernel_widths([ROOT / "dgem" / "forces.py", *sorted((ROOT / "dgem" / "integrators").glob("*.py"))])
    assert len(widths) > 20  # the files were read
    wide = {k: v for k, v in widths.items() if v > KERNEL_ARGS}
    assert len(wide) <= WIDE_KERNELS, wide
    assert max(widths.values()) <= KERNEL_ARGS_MAX, widths
    probe = tmp_path / "probe.py"  # the count can fail
    probe.write_text("@njit(cache=True)\ndef _wide(" + ", ".join(f"a{k}" for k in range(25)) + "):\n    pass\n")
    assert _kernel_widths([probe]) == {"probe.py:_wide": 25}


# ---------------------------------------------------------------- registries


def test_registry_lookups_fail_with_the_allowed_names():
    with pytest.raises(UnknownName, match=r"scene.law = 'hertz': unknown \(allowed: kishino, lammps, liggghts"):
        LAWS["hertz"]
    with pytest.raises(ValueError, match="registered twice"):
        Registry("x", [LAWS["kishino"], LAWS["kishino"]])
    assert list(INTEGRATORS) == ["verlet", "dgem", "dgem-picard", "dgem-hht"]
    assert sum(b.reference for b in BACKENDS.values()) == 1


def test_the_run_key_holds_every_parameter_of_the_integrator():
    scene = builders.two_discs(0.006, 0.006, 1.0, 30.0)
    dgem = INTEGRATORS["dgem-picard"]
    keys = {run_key(scene, resolve(scene, dgem, params=p)) for p in
            ({}, {"tol": 1e-6}, {"max_iter": 50}, {"tol": 1e-6, "max_iter": 50})}
    assert len(keys) == 4
    assert run_key(scene, resolve(scene, dgem, params={"tol": 1e-8})) == run_key(scene, resolve(scene,
                                                                                                dgem))  # the default
    with pytest.raises(RunError, match=r"tol: not a parameter of verlet \(its parameters: none\)"):
        resolve(scene, INTEGRATORS["verlet"], params={"tol": 1e-6})
    with pytest.raises(RunError, match=r"max_iter = 2.5: must be an integer in \[1, 2147483647\]"):
        resolve(scene, dgem, params={"max_iter": 2.5})


def test_a_throwaway_backend_goes_through_run_key_campaign_and_figures(tmp_path):
    """One registry entry, nothing else: a native Verlet with the liggghts law
    without stale history, and DGEM at a loose tolerance."""
    fresh = Backend("verlet-fresh", "verlet", "liggghts-fresh", label="throw-away: Verlet, fresh history",
                    color="C9", marker="x", tags=("throwaway",))
    loose = Backend("dgem-loose", "dgem-picard", "kishino", params=(("tol", 1e-3),), label="throw-away: DGEM tol 1e-3",
                    color="C8", marker="*", tags=("throwaway",))
    registry = BACKENDS.extended(fresh, loose)
    assert "verlet-fresh" not in BACKENDS  # the original registry is unchanged
    profile = Profile(name="throwaway", strain={"paper-A": 1.0}, tag="throwaway",
                      points=(("paper-A", 0.5, 10.0), ("paper-A", 0.5, 20.0), ("paper-A", 0.5, 40.0)))
    assert profile.backends(registry) == ("verlet-fresh", "dgem-loose")  # found by its tag, nothing else
    specs = profile.specs(registry, ("dgem", "verlet-fresh", "dgem-loose"))
    keys = {s.backend.name: s.key() for s in specs if s.rate == 10.0}
    assert len(set(keys.values())) == 3  # its own cache entries
    outcomes = execute(specs, tmp_path / "cache", workers=0, progress=False)
    assert all(o.ok for o in outcomes), [(o.spec.label(), o.reason) for o in outcomes if not o.ok]
    for o in outcomes:
        meta = RunFolder(o.path).meta()
        assert (meta["method"], meta["law"]) == (o.spec.backend.solver, o.spec.backend.contact_law)
        assert meta["params"] == dict(INTEGRATORS[o.spec.backend.solver].resolve_params(dict(o.spec.backend.params)))
    again = execute(specs, tmp_path / "cache", workers=0, progress=False)
    assert {o.status for o in again} == {"cached"}
    index = write_report(outcomes, tmp_path / "reports", profile="throwaway", elapsed_s=0.0, registry=registry)
    fig = pd.read_csv(tmp_path / "reports" / "fig06.csv")
    assert {"verlet-fresh", "dgem-loose"} <= set(fig.backend)
    verdicts = pd.read_csv(tmp_path / "reports" / "verdicts.csv")
    assert {"verlet-fresh", "dgem-loose"} <= set(verdicts.columns)
    assert "verlet-fresh" in index.read_text()
