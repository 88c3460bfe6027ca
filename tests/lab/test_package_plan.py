"""The training and sweep packages' plan: the seed plan and the recipes defined once, each command resolving its
scenario once, trials running the training package (not a script), the scripts thin."""

import ast
import json
from pathlib import Path

import pytest

import edt_lab.training
from edt_gym import scenarios
from edt_lab import seeds
from edt_lab.training import recipe

ROOT = Path(__file__).parents[2]
PLAN_VALUES = {seeds.VALIDATION_SEED, seeds.HELD_OUT_SEED}


def _sources() -> list[Path]:
    return sorted([*(ROOT / "edt_lab").rglob("*.py"), *(ROOT / "benchmarks").glob("*.py"), ROOT / "train.py"])


def test_the_seed_plan_is_defined_once():
    """No module but edt_lab/seeds.py names a seed of the plan (was: 1_000_000 under three names, 90_000 under
    two, 50_000 in the sweep)."""
    found = []
    for path in _sources():
        if path == ROOT / "edt_lab" / "seeds.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and type(node.value) is int and node.value in PLAN_VALUES:
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {node.value}")
            if isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant):
                for target in node.targets:
                    name = getattr(target, "id", "")
                    if ("SEED" in name or "OFFSET" in name) and "MAX" not in name:
                        found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {name}")
    assert not found, found


def test_the_recipes_are_package_data_read_by_the_one_loader():
    """edt-train and edt-sweep outside the checkout: the recipes live in the package (was: ROOT/hyperparams)."""
    package = Path(edt_lab.training.__file__).parent
    assert Path(str(recipe.RECIPES)).resolve() == package / "hyperparams"
    for algo in ("sac", "td3", "ppo"):
        assert (package / "hyperparams" / f"{algo}.yml").is_file()
        assert recipe.load_hyperparams(algo, "saturated", [])["residual_scale"] > 0
    assert not (ROOT / "hyperparams" / "ppo.yml").exists()  # one copy of each recipe


def test_train_and_sweep_parse_overrides_alike():
    """One parser: "1e-4" is a float for both (was: a float for train, a string for the sweep)."""
    from edt_lab.sweep import cli as sweep

    argv = ["--scenario", "nominal", "--residual", "none", "--seeds", "1", "--episodes", "2", "--no-mppi"]
    argv += ["--out", "unused", "--hyperparams", "learning_rate=1e-4", "--mppi-option", "temperature=1e-4"]
    settings, _ = sweep.settings_from_args(sweep.build_parser().parse_args(argv))
    assert (
        settings.recipes["nominal"]["learning_rate"]
        == 1e-4
        == recipe.parse_overrides(["learning_rate=1e-4"])["learning_rate"]
    )
    assert settings.mppi_options == {"temperature": 1e-4}


def _count_gets(monkeypatch) -> list[str]:
    calls: list[str] = []
    real = scenarios.get

    def counted(name):
        calls.append(name)
        return real(name)

    monkeypatch.setattr(scenarios, "get", counted)
    monkeypatch.setattr(scenarios, "make", lambda *a, **k: pytest.fail("scenario built by name again"))
    return calls


def test_train_resolves_its_scenario_once(tmp_path, monkeypatch):
    """plan_run looks the scenario up once and passes the object on (was: 5 look-ups along train())."""
    from edt_lab.training import cli
    from edt_lab.training.run import plan_run

    args = cli.build_parser().parse_args(["--algo", "ppo", "--scenario", "noisy", "--out", str(tmp_path / "run")])
    cli.check_args(args)
    request = cli.request_from_args(args, "train.py", "train.py")
    calls = _count_gets(monkeypatch)
    plan = plan_run(request)
    assert calls == ["noisy"] and plan.scenario.name == "noisy" and plan.env_json["observation_noise"] == 0.01
    assert not (tmp_path / "run").exists()  # planning writes nothing
    with pytest.raises(AttributeError):
        plan.n_envs = 3  # frozen: nothing changes the settings after they are resolved


def test_sweep_resolves_each_scenario_once(tmp_path, monkeypatch):
    """settings_from_args looks each scenario up once (was: 7 look-ups along the sweep's route)."""
    from edt_lab.sweep import cli as sweep

    argv = ["--scenario", "nominal", "track-nominal", "nominal", "--seeds", "1", "--episodes", "2", "--no-mppi"]
    args = sweep.build_parser().parse_args([*argv, "--out", str(tmp_path / "sweep")])
    calls = _count_gets(monkeypatch)
    settings, runs = sweep.settings_from_args(args)
    assert calls == ["nominal", "track-nominal", "nominal"]  # as given; the duplicate is dropped after
    assert [s.name for s in settings.scenarios] == ["nominal", "track-nominal"]
    assert {r.scenario for r in runs} == {"nominal", "track-nominal"}


@pytest.mark.parametrize("script", ["train.py", "sweep.py"])
def test_the_scripts_are_thin(script):
    """train.py and sweep.py: the main import and its call, nothing else."""
    tree = ast.parse((ROOT / script).read_text())
    imports = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    defs = [n for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef, ast.Assign))]
    assert len(imports) == 2 and not defs
    assert json.dumps([getattr(n, "module", None) for n in imports]).count("edt_lab.") == 1


def test_the_plan_returns_its_notes_and_prints_nothing(tmp_path, capsys):
    """plan_run's notes (steps rounded to whole rollouts, an unused residual_cost) are data; train() prints them."""
    from edt_lab.training import cli
    from edt_lab.training.run import plan_run

    argv = ["--algo", "ppo", "--scenario", "noisy", "--residual", "none", "--timesteps", "1000"]
    args = cli.build_parser().parse_args([*argv, "--hyperparams", "residual_cost=2", "--out", str(tmp_path / "r")])
    cli.check_args(args)
    plan = plan_run(cli.request_from_args(args, "train.py", "train.py"))
    assert capsys.readouterr().out == ""
    assert len(plan.notes) == 2 and "not applied" in plan.notes[0]
    assert f"{plan.steps} steps (asked 1000)" in plan.notes[1] and plan.steps > 1000
