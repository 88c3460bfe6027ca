"""The house plan as facts: the layers' imports flow one way, and the public names live at the top level."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: A layer may import the layers before it in this list, never those after it.
LAYERS = ("edt_gym.physics", "edt_gym", "baselines", "edt_lab")
#: Third-party packages the physics must not import (it is numpy + numba only).
NOT_IN_PHYSICS = ("gymnasium", "torch", "stable_baselines3", "sb3_contrib", "ray", "pygame", "matplotlib")
SCRIPTS = ("train", "sweep")


def _modules(package: str) -> list[Path]:
    return sorted((ROOT / package.replace(".", "/")).rglob("*.py"))


def _imports(path: Path) -> set[str]:
    """Every module name an ``import`` or ``from ... import`` statement of ``path`` names (also inside functions)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def _layer_of(name: str) -> int | None:
    """Index in :data:`LAYERS` of the most specific layer that ``name`` belongs to (None: not ours)."""
    best = None
    for i, layer in enumerate(LAYERS):
        if name == layer or name.startswith(layer + "."):
            best = i if best is None or len(layer) > len(LAYERS[best]) else best
    return best


def test_the_scan_sees_every_layer():
    for layer in LAYERS:
        assert _modules(layer), layer
    assert ROOT / "edt_gym" / "physics" / "kernel.py" in _modules("edt_gym.physics")


@pytest.mark.parametrize("path", _modules("edt_gym.physics"), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_physics_imports_numpy_and_numba_not_gymnasium_torch_or_sb3(path):
    bad = sorted(n for n in _imports(path) if n.split(".")[0] in NOT_IN_PHYSICS)
    assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def _package_modules() -> list[Path]:
    return [p for layer in ("edt_gym", "baselines", "edt_lab") for p in _modules(layer)]


@pytest.mark.parametrize("path", _package_modules(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_imports_flow_one_way(path):
    dotted = ".".join(path.relative_to(ROOT).with_suffix("").parts)
    own = _layer_of(dotted)
    upward = sorted(n for n in _imports(path) if (layer := _layer_of(n)) is not None and layer > own)
    assert not upward, f"{dotted} (layer {LAYERS[own]}) imports a later layer: {upward}"


@pytest.mark.parametrize("path", [*_package_modules(), *sorted((ROOT / "benchmarks").glob("*.py"))],
                         ids=lambda p: p.relative_to(ROOT).as_posix())  # fmt: skip
def test_no_module_imports_a_script(path):
    assert not {n.split(".")[0] for n in _imports(path)} & set(SCRIPTS)


def test_the_scripts_are_thin():
    for name in SCRIPTS:
        tree = ast.parse((ROOT / f"{name}.py").read_text())
        defs = [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.ClassDef))]
        assert not defs, f"{name}.py defines {[d.name for d in defs]}: its code belongs in edt_lab"
        assert len((ROOT / f"{name}.py").read_text().splitlines()) <= 20


def test_the_checker_catches_an_upward_import(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from gymnasium import spaces\n    import edt_lab.training\n")
    assert {"gymnasium", "gymnasium.spaces", "edt_lab.training"} <= _imports(bad)
    assert _layer_of("edt_lab.training") > _layer_of("edt_gym.physics.kernel")
    assert _layer_of("edt_gym.physics.kernel") == 0 and _layer_of("edt_gym.env") == 1


def test_public_names_import_from_the_top_level():
    import baselines
    import edt_gym
    from edt_gym import Circuit, EDTModel, EDTParams, Field, RandomRanges  # the model specification's API names
    from edt_gym.physics.circuit import CircuitModel  # noqa: F401  (the physics' own names stay importable)

    assert EDTModel().params == EDTParams()
    assert Field().kappa_varies is False and isinstance(Circuit(), Circuit)
    assert RandomRanges() == edt_gym.RandomRanges()
    for name in edt_gym.__all__:
        assert hasattr(edt_gym, name), name
    assert edt_gym.EnvConfig().task == "stabilize"
    for name in ("DecouplingController", "ModelFollowingController", "ControllerPolicy", "ZeroPolicy", "RandomPolicy"):
        assert hasattr(baselines, name), name


def test_the_module_paths_before_the_move_are_gone():
    """The aliases of the old module paths (``edt_gym.MOVED_MODULES``) were used by nothing outside the tests."""
    import importlib

    import edt_gym

    assert not hasattr(edt_gym, "MOVED_MODULES")
    for old in ("edt_gym.params", "edt_gym.task", "edt_gym.kernel", "edt_gym.dynamics"):
        with pytest.raises(ModuleNotFoundError):
            importlib.import_module(old)
