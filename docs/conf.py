"""Sphinx configuration of the edt-gym documentation site (MyST markdown, furo; no network at build time).

Build: ``python -m sphinx -W -b html docs docs/_build/html`` (warnings are errors; see docs/README.md).
"""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # autodoc imports this checkout's packages

project = "edt-gym"
author = "edt-gym developers"
copyright = "edt-gym developers"
release = version = "0.1.0"

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
]

source_suffix = {".md": "markdown"}
root_doc = "index"
# docs/README.md says how to build the site; it is not a page of it.  _build is the build's own output.
exclude_patterns = ["_build", "README.md", "**/__pycache__"]

# MyST: GitHub-style heading anchors so the pages' "#1-system-and-parameters" links work here and on GitHub.
myst_heading_anchors = 4
myst_enable_extensions = ["colon_fence"]

# autodoc: the public names, members in source order, Google-style docstrings (Args:/Returns:).
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": True}
napoleon_google_docstring = True
napoleon_numpy_docstring = False
# The docstrings name many internal objects (kernel functions, layout constants) that the API reference does not
# document; an unresolved cross-reference is rendered as plain code instead of failing the build.
nitpicky = False

html_theme = "furo"
html_title = "edt-gym"
html_static_path: list[str] = []

# The environment card: edt_gym/env.py's module docstring is markdown in Gymnasium's fixed sections (tables
# included), so it is inserted into environment.md as MyST source rather than rendered by autodoc as reST.
ENV_CARD_MARKER = "<!-- env-card: the module docstring of edt_gym/env.py -->"
_ROLE = re.compile(r"(?<![\w`{]):(class|func|data|mod|meth|attr|obj):`")


def env_card_markdown() -> str:
    """The env module's docstring as MyST markdown: reST roles ``:class:`x``` become MyST's ``{class}`x```."""
    source = (ROOT / "edt_gym" / "env.py").read_text(encoding="utf-8")
    doc = ast.get_docstring(ast.parse(source), clean=True)
    if not doc:
        raise RuntimeError("edt_gym/env.py has no module docstring: the environment card would be empty")
    return _ROLE.sub(r"{\1}`", doc) + "\n"


# A markdown link from a page to a repository file outside docs/ (e.g. model.md's link to
# ../edt_gym/physics/data/README.md) works on GitHub but is no page of the site: on the site it is shown as the
# file's repository path in code, without a link (the page's source stays as it is).
_OUTSIDE_LINK = re.compile(r"\[([^\]]+)\]\(\.\./([^)#\s]+)(#[^)\s]*)?\)")


def _outside_link(match: re.Match[str]) -> str:
    text, path = match.group(1), match.group(2)
    return text if text.strip("`") == path else f"{text} (`{path}`)"


def _prepare_page(app, docname: str, source: list[str]) -> None:
    text = source[0]
    if ENV_CARD_MARKER in text:
        text = text.replace(ENV_CARD_MARKER, env_card_markdown())
    source[0] = _OUTSIDE_LINK.sub(_outside_link, text)


# The code's docstrings are reST (roles such as :class:) with a few markdown pipe tables and |x| in prose (an
# absolute value, which reST reads as a substitution).  Before autodoc renders them, a pipe table (a header row,
# a |---| row, body rows) becomes a reST list-table, and every other "|" outside ``literals`` is escaped.
_TABLE_RULE = re.compile(r"^\s*\|(\s*:?-+:?\s*\|)+\s*$")
_LITERAL = re.compile(r"(``.*?``)")


def _cells(line: str) -> list[str]:
    return [cell.strip() for cell in line.strip().strip("|").split("|")]


def _escape_bars(line: str) -> str:
    return "".join(part if part.startswith("``") else part.replace("|", "\\|") for part in _LITERAL.split(line))


def rest_docstring_lines(lines: list[str]) -> list[str]:
    """Docstring lines with markdown pipe tables as reST list-tables and other bars escaped."""
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.lstrip().startswith("|") and i + 1 < len(lines) and _TABLE_RULE.match(lines[i + 1]):
            indent = line[: len(line) - len(line.lstrip())]
            rows = [_cells(line)]
            i += 2
            while i < len(lines) and lines[i].lstrip().startswith("|"):
                rows.append(_cells(lines[i]))
                i += 1
            out += [f"{indent}.. list-table::", f"{indent}   :header-rows: 1", ""]
            for row in rows:
                for k, cell in enumerate(row):
                    out.append(f"{indent}   {'* -' if k == 0 else '  -'} {_escape_bars(cell) or '..'}")
            out.append("")
            continue
        out.append(_escape_bars(line))
        i += 1
    return out


def _docstring_tables(app, what, name, obj, options, lines: list[str]) -> None:
    lines[:] = rest_docstring_lines(lines)


def setup(app):
    app.connect("source-read", _prepare_page)
    app.connect("autodoc-process-docstring", _docstring_tables, priority=600)  # after napoleon (500)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
