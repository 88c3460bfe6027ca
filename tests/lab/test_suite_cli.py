"""``edt-eval benchmark``: one-line errors before any episode, the reports, reruns that give the same JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest

from edt_lab.evaluation.cli import main
from edt_lab.suite.reference import ScenarioReference, save_references


def _run(capsys, *args: str) -> tuple[int, str, str]:
    code = main(["benchmark", *args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--policy", "nope"], "not a law"),
        (["--policy", "decoupling", "--scenarios", "nominal"], "not in suite v1"),
        (["--policy", "decoupling", "--suite", "7"], "unknown suite version"),
        (["--policy", "missing.zip"], "no model file"),
        (["--policy", "decoupling", "--mppi-episodes", "0"], "--mppi-episodes"),
        (["--policy", "decoupling", "--references", "nope.npz"], "no reference file"),
        (["--policy", "models/residual-decoupling-saturated.zip", "--scenarios", "coarse"], "no bundle flies"),
    ],
)
def test_bad_arguments_are_one_line_before_any_episode(capsys, tmp_path, args, needle):
    code, _, err = _run(capsys, *args, "--out", str(tmp_path / "b"), "--quiet")
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "b" / "benchmark.json").exists()


def test_a_reference_file_of_another_suite_version_is_refused(capsys, tmp_path):
    seeds = np.arange(90000, 90002, dtype=np.int64)
    ref = ScenarioReference(
        "coarse",
        seeds,
        np.zeros((2, 3, 2)),
        np.array([1.0, 1.0]),
        np.array([0.0, 0.0]),
        np.array([0.5, np.nan]),
        np.array([0.5, np.nan]),
    )
    save_references(tmp_path / "v2.npz", 2, {"coarse": ref})
    code, _, err = _run(capsys, "--policy", "zero", "--references", str(tmp_path / "v2.npz"), "--out", str(tmp_path))
    assert code == 2 and "versions never mix" in err


def test_the_reports_are_written_and_a_rerun_gives_the_same_json(capsys, tmp_path):
    args = ["--policy", "baseline", "--policy", "zero", "--scenarios", "coarse", "--quiet"]
    empty = tmp_path / "none.npz"  # no reference: the returns are reported, no normalised score
    save_references(
        empty,
        1,
        {
            "saturated": ScenarioReference(
                "saturated",
                np.array([1], dtype=np.int64),
                np.zeros((1, 3, 2)),
                np.array([1.0]),
                np.array([0.0]),
                np.array([np.nan]),
                np.array([np.nan]),
            )
        },
    )
    code, out, _ = _run(capsys, *args, "--references", str(empty), "--out", str(tmp_path / "a"))
    assert code == 0 and "benchmark.json" in out
    first = json.loads((tmp_path / "a" / "benchmark.json").read_text())
    block = first["scenarios"]["coarse"]
    assert block["reference"] is False and set(block["policies"]) == {"baseline", "zero"}
    assert block["policies"]["baseline"]["episodes"] == 20 and "score_iqm" not in block["policies"]["zero"]
    assert "| baseline | 1 × 20 |" in (tmp_path / "a" / "benchmark.md").read_text()
    code, _, err = _run(capsys, *args, "--references", str(empty), "--out", str(tmp_path / "a"))
    assert code == 2 and "--overwrite" in err  # an earlier report is never replaced silently
    code, _, _ = _run(capsys, *args, "--references", str(empty), "--out", str(tmp_path / "b"))
    assert (tmp_path / "b" / "benchmark.json").read_text() == (tmp_path / "a" / "benchmark.json").read_text()
