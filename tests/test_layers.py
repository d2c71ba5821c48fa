"""The package layers, read from the source (AST): imports go down the declared order, no module import
cycle, and no function-level import of a contrack module outside the allowlist.

The order (bottom to top) is the README's ("Layout"): a package may import only packages before it. A
function-level import counts like any other (one that dodged a cycle would still be a cycle), and outside
:data:`FUNCTION_LEVEL_ALLOWED` none may exist at all.
"""

from __future__ import annotations

import ast
import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

LAYERS = (
    "core",  # errors, atomic writes, rotations, versions (and the package root `contrack`)
    "robot",  # the embodiment as data, our MuJoCo model, FK
    "human",  # MANO layer, vertex -> finger segment map
    "datasets",  # the clip file, readers, synthetic data, trajectory files, object hulls
    "contacts",  # segment and link-group contacts (from the human's vertices: no robot motion needed)
    "retarget",  # human motion -> robot qpos; object-aware terms use the contacts and the hulls below
    "sim",  # the batched tracking env, its factory, the point-mass env
    "evaluation",  # metrics, the episode runner, the reference replay, tables
    "train",  # PPO + ConTrack, run folders
    "baselines",  # the SPIDER-like sampler
    "export",  # CSV export, TCP stream, rendering, their sources
    "experiments",  # benchmark report, ablation study, retarget quality: orchestrate the stages
    "cli",  # the contrack command
)
"""Bottom to top: each package imports only packages listed before it."""

FUNCTION_LEVEL_ALLOWED = {
    "contrack.cli.": "command handlers import their stage when the command runs, so `contrack --help` and light "
    "commands do not load torch, MuJoCo or the trainer; cli is the top layer (nothing imports it), so such an "
    "import cannot hide a cycle",
}
"""Module-name prefixes whose function-level imports of contrack modules are allowed, with the reason."""


def _package_dirs() -> dict[str, Path]:
    """``contrack.<pkg>`` -> folder, from pyproject.toml (the root package ``contrack`` maps to ``core``)."""
    mapping = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    return {name: ROOT / folder for name, folder in mapping.items()}


def _modules() -> dict[str, Path]:
    """Every module of the package: dotted name -> file."""
    out = {}
    for name, folder in _package_dirs().items():
        for path in sorted(folder.rglob("*.py")):
            rel = path.relative_to(folder).with_suffix("").parts
            if name == "contrack" and rel != ("__init__",):
                continue  # core/_namespace holds only the root's __init__
            parts = rel[:-1] if rel[-1] == "__init__" else rel
            out[".".join((name, *parts))] = path
    return out


def _layer(module: str) -> str:
    parts = module.split(".")
    return "core" if len(parts) == 1 else parts[1]  # the root `contrack` belongs to core


def _imports(
    module: str, source: str, modules: dict[str, Path], is_package: bool = False
) -> list[tuple[str, int, bool]]:
    """``(target module, line, inside a function)`` of every contrack import in the source of ``module``."""
    found: list[tuple[str, int, bool]] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                found.extend(
                    (a.name, child.lineno, in_function) for a in child.names if a.name.split(".")[0] == "contrack"
                )
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    anchor = module.split(".")[: len(module.split(".")) - child.level + (1 if is_package else 0)]
                    base = ".".join([*anchor, *([base] if base else [])])
                if base.split(".")[0] == "contrack":
                    for alias in child.names:
                        sub = f"{base}.{alias.name}"
                        found.append((sub if sub in modules else base, child.lineno, in_function))
            visit(child, inner)

    visit(ast.parse(source, filename=module), False)
    return found


def _graph() -> tuple[dict[str, Path], dict[str, list[tuple[str, int, bool]]]]:
    modules = _modules()
    return modules, {m: _imports(m, p.read_text(), modules, p.name == "__init__.py") for m, p in modules.items()}


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan), i.e. the import cycles."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            connect(v)
    return out


def test_every_package_has_a_layer():
    packages = {_layer(name) for name in _package_dirs()}
    assert packages == set(LAYERS), f"pyproject packages {sorted(packages)} vs LAYERS {LAYERS}"


def test_the_walker_sees_the_code():
    """Guards the checks below against reading nothing: the modules, and every kind of import, are found."""
    modules, imports = _graph()
    assert len(modules) > 100 and "contrack.evaluation.episodes" in modules and "contrack" in modules
    assert ("contrack.evaluation.metrics", False) in {(t, f) for t, _, f in imports["contrack.evaluation.episodes"]}
    source = (
        "import contrack.sim.env\nfrom contrack.sim import config\nfrom . import api\nimport numpy\n"
        "def f():\n    from contrack.train.runner import Trainer\n"
    )
    assert _imports("contrack.sim.factory", source, modules) == [
        ("contrack.sim.env", 1, False),
        ("contrack.sim.config", 2, False),
        ("contrack.sim.api", 3, False),
        ("contrack.train.runner", 6, True),
    ]


def test_imports_follow_the_layers():
    modules, imports = _graph()
    rank = {name: i for i, name in enumerate(LAYERS)}
    bad = []
    for module, found in imports.items():
        for target, line, _ in found:
            if target not in modules:
                bad.append(f"{modules[module].relative_to(ROOT)}:{line}: imports {target}, which does not exist")
            elif rank[_layer(target)] > rank[_layer(module)]:
                bad.append(
                    f"{modules[module].relative_to(ROOT)}:{line}: {_layer(module)} imports {target} "
                    f"({_layer(target)} is above it)"
                )
    assert not bad, "\n".join(bad)


def test_package_graph_is_acyclic():
    modules, imports = _graph()
    packages: dict[str, set[str]] = {}
    for module, found in imports.items():
        packages.setdefault(_layer(module), set()).update(_layer(t) for t, _, _ in found if _layer(t) != _layer(module))
    assert not _cycles(packages), _cycles(packages)


def test_no_module_import_cycle():
    _, imports = _graph()
    edges = {m: {t for t, _, _ in found if t != m} for m, found in imports.items()}
    assert not _cycles(edges), _cycles(edges)


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_function_level_import_outside_the_allowlist():
    modules, imports = _graph()
    bad = [
        f"{modules[m].relative_to(ROOT)}:{line}: imports {target} inside a function"
        for m, found in imports.items()
        for target, line, in_function in found
        if in_function and not any(m.startswith(prefix) for prefix in FUNCTION_LEVEL_ALLOWED)
    ]
    assert not bad, "\n".join(bad)


def test_readme_layout_shows_the_declared_layers():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    layout = readme[readme.index("## Layout") :]
    layout = layout[: layout.index("\n## ", 1)]
    assert "\n" + " -> ".join(LAYERS) + "\n" in layout, "the README's layer line differs from LAYERS"
    rows = re.findall(r"^\| `(\w+)/` \| `contrack\.(\w+)` \|", layout, re.M)
    assert [folder for folder, _ in rows] == list(LAYERS), "the README's layout table lists the layers in order"
    assert all(folder == name for folder, name in rows)
