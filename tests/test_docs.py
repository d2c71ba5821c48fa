"""The design notes are self-contained: every relative link resolves, and nothing points outside the repo.

Checked for ``README.md`` and every markdown file under ``docs/``:

* every relative link ``[text](target)`` names a file or folder that exists inside the repository, and a
  ``#anchor`` names a heading of the target markdown file (GitHub's heading ids);
* no link is absolute (``/...``) or escapes the repository (``../..`` beyond the root);
* no file under ``docs/`` refers to the shared reference folder outside the repository or to an absolute
  file-system path;
* every page under ``docs/`` is linked from ``docs/README.md`` (the index).

Links inside code (fenced blocks and inline code spans) are not links and are ignored.

The code is self-contained too: no ``.py`` file, ``pyproject.toml`` or ``README.md`` cites the design spec
("SPEC section N") or the shared notes, no module outside ``tests/`` names ``../shared`` except the run-time
data locators of :data:`RUNTIME_DATA_LOCATORS`, and every ``docs/...`` path (and ``#anchor``) cited in code
exists.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

_FENCE = re.compile(r"^(```|~~~).*?^\1[^\n]*$", re.M | re.S)
_INLINE_CODE = re.compile(r"`[^`\n]*`")
_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_HEADING = re.compile(r"^(#{1,6})[ \t]+(.+?)[ \t]*#*[ \t]*$", re.M)
_HTML_ID = re.compile(r"<a\s+(?:name|id)=\"([^\"]+)\"", re.I)
_SCHEME = re.compile(r"^[a-z][a-z0-9+.-]*:", re.I)

# A path outside the repository: the shared reference folder beside it, or an absolute file-system path.
_OUTSIDE = [
    re.compile(r"\.\./+shared\b"),
    re.compile(r"(?<![\w.-])shared/(?:spec|notes|reference|hooks)\b"),
    re.compile(r"(?<![\w.~:/-])/(?:work|home|tmp|Users|mnt|root|opt|var|usr|etc|private)/"),
    re.compile(r"\b[A-Za-z]:\\"),
]


# A citation of something that lives outside the repository (the design spec, the shared notes).
_CITATION = re.compile(
    r"\bSPEC[ -](?:section|\d)|\.\./shared/(?:spec|notes)|\bshared/notes\b|\bnotes/\w+\.md|official notes"
    r"|official_contrack|\bnotes (?:sections? )?\d|\brelease section \d|\bdesign card\b"
)
_SHARED = re.compile(r"\.\./shared\b")
# A path under docs/ (the last character is no '.', so a full stop after a path is not part of it).
_DOCS_PATH = re.compile(r"(?<![\w./-])docs/([\w./-]*[\w/])(?:#([\w-]+))?")
_SKIP_DIRS = {".venv", ".git", "build", "dist", "__pycache__", ".pytest_cache", ".mypy_cache", ".ruff_cache"}

RUNTIME_DATA_LOCATORS = {
    "core/shared_data.py": "the locator of the reference data for benchmarks (../shared or $CONTRACK_SHARED)",
    "contacts/bench.py": "its error names where `bench contacts` reads the release meshes",
    "retarget/bench.py": "its error names where `bench retarget` reads the release clip",
    "cli/contacts_cmd.py": "`bench contacts --help` says where the release meshes are read from",
    "cli/retarget_cmd.py": "`bench retarget --help` says where the release clip is read from",
}
"""Modules outside ``tests/`` that may name ``../shared``: they say where data is read at run time (no citation)."""


def strip_code(text: str) -> str:
    """``text`` without fenced code blocks and inline code spans (their lines stay, emptied)."""
    text = _FENCE.sub(lambda m: "\n" * m.group(0).count("\n"), text)
    return _INLINE_CODE.sub("", text)


def github_anchor(heading: str) -> str:
    """The id GitHub gives a heading: rendered text, lower case, punctuation dropped, spaces -> hyphens."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # links and images -> their text
    text = re.sub(r"<[^>]+>", "", text)  # inline HTML tags
    text = text.replace("`", "")
    text = text.replace("*", "")  # emphasis markers (underscores stay: GitHub keeps them)
    text = text.lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """Every anchor of a markdown file (duplicate headings get ``-1``, ``-2``, ... as on GitHub)."""
    text = path.read_text(encoding="utf-8")
    body = _FENCE.sub(lambda m: "\n" * m.group(0).count("\n"), text)
    seen: dict[str, int] = {}
    out: set[str] = set(_HTML_ID.findall(body))
    for match in _HEADING.finditer(body):
        base = github_anchor(match.group(2))
        count = seen.get(base, 0)
        out.add(base if count == 0 else f"{base}-{count}")
        seen[base] = count + 1
    return out


def links(path: Path) -> list[tuple[int, str]]:
    """``(line, target)`` of every markdown link in ``path`` outside code."""
    text = strip_code(path.read_text(encoding="utf-8"))
    out = []
    for match in _LINK.finditer(text):
        out.append((text.count("\n", 0, match.start()) + 1, match.group(1)))
    return out


def link_problems(path: Path, root: Path) -> list[str]:
    """Every broken, absolute or escaping relative link of ``path`` (empty when all resolve)."""
    problems = []
    root = root.resolve()
    for line, target in links(path):
        where = f"{path.relative_to(root)}:{line}: {target}"
        if _SCHEME.match(target):
            continue  # http:, https:, mailto: ...
        if target.startswith("/"):
            problems.append(f"{where}: absolute link (use a path relative to the file)")
            continue
        file_part, _, anchor = target.partition("#")
        dest = (path.parent / file_part).resolve() if file_part else path.resolve()
        if dest != root and root not in dest.parents:
            problems.append(f"{where}: points outside the repository")
            continue
        if not dest.exists():
            problems.append(f"{where}: {dest.relative_to(root)} does not exist")
            continue
        if anchor:
            if dest.is_dir() or dest.suffix.lower() != ".md":
                problems.append(f"{where}: an anchor on a file that is not markdown")
            elif anchor not in anchors(dest):
                problems.append(f"{where}: no heading with anchor #{anchor} in {dest.relative_to(root)}")
    return problems


def outside_references(path: Path) -> list[str]:
    """Lines of ``path`` that refer to a location outside the repository."""
    problems = []
    for number, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        for pattern in _OUTSIDE:
            if pattern.search(line):
                problems.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()[:120]}")
                break
    return problems


def _markdown_files() -> list[Path]:
    return [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]


def code_files(root: Path) -> list[Path]:
    """Every ``.py`` file of the repository (virtualenv, caches and build folders skipped) and ``pyproject.toml``."""
    out = []
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(root).parts[:-1]
        if not any(p in _SKIP_DIRS or p.endswith(".egg-info") for p in parts):
            out.append(path)
    return [*out, root / "pyproject.toml"]


def code_citation_problems(path: Path, root: Path) -> list[str]:
    """Lines of a code file citing the spec or notes outside the repository, or naming ``../shared`` where
    only tests and the run-time data locators may; and ``docs/`` paths or anchors that do not exist."""
    rel = path.relative_to(root).as_posix()
    may_name_shared = rel.startswith("tests/") or rel in RUNTIME_DATA_LOCATORS
    problems = []
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        where = f"{rel}:{number}"
        if _CITATION.search(line):
            problems.append(f"{where}: cites something outside the repository (cite docs/...): {line.strip()}")
        elif _SHARED.search(line) and not may_name_shared:
            problems.append(f"{where}: names ../shared (cite docs/..., or read data through core/shared_data.py)")
        for match in _DOCS_PATH.finditer(line):
            target, anchor = root / "docs" / match.group(1), match.group(2)
            if not target.exists():
                problems.append(f"{where}: {match.group(0)}: docs/{match.group(1)} does not exist")
            elif anchor and (target.suffix != ".md" or anchor not in anchors(target)):
                problems.append(f"{where}: {match.group(0)}: no heading with anchor #{anchor}")
    return problems


# ---- the checker itself ---------------------------------------------------------------------------


def test_github_anchors_match_known_ids():
    assert github_anchor("Rewards") == "rewards"
    assert github_anchor("Paper, release and toolkit at a glance") == "paper-release-and-toolkit-at-a-glance"
    assert github_anchor("The 5 mm rule") == "the-5-mm-rule"
    assert github_anchor("`link_contacts/` and `meta`") == "link_contacts-and-meta"
    assert github_anchor("Export to the **real** robot (CSV)") == "export-to-the-real-robot-csv"
    assert github_anchor("[Citing](#x) the paper") == "citing-the-paper"


def test_checker_finds_broken_links_and_outside_paths(tmp_path):
    (tmp_path / "docs").mkdir()
    page = tmp_path / "docs" / "page.md"
    (tmp_path / "docs" / "other.md").write_text("# Other\n\n## A section\n", encoding="utf-8")
    page.write_text(
        "# Page\n\n"
        "[ok](other.md#a-section) [self](#page) [web](https://example.org/x.md#y)\n"
        "[missing](nothing.md) [bad anchor](other.md#no-such) [abs](/etc/passwd) [up](../../x.md)\n"
        "`[in code](nothing.md)`\n\n```\n[in a block](nothing.md)\n```\n",
        encoding="utf-8",
    )
    problems = link_problems(page, tmp_path)
    assert len(problems) == 4, problems
    assert any("nothing.md does not exist" in p for p in problems)
    assert any("#no-such" in p for p in problems)
    assert any("absolute link" in p for p in problems)
    assert any("outside the repository" in p for p in problems)
    assert not any(pattern.search("see ~/.cache/contrack/hulls or docs/robot.md") for pattern in _OUTSIDE)
    assert all(
        any(p.search(text) for p in _OUTSIDE)
        for text in ("read ../shared/spec/SPEC.md", "in shared/notes/x.md", "under /work/main", "C:\\data")
    )


def test_code_checker_finds_outside_citations_and_missing_anchors(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "page.md").write_text("# Page\n\n## A section\n", encoding="utf-8")
    (tmp_path / "pyproject.toml").write_text("# see docs/page.md#a-section\n", encoding="utf-8")
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "test_x.py").write_text('SKIP = "needs ../shared/reference/clips"\n', encoding="utf-8")
    module = tmp_path / "mod.py"
    module.write_text(
        '"""Rewards (SPEC section 7); see docs/page.md#a-section and docs/page.md.\n\n'
        "Facts: ``../shared/notes/robot_kinematics.md`` 1.2, notes 1.6, official notes section 5.1.\n"
        "Data: ../shared/reference; docs/page.md#no-such, docs/nothing.md.\n"
        'The SPEC-9 metrics."""\n',
        encoding="utf-8",
    )
    assert [p.name for p in code_files(tmp_path)] == ["mod.py", "test_x.py", "pyproject.toml"]
    assert code_citation_problems(tmp_path / "tests" / "test_x.py", tmp_path) == []
    assert code_citation_problems(tmp_path / "pyproject.toml", tmp_path) == []
    problems = code_citation_problems(module, tmp_path)
    assert [p.split(":")[1] for p in problems] == ["1", "3", "4", "4", "4", "5"], problems
    assert all("cites something outside" in problems[i] for i in (0, 1, 5))
    assert "names ../shared" in problems[2]
    assert any("#no-such" in p for p in problems) and any("docs/nothing.md does not exist" in p for p in problems)
    assert all(
        _CITATION.search(text)
        for text in ("notes sections 1.3, 1.4", "``official_contrack.md`` 2.2", "(release section 1.3)", "design card")
    )
    assert not any(_CITATION.search(t) for t in ("CTRL_SPEC = 1", "see docs/robot.md#frames", "release notes"))


# ---- the repository ---------------------------------------------------------------------------------


@pytest.mark.parametrize("path", _markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(path):
    assert link_problems(path, ROOT) == []


def test_docs_refer_to_nothing_outside_the_repository():
    problems = [line for path in sorted(DOCS.rglob("*")) if path.is_file() for line in outside_references(path)]
    assert problems == []


def test_every_docs_page_is_in_the_index():
    index = DOCS / "README.md"
    linked = {(index.parent / target.partition("#")[0]).resolve() for _, target in links(index)}
    pages = {p.resolve() for p in DOCS.rglob("*.md") if p != index}
    assert sorted(str(p.relative_to(ROOT)) for p in pages - linked) == []


def test_readme_points_to_the_design_notes_and_the_licence():
    targets = {target.partition("#")[0] for _, target in links(ROOT / "README.md")}
    assert "docs/README.md" in targets
    assert "LICENSE" in targets
    assert (ROOT / "LICENSE").read_text(encoding="utf-8").startswith("BSD 3-Clause License")


def test_code_cites_only_the_repository():
    files = [p for p in code_files(ROOT) if p != Path(__file__).resolve()]  # this file holds the patterns as data
    problems = [line for path in files for line in code_citation_problems(path, ROOT)]
    assert problems == []


def test_readme_cites_no_spec_or_notes():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert [line for line in text.splitlines() if _CITATION.search(line)] == []


def test_runtime_data_locators_exist():
    assert sorted(p for p in RUNTIME_DATA_LOCATORS if not (ROOT / p).is_file()) == []
