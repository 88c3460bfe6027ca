"""The documentation: every page in a toctree, every relative link and anchor resolves, every result figure is shown,
the README stays short and shares its Quickstart with the site, CITATION.cff is valid, and (slow) Sphinx builds the
site with warnings as errors."""

from __future__ import annotations

import ast
import fnmatch
import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).parents[1]
DOCS = ROOT / "docs"
README_MAX_LINES = 250

_FENCE = re.compile(r"^(```|~~~).*?^\1", re.S | re.M)
_TOCTREE = re.compile(r"^```\{toctree\}[^\n]*\n(.*?)^```", re.S | re.M)
_LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
_HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$", re.M)


def _conf_literal(name: str):
    """A literal assignment of docs/conf.py, read without running it."""
    for node in ast.parse((DOCS / "conf.py").read_text()).body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == name for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError(f"docs/conf.py sets no {name}")


def _excluded(rel: str) -> bool:
    return any(
        fnmatch.fnmatch(rel, pattern) or rel.startswith(pattern + "/") for pattern in _conf_literal("exclude_patterns")
    )


def _pages() -> list[Path]:
    """The site's source pages (docs/**/*.md that Sphinx reads)."""
    return sorted(p for p in DOCS.rglob("*.md") if not _excluded(p.relative_to(DOCS).as_posix()))


def _markdown_files() -> list[Path]:
    """README.md and every markdown file under docs/ (the excluded docs/README.md too; not the build output)."""
    return [ROOT / "README.md", *sorted(p for p in DOCS.rglob("*.md") if "_build" not in p.parts)]


def _prose(text: str) -> str:
    """The markdown without fenced blocks (code is not linked)."""
    return _FENCE.sub("", text)


def _links(text: str) -> list[str]:
    """The link and image targets of markdown text (not in code, not escaped brackets)."""
    text = re.sub(r"`[^`\n]*`", "", _prose(text)).replace("\\[", "").replace("\\]", "")
    return _LINK.findall(text)


def github_slug(heading: str) -> str:
    """The anchor GitHub (and MyST's myst_heading_anchors) gives a heading."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link in a heading: its text
    text = text.replace("`", "").strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    return {github_slug(m.group(2)) for m in _HEADING.finditer(_prose(path.read_text(encoding="utf-8")))}


def _section(text: str, title: str) -> str:
    start = text.index(f"## {title}\n")
    end = text.find("\n## ", start + 1)
    return text[start : end if end != -1 else len(text)]


def test_every_page_is_in_a_toctree_or_excluded():
    pages = {p.relative_to(DOCS).with_suffix("").as_posix() for p in _pages()}
    root = _conf_literal("root_doc")
    assert root in pages, f"the root page docs/{root}.md is missing"
    listed: set[str] = set()
    for page in _pages():
        base = page.relative_to(DOCS).parent
        for block in _TOCTREE.findall(page.read_text(encoding="utf-8")):
            for line in block.splitlines():
                entry = line.strip()
                if not entry or entry.startswith(":"):
                    continue
                target = (base / entry).as_posix()
                assert target in pages, f"{page.relative_to(ROOT)}: toctree entry {entry!r} is no page"
                listed.add(target)
    orphans = sorted(pages - listed - {root})
    assert not orphans, f"pages in no toctree (add them to one, or to conf.py's exclude_patterns): {orphans}"


def test_every_relative_link_points_at_an_existing_file_and_heading():
    broken = []
    for path in _markdown_files():
        for target in _links(path.read_text(encoding="utf-8")):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
                continue
            file_part, _, anchor = target.partition("#")
            dest = (path.parent / file_part).resolve() if file_part else path
            where = f"{path.relative_to(ROOT)}: ({target})"
            if not dest.exists():
                broken.append(f"{where}: no file {dest.relative_to(ROOT) if dest.is_relative_to(ROOT) else dest}")
            elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
                broken.append(f"{where}: no heading with the anchor #{anchor}")
    assert not broken, "\n".join(broken)


def test_github_slug_matches_the_anchors_the_pages_use():
    assert github_slug("5. Lorentz force (Eqs. 1–3)") == "5-lorentz-force-eqs-13"
    assert github_slug("Baselines and `edt-eval env`") == "baselines-and-edt-eval-env"
    assert github_slug("The vector environment's speed") == "the-vector-environments-speed"


def test_every_result_figure_is_shown_on_a_page():
    shown = set()
    for page in _pages():
        for target in _links(page.read_text(encoding="utf-8")):
            shown.add((page.parent / target.partition("#")[0]).resolve())
    figures = sorted((DOCS / "results").rglob("*.png"))
    assert figures, "docs/results/ holds no figures"
    missing = [f.relative_to(ROOT).as_posix() for f in figures if f.resolve() not in shown]
    assert not missing, f"figures on no page: {missing}"


def test_results_live_under_docs_results():
    loose = sorted(p.name for p in DOCS.iterdir() if p.is_file() and p.suffix in {".json", ".png", ".csv"})
    assert not loose, f"generated results belong under docs/results/: {loose}"


def test_readme_is_short():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines (at most {README_MAX_LINES})"


def test_getting_started_shows_the_readme_quickstart_and_commands_unchanged():
    """The README's Quickstart (run by tests/test_readme.py) and its install block and two commands are those of
    docs/getting-started.md, so the site's copy is tested too."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    page = (DOCS / "getting-started.md").read_text(encoding="utf-8")
    for title, kinds in (("Quickstart", ("python", "text")), ("Install", ("bash",)), ("The two commands", ("bash",))):
        for kind in kinds:
            pattern = rf"```{kind}\n(.*?)```"
            ours = re.search(pattern, _section(readme, title), re.S)
            theirs = re.search(pattern, _section(page, title), re.S)
            assert ours and theirs, f"{title}: a {kind} block in both README.md and docs/getting-started.md"
            assert ours.group(1) == theirs.group(1), f"{title}: the {kind} blocks differ"


def _conf_module():
    spec = importlib.util.spec_from_file_location("edt_gym_docs_conf", DOCS / "conf.py")
    module = importlib.util.module_from_spec(spec)
    path = list(sys.path)
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path[:] = path
    return module


def test_env_card_is_the_env_docstring_with_its_sections_and_version_history():
    conf = _conf_module()
    assert conf.ENV_CARD_MARKER in (DOCS / "environment.md").read_text(encoding="utf-8")
    card = conf.env_card_markdown()
    for section in ("Description", "Action Space", "Observation Space", "Rewards", "Starting State", "Episode End"):
        assert f"\n## {section}\n" in card, section
    assert "\n## Arguments\n" in card and "\n## Version History\n" in card
    assert "| Num" in card and "|---" in card, "the spaces' tables"
    assert ":class:`" not in card and "{class}`" in card, "reST roles become MyST roles"


def test_docstring_tables_become_list_tables_and_bars_are_escaped():
    conf = _conf_module()
    lines = ["Intro |x| and ``a|b``.", "", "| a | b |", "|---|---:|", "| 1 | |y| |", "", "| stray | row |"]
    out = conf.rest_docstring_lines(lines)
    assert out[0] == "Intro \\|x\\| and ``a|b``."
    assert out[2:5] == [".. list-table::", "   :header-rows: 1", ""]
    assert "   * - a" in out and "     - b" in out and "   * - 1" in out
    assert out[-1] == "\\| stray \\| row \\|"


def test_citation_cff_is_valid_yaml_with_the_required_keys():
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))
    pyproject = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    project = {key: re.search(rf'^{key} = "([^"]+)"', pyproject, re.M).group(1) for key in ("version", "license")}
    assert cff["cff-version"] == "1.2.0"
    for key in ("message", "title", "authors", "version", "license", "type"):
        assert cff.get(key), key
    assert cff["title"] == "edt-gym" and cff["type"] == "software"
    assert str(cff["version"]) == project["version"] and cff["license"] == project["license"] == "MIT"
    assert cff["authors"] == [{"name": "edt-gym developers"}]
    papers = [r for r in cff.get("references", []) if r.get("type") == "article"]
    assert len(papers) == 1
    paper = papers[0]
    assert paper["title"] == "Nonlinear Control of a Double Pendulum Electrodynamic Tether System"
    assert paper["authors"] and all(a.get("name") or a.get("family-names") for a in paper["authors"])
    for reference in cff.get("references", []):
        for key in ("type", "title", "authors"):  # the CFF 1.2.0 schema's required keys of a reference
            assert reference.get(key), key


@pytest.mark.slow
def test_sphinx_builds_the_site_with_warnings_as_errors(tmp_path):
    pytest.importorskip("sphinx", reason="the [docs] extra is not installed")
    pytest.importorskip("myst_parser", reason="the [docs] extra is not installed")
    pytest.importorskip("furo", reason="the [docs] extra is not installed")
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "-q", "-b", "html", str(DOCS), str(tmp_path / "html")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    html = (tmp_path / "html" / "environment.html").read_text(encoding="utf-8")
    assert html.count("<table") >= 2 and 'id="version-history"' in html, "the env card's tables and version history"


# ------------------------------------------------------------------ pages and results a reader can rerun as written
#: An absolute path of a development machine (``grep -rE '/(work|tmp|root|home)/' docs/ README.md``).
_MACHINE_PATH = re.compile(r"/(work|tmp|root|home)/")
#: Words of the project's tracker, which a reader of the docs does not have.
_TRACKER_WORDS = re.compile(r"\bissues? #?\d+|\(#\d+\)|\bthe issue's\b|\bsession \d+\b", re.I)


def _published_texts() -> list[Path]:
    """README.md, every text file under docs/ (pages, committed results; the build folder aside) and the shipped
    models' configs (models/*.json: their commands and origins are records a reader reruns)."""
    files = [ROOT / "README.md", *sorted((ROOT / "models").glob("*.json"))]
    for path in sorted(DOCS.rglob("*")):
        if path.is_file() and "_build" not in path.parts and path.suffix in {".md", ".json", ".csv", ".txt", ".py"}:
            files.append(path)
    return files


def test_no_page_or_result_names_a_path_of_the_machine_it_was_made_on():
    hits = [
        f"{path.relative_to(ROOT)}:{n}: {line.strip()[:120]}"
        for path in _published_texts()
        for n, line in enumerate(path.read_text(errors="replace").splitlines(), 1)
        if _MACHINE_PATH.search(line)
    ]
    assert not hits, "machine paths (use a path relative to the repository or a placeholder such as RUNS/):\n" + (
        "\n".join(hits[:20])
    )


def test_no_page_speaks_in_the_trackers_words():
    hits = [
        f"{path.relative_to(ROOT)}:{n}: {line.strip()[:120]}"
        for path in _published_texts()
        if path.suffix == ".md"
        for n, line in enumerate(path.read_text().splitlines(), 1)
        if _TRACKER_WORDS.search(line)
    ]
    assert not hits, "tracker words in the docs:\n" + "\n".join(hits)
