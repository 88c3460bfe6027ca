"""distill.py: the probe rows of issue 27 -- damaged, foreign or out-of-range round files, damaged settings.json,
unknown MPPI options, unusable --work paths and a second distillation into a busy folder, each one line and exit
status 2 before any long work (a guard fails the test if the distillation gets as far as building its student)."""

from __future__ import annotations

import fcntl
import json
import os
from pathlib import Path

import numpy as np
import pytest

from edt_gym import scenarios
from edt_lab.distill import DaggerSettings, Round, round_path, save_round
from edt_lab.distill import cli as distill_cli
from edt_lab.distill.dagger import round_spec
from edt_lab.distill.dataset import load_round

# the command's settings for these tests: round files below are written for them
ARGS = ["--scenario", "saturated", "--rounds", "2", "--episodes", "2", "--epochs", "2", "--validation-episodes", "2"]
SETTINGS = DaggerSettings("saturated", rounds=2, episodes=2, epochs=2, validation_episodes=2)


@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if the distillation reaches its long work (building the student, labelling)."""

    def guard(*_a, **_k):
        raise AssertionError("the distillation started its work: the bad input was not caught before")

    monkeypatch.setattr("edt_lab.training.run.build", guard)
    monkeypatch.setattr("edt_lab.distill.dagger.collect_round", guard)


def run(argv: list[str], capsys) -> tuple[int, str]:
    rc = distill_cli.main(argv)
    return rc, capsys.readouterr().err


def one_line(rc: int, err: str, needle: str) -> None:
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("distill.py: error:"), err
    assert needle in err, err


def good_round(index: int = 0, n: int = 40, settings: DaggerSettings = SETTINGS) -> Round:
    """A round as the distillation of ``settings`` writes it (observations inside the space, labels in [-1, 1])."""
    spec = round_spec(settings, scenarios.get(settings.scenario).config, index)
    rng = np.random.default_rng(index)
    obs = rng.uniform(spec.obs_low, spec.obs_high, size=(n, len(spec.obs_low))).astype(np.float32)
    actions = rng.uniform(-1, 1, size=(n, 2)).astype(np.float32)
    return Round(index, spec.beta, obs, actions, spec.seeds, np.ones(len(spec.seeds), bool))


def write_npz(path: Path, **arrays) -> None:
    with path.open("wb") as fh:  # np.savez adds .npz to a name without it; through a handle it does not
        np.savez(fh, **arrays)


def arrays_of(r: Round) -> dict[str, np.ndarray]:
    return {
        "obs": r.obs,
        "actions": r.actions,
        "seeds": r.seeds,
        "expert_rows": r.expert_rows,
        "round": np.int64(r.index),
        "beta": np.float64(r.beta),
    }


def test_a_good_round_file_passes_the_check(tmp_path):
    path = save_round(tmp_path, good_round())
    spec = round_spec(SETTINGS, scenarios.get("saturated").config, 0)
    r = load_round(path, spec)
    assert r.index == 0 and r.obs.shape == (40, 11)


def _damaged(kind: str, path: Path) -> None:
    r = good_round()
    a = arrays_of(r)
    if kind == "truncated":
        save_round(path.parent, r)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
        return
    if kind == "empty":
        path.write_bytes(b"")
        return
    if kind == "nan-obs":
        a["obs"] = a["obs"].copy()
        a["obs"][3, 2] = np.nan
    elif kind == "nan-actions":
        a["actions"] = a["actions"].copy()
        a["actions"][0, 0] = np.nan
    elif kind == "1e30-obs":
        a["obs"] = a["obs"].copy()
        a["obs"][1, 0] = 1e30
    elif kind == "1e30-actions":
        a["actions"] = a["actions"].copy()
        a["actions"][1, 1] = 1e30
    elif kind == "inf-obs":
        a["obs"] = a["obs"].copy()
        a["obs"][1, 0] = np.inf
    elif kind == "action-too-large":
        a["actions"] = a["actions"].copy()
        a["actions"][1, 1] = 1.5
    elif kind == "other-seeds":
        a["seeds"] = r.seeds + 1000
    elif kind == "other-round":
        a["round"] = np.int64(1)
    elif kind == "other-beta":
        a["beta"] = np.float64(0.5)
    elif kind == "wrong-width":
        a["obs"] = a["obs"][:, :5]
    elif kind == "float64-obs":
        a["obs"] = a["obs"].astype(np.float64)
    elif kind == "object-obs":
        a["obs"] = np.array([[1.0], "x"], dtype=object)  # never loaded: allow_pickle=False
    elif kind == "missing-key":
        del a["expert_rows"]
    elif kind == "extra-key":
        a["payload"] = np.zeros(3)
    elif kind == "mismatched-rows":
        a["actions"] = a["actions"][:-1]
    elif kind == "no-labels":
        a["obs"], a["actions"] = a["obs"][:0], a["actions"][:0]
    elif kind == "too-many-labels":
        n = 2 * 498 + 1
        a["obs"] = np.zeros((n, 11), np.float32)
        a["actions"] = np.zeros((n, 2), np.float32)
    elif kind == "student-rows-in-round-0":
        a["expert_rows"] = np.array([True, False])
    elif kind == "seeds-2d":
        a["seeds"] = r.seeds[None, :]
    else:
        raise AssertionError(kind)
    write_npz(path, **a)


DAMAGES = [
    ("truncated", "truncated"),
    ("empty", "not a readable .npz"),
    ("nan-obs", "'obs' holds non-finite"),
    ("nan-actions", "'actions' holds non-finite"),
    ("1e30-obs", "leaves the observation space"),
    ("1e30-actions", "must lie in [-1, 1]"),
    ("inf-obs", "non-finite"),
    ("action-too-large", "must lie in [-1, 1]"),
    ("other-seeds", "another distillation"),
    ("other-round", "holds round 1, not 0"),
    ("other-beta", "planner share"),
    ("wrong-width", "observations of 5 entries"),
    ("float64-obs", "'obs' must be a 2-d float32"),
    ("object-obs", "'obs'"),
    ("missing-key", "missing ['expert_rows.npy']"),
    ("extra-key", "extra ['payload.npy']"),
    ("mismatched-rows", "same n"),
    ("no-labels", "n >= 1"),
    ("too-many-labels", "not a labelling round"),
    ("student-rows-in-round-0", "round 0 is the planner's own data"),
    ("seeds-2d", "'seeds' must be a 1-d int64"),
]


@pytest.mark.parametrize(("kind", "needle"), DAMAGES, ids=[d[0] for d in DAMAGES])
def test_a_bad_round_file_is_one_line_before_any_work(kind, needle, tmp_path, capsys, no_work):
    work = tmp_path / "w"
    work.mkdir()
    _damaged(kind, round_path(work, 0))
    rc, err = run([*ARGS, "--work", str(work)], capsys)
    one_line(rc, err, needle)
    assert "round-000.npz" in err


def test_a_later_round_of_another_seed_list_is_refused(tmp_path, capsys, no_work):
    work = tmp_path / "w"
    save_round(work, good_round(0))
    other = DaggerSettings("saturated", rounds=2, episodes=2, epochs=2, validation_episodes=2, seed=1)
    save_round(work, good_round(1, settings=other))
    rc, err = run([*ARGS, "--work", str(work)], capsys)
    one_line(rc, err, "another distillation")
    assert "round-001.npz" in err


def test_a_round_path_that_is_a_folder_is_refused_before_labelling(tmp_path, capsys, no_work):
    work = tmp_path / "w"
    round_path(work, 0).mkdir(parents=True)
    rc, err = run([*ARGS, "--work", str(work)], capsys)
    one_line(rc, err, "is not a file")


def test_a_round_after_a_missing_one_is_refused(tmp_path, capsys, no_work):
    work = tmp_path / "w"
    save_round(work, good_round(1))
    rc, err = run([*ARGS, "--work", str(work)], capsys)
    one_line(rc, err, "round 0 before it is missing")


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("[1, 2, 3]", "must hold a JSON object, got list"),
        ('{"scenario": "satur', "not valid JSON"),
        ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
        ("\xff\xfe", "cannot read"),
        ('{"scenario": "saturated"}', "other settings"),
    ],
    ids=["list", "truncated", "deep", "not-utf8", "other"],
)
def test_a_bad_settings_file_is_one_line(content, needle, tmp_path, capsys, no_work):
    work = tmp_path / "w"
    work.mkdir()
    path = work / "settings.json"
    if content == "\xff\xfe":
        path.write_bytes(b"\xff\xfe{")
    else:
        path.write_text(content)
    rc, err = run([*ARGS, "--work", str(work)], capsys)
    one_line(rc, err, needle)


def test_a_settings_file_of_these_settings_is_accepted(tmp_path, monkeypatch):
    from dataclasses import asdict

    work = tmp_path / "w"
    work.mkdir()
    (work / "settings.json").write_text(json.dumps(asdict(SETTINGS)))
    save_round(work, good_round(0))

    class Reached(Exception):
        pass

    def build(*_a, **_k):
        raise Reached

    monkeypatch.setattr("edt_lab.training.run.build", build)
    with pytest.raises(Reached):  # every check passed: the work starts
        distill_cli.main([*ARGS, "--work", str(work)])


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--mppi-option", "evil=1"], "MPPI has no such option"),
        (["--mppi-option", "samples=abc"], "samples"),
        (["--mppi-option", "samples=[1, 2]"], "samples"),
        (["--work", ""], "--work is empty"),
        (["--work", "   "], "--work is empty"),
        (["--work", "/proc/edt-distill"], "system folder '/proc'"),
        (["--work", "/sys/kernel/x"], "system folder '/sys'"),
    ],
)
def test_bad_arguments_are_one_line(extra, needle, capsys, no_work, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, err = run([*ARGS, *extra], capsys)
    one_line(rc, err, needle)
    assert list(tmp_path.iterdir()) == []  # nothing written, in particular not into the current folder


def test_a_work_folder_under_a_file_is_one_line(tmp_path, capsys, no_work):
    (tmp_path / "f").write_text("x")
    rc, err = run([*ARGS, "--work", str(tmp_path / "f" / "w")], capsys)
    one_line(rc, err, "lies under the file")
    rc, err = run([*ARGS, "--work", str(tmp_path / "f")], capsys)
    one_line(rc, err, "is a file")


def test_a_run_folder_that_is_a_file_is_one_line(tmp_path, capsys, no_work):
    (tmp_path / "w").mkdir()
    (tmp_path / "w" / "run").write_text("x")
    rc, err = run([*ARGS, "--work", str(tmp_path / "w")], capsys)
    one_line(rc, err, "is a file")


def test_a_noisy_scenario_names_the_distillation(capsys, tmp_path):
    rc, err = run(["--scenario", "noisy", "--work", str(tmp_path / "w")], capsys)
    one_line(rc, err, "the distillation needs a deterministic scenario")
    assert "trajectory reference" not in err


def test_a_second_distillation_into_a_busy_folder_fails_at_once(tmp_path, capsys, no_work):
    work = tmp_path / "w"
    work.mkdir()
    fd = os.open(work / ".lock", os.O_RDWR | os.O_CREAT)  # what a running distillation holds
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        rc, err = run([*ARGS, "--work", str(work)], capsys)
    finally:
        os.close(fd)
    one_line(rc, err, "is in use: another run")
    assert str(work) in err
