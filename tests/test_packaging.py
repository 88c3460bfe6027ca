"""Packaging and stand-alone repository (issue 9): licence, typing markers, installed data, and no
references to files a clone of the repository does not have."""

import os
import re
from pathlib import Path

import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    tomllib = pytest.importorskip("tomli")

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("edt_gym", "baselines")
# Folders that are not part of the repository's content (caches, builds, local runs, virtual environments).
SKIP_DIRS = {".git", "__pycache__", "build", "dist", "runs", "out", ".pytest_cache", ".ruff_cache", "node_modules"}
# The paths of the steering workspace beside the repository; spelled in pieces so this file does not match.
_SHARED = "shared"
FORBIDDEN = (f"../{_SHARED}/", f"{_SHARED}/MODEL.md", f"{_SHARED}/reference")
# The workspace's spec by its bare name: the repository's own is docs/model.md.
EXTERNAL_SPEC = re.compile(r"(?<![\w/])" + "MODEL" + r"\.md")


@pytest.fixture(scope="module")
def pyproject() -> dict:
    with (ROOT / "pyproject.toml").open("rb") as fh:
        return tomllib.load(fh)


def test_license_file_and_spdx_expression(pyproject):
    text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("MIT License")
    assert "Copyright (c) 2026 edt-gym developers" in text
    project = pyproject["project"]
    assert project["license"] == "MIT"  # the SPDX string, not the deprecated table form
    assert project["license-files"] == ["LICENSE"]
    assert not any(c.startswith("License ::") for c in project.get("classifiers", []))  # forbidden with SPDX
    # the SPDX form needs setuptools >= 77 (PEP 639)
    (setuptools_req,) = [r for r in pyproject["build-system"]["requires"] if r.startswith("setuptools")]
    match = re.fullmatch(r"setuptools>=(\d+)(\.\d+)*", setuptools_req.replace(" ", ""))
    assert match is not None and int(match.group(1)) >= 77


@pytest.mark.parametrize("package", PACKAGES)
def test_py_typed_present_and_installed(pyproject, package):
    assert (ROOT / package / "py.typed").is_file()
    assert "py.typed" in pyproject["tool"]["setuptools"]["package-data"][package]


def test_density_data_is_package_data(pyproject):
    patterns = pyproject["tool"]["setuptools"]["package-data"]["edt_gym"]
    for name in ("electron_density.csv", "README.md"):
        path = ROOT / "edt_gym" / "physics" / "data" / name
        assert path.is_file()
        assert any(path.relative_to(ROOT / "edt_gym").match(p) for p in patterns), name


def test_changelog_follows_keep_a_changelog():
    text = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    assert text.startswith("# Changelog")
    assert "https://keepachangelog.com/" in text
    headings = re.findall(r"^## \[([^\]]+)\]", text, flags=re.MULTILINE)
    assert headings[:2] == ["Unreleased", "0.1.0"]


def _repository_text_files() -> list[Path]:
    files = []
    for dirpath, dirnames, filenames in os.walk(ROOT):
        dirnames[:] = [d for d in dirnames if d not in SKIP_DIRS and not d.startswith(".venv")]
        dirnames[:] = [d for d in dirnames if not d.endswith(".egg-info")]
        for name in filenames:
            path = Path(dirpath) / name
            data = path.read_bytes()
            if b"\0" in data:  # binary (zip, png)
                continue
            files.append(path)
    return files


def test_the_scan_sees_the_repository():
    names = {p.relative_to(ROOT).as_posix() for p in _repository_text_files()}
    assert {
        "README.md",
        "docs/model.md",
        "docs/derivation.md",
        "edt_gym/physics/kernel.py",
        "tests/conftest.py",
    } <= names


def test_no_file_links_outside_the_repository():
    offenders = []
    for path in _repository_text_files():
        text = path.read_text(encoding="utf-8", errors="replace")
        for number, line in enumerate(text.splitlines(), start=1):
            if any(f in line for f in FORBIDDEN):
                offenders.append(f"{path.relative_to(ROOT).as_posix()}:{number}: {line.strip()}")
    assert not offenders, "links to files a clone does not have:\n" + "\n".join(offenders)


def test_no_file_cites_the_external_spec_by_name():
    offenders = []
    for path in _repository_text_files():
        text = path.read_text(encoding="utf-8", errors="replace")
        for number, line in enumerate(text.splitlines(), start=1):
            if EXTERNAL_SPEC.search(line):
                offenders.append(f"{path.relative_to(ROOT).as_posix()}:{number}: {line.strip()}")
    assert not offenders, "cite docs/model.md (the repository's spec) instead:\n" + "\n".join(offenders)


def test_the_package_version_is_the_projects(pyproject):
    """docs/release.md: the version is bumped in pyproject.toml and edt_gym/__init__.py together."""
    import edt_gym

    assert edt_gym.__version__ == pyproject["project"]["version"]
