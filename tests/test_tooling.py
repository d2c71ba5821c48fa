"""The lint / type-check setup stays consistent with the package layout and the README.

* ``typecheck/contrack/`` links every ``contrack.*`` package of ``pyproject.toml``'s package-dir to its
  folder (mypy cannot read setuptools' mapping), and holds nothing else;
* ``.ci/run`` runs the README's test command (the same steps, in the same order: ruff, mypy, then pytest).
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TREE = ROOT / "typecheck" / "contrack"


def _package_dirs() -> dict[str, str]:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]


def test_typecheck_tree_links_every_package_to_its_folder():
    expected = {"__init__.py": ROOT / _package_dirs()["contrack"] / "__init__.py"}
    for name, folder in _package_dirs().items():
        if name != "contrack":
            expected[name.removeprefix("contrack.")] = ROOT / folder
    found = {p.name: p for p in TREE.iterdir()}
    assert sorted(found) == sorted(expected)
    for name, link in found.items():
        assert link.is_symlink(), f"typecheck/contrack/{name} must be a link"
        assert not Path(link.readlink()).is_absolute(), f"typecheck/contrack/{name}: use a relative link"
        assert link.resolve() == expected[name].resolve(), f"typecheck/contrack/{name} -> {link.resolve()}"


def _steps(command: str) -> list[str]:
    """The ``&&``-separated steps of a shell command, pip's ``-q`` dropped (CI installs quietly)."""
    return [re.sub(r"(pip install)\s+-q\b", r"\1", step).strip() for step in command.split("&&")]


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    at = readme.index("# 2. set up (if needed) and run the tests")
    readme_steps = _steps(readme[at + 1])
    ci_lines = [line for line in (ROOT / ".ci" / "run").read_text().splitlines() if "pip install" in line]
    assert len(ci_lines) == 1
    assert _steps(ci_lines[0]) == readme_steps
    tools = [step.split()[0] for step in readme_steps[3:]]
    assert tools == [".venv/bin/ruff", ".venv/bin/ruff", ".venv/bin/mypy", ".venv/bin/python"]
    assert readme_steps[-1] == ".venv/bin/python -m pytest -q"
