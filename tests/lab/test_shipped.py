"""The shipped agents: package data of edt_lab, found by name by every command that takes a model."""

import json
from fnmatch import fnmatch
from pathlib import Path

import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    tomllib = pytest.importorskip("tomli")

import edt_lab
from edt_lab.agents.shipped import MODELS, resolve_agent, shipped_agent, shipped_agents
from edt_lab.evaluation.cli import main
from edt_lab.suite.benchmark import parse_methods

ROOT = Path(__file__).parents[2]


def test_the_shipped_agents_are_package_data_and_the_checkouts_models_folder_is_the_same_folder():
    assert MODELS.parent == Path(edt_lab.__file__).resolve().parent
    assert (ROOT / "models").resolve() == MODELS
    names = shipped_agents()
    assert "residual-decoupling-saturated" in names and "residual-allocation-3d-inclined-3d" in names
    assert len(names) == len(list(MODELS.glob("*.zip")))  # every zip has its config
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["edt_lab"]
    for path in MODELS.iterdir():  # each file of the folder goes into the wheel
        assert any(fnmatch(f"models/{path.name}", glob) for glob in data), path.name


def test_a_name_resolves_to_its_bundle_and_anything_else_is_left_as_given():
    assert shipped_agent("residual-decoupling-saturated") == MODELS / "residual-decoupling-saturated.zip"
    assert resolve_agent("residual-decoupling-saturated") == str(MODELS / "residual-decoupling-saturated.zip")
    assert resolve_agent("decoupling") == "decoupling"
    assert resolve_agent("somewhere/else.zip") == "somewhere/else.zip"
    with pytest.raises(ValueError, match=r"no shipped agent 'residual-nothing'.*residual-decoupling-saturated"):
        shipped_agent("residual-nothing")
    with pytest.raises(TypeError, match="name"):
        shipped_agent(3)


def test_edt_eval_env_takes_a_shipped_agent_by_name(tmp_path, capsys):
    out = tmp_path / "env.json"
    rc = main(["env", "--policy", "residual-decoupling-saturated", "--episodes", "1", "--seed", "90000",
               "--json", str(out), "--quiet"])  # fmt: skip
    assert rc == 0
    report = json.loads(out.read_text())
    assert report["scenario"] == "saturated"  # the bundle's own scenario, read from its config
    assert list(report["policies"]) == ["residual-decoupling-saturated"]
    capsys.readouterr()
    assert main(["env", "--policy", "residual-nothing", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "unknown policy 'residual-nothing'" in err and "edt-eval agents" in err and err.count("\n") == 1


def test_edt_eval_agents_lists_every_shipped_agent_with_its_scenario(capsys):
    assert main(["agents"]) == 0
    text = capsys.readouterr().out
    for name in shipped_agents():
        assert name in text
    assert "inclined-3d" in text and "allocation-3d" in text


def test_the_benchmark_takes_names_and_a_name_with_scenario():
    one, per = parse_methods(["residual-decoupling-saturated", "ppo=residual-decoupling-{scenario}"])
    assert one.label == "residual-decoupling-saturated" and one.bundles == (
        str(MODELS / "residual-decoupling-saturated.zip"),
    )
    assert per.label == "ppo" and per.bundles == (str(MODELS / "residual-decoupling-{scenario}.zip"),)
    with pytest.raises(ValueError, match="shipped agent"):
        parse_methods(["residual-nothing"])
