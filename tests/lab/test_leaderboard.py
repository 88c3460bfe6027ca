"""The leaderboard: generated from committed benchmark reports; the page and the README are what they give."""

import json
from pathlib import Path

import pytest

from edt_lab.suite.leaderboard import (
    generated_pages,
    headline_table,
    leaderboard_page,
    load_entries,
    replace_block,
)

ROOT = Path(__file__).parents[2]


def _agg(iqm, **extra):
    return {"iqm": iqm, "iqm_ci": [iqm - 0.1, iqm + 0.1], "mean": iqm, "mean_ci": [iqm - 0.2, iqm + 0.2],
            "optimality_gap": 1 - iqm, "optimality_gap_ci": [0.0, 1.0], "p_improvement": 0.5,
            "p_improvement_ci": [0.4, 0.6], **extra}  # fmt: skip


def _row(ret, score=None):
    row = {"runs": 1, "episodes": 2, "return_iqm": ret}
    if score is not None:
        row["score_iqm"] = score
    return row


def _result(policies=("baseline", "mppi", "agent=a-{scenario}.zip", "reference"), suite=1):
    return {
        "suite": suite,
        "scenarios": {
            "saturated": {
                "env_id": "edt_gym/Saturated-v0",
                "baseline": "constrained-decoupling",
                "reference": True,
                "seeds": [90000, 90001],
                "policies": {
                    "baseline": _row(-5000, 0.0),
                    "mppi": _row(-2500, 0.7),
                    "agent": _row(-2000, 0.8),
                    "reference": _row(-1500, 1.0),
                },
            },
            "coarse": {
                "env_id": "edt_gym/Coarse-v0",
                "baseline": "constrained-decoupling",
                "reference": True,
                "seeds": [90000, 90001],
                "policies": {"baseline": _row(-400, 0.0), "mppi": _row(-390, 0.1), "reference": _row(-240, 1.0)},
            },
        },
        "aggregate": {
            "scenarios": ["saturated", "coarse"],
            "methods": {
                "baseline": _agg(0.0, episodes=2),
                "mppi": _agg(0.4, episodes=2),
                "reference": _agg(1.0, episodes=2),
            },
            "not_aggregated": {"agent": "not on every scored scenario's episodes"},
            "partial": {"agent": _agg(0.8, scenarios=["saturated"], episodes=2)},
        },
        "settings": {"policies": list(policies), "mppi_episodes": 2, "references_sha256": "x"},
    }


def _write(folder, name, result, command=None):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{name}.json").write_text(json.dumps(result))
    policies = " ".join(f"--policy {p}" for p in result["settings"]["policies"])
    command = command or f"edt-eval benchmark {policies} --out runs/x"
    (folder / f"{name}.md").write_text(f"# edt-gym benchmark\n\n`{command}` — x86_64, 2 CPUs, Python 3.11.7, "
                                       "2026-12-24T14:00:00+00:00, 1234 s.\n\n## rest\n")  # fmt: skip


def test_the_tables_are_the_reports_figures_with_the_command_that_produced_them(tmp_path):
    _write(tmp_path, "v1-all", _result())
    (entry,) = load_entries(tmp_path)
    assert entry.wall_clock_s == 1234 and entry.machine == "x86_64, 2 CPUs, Python 3.11.7"
    page = leaderboard_page([entry])
    assert (
        "`edt-eval benchmark --policy baseline --policy mppi --policy agent=a-{scenario}.zip --policy reference" in page
    )
    lines = page.splitlines()
    ranked = [line.split(" | ")[0].lstrip("| ") for line in lines if line.startswith("| ") and " of 2 |" in line]
    assert ranked == ["reference", "agent", "mppi", "baseline"]  # by IQM
    assert "| agent | 1 of 2 | 2 | 0.80 [0.70, 0.90]" in page  # an agent of one scenario: over its own
    assert "| `coarse` | constrained-decoupling, -400 | 0.00 | 0.10 |  | 1.00 |" in page
    table = headline_table([entry], {"mppi": "MPPI", "agent": "agent"})
    assert "| `saturated` | constrained-decoupling (-5000) | 0.70 | 0.80 | -1500 |" in table
    assert table.splitlines()[-1] == "| **IQM over the suite** | 0 | **0.40** | **0.80** (1) | 1 |"
    with pytest.raises(ValueError, match="no report has the policy 'nope'"):
        headline_table([entry], {"nope": "x"})


def test_bad_report_folders_are_refused_naming_the_file(tmp_path):
    with pytest.raises(ValueError, match="no benchmark report"):
        load_entries(tmp_path)
    _write(tmp_path / "a", "r", _result(), command="edt-eval benchmark --policy baseline --out runs/x")
    with pytest.raises(ValueError, match=r"r\.json: its policies are not those of the command"):
        load_entries(tmp_path / "a")
    _write(tmp_path / "b", "r", _result())
    (tmp_path / "b" / "r.md").write_text("# x\n\nnot a run record\n")
    with pytest.raises(ValueError, match=r"r\.md: its third line"):
        load_entries(tmp_path / "b")
    _write(tmp_path / "c", "r1", _result())
    _write(tmp_path / "c", "r2", _result(suite=2))
    with pytest.raises(ValueError, match="versions never mix"):
        load_entries(tmp_path / "c")
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "r.json").write_text(json.dumps(_result()))
    with pytest.raises(ValueError, match=r"no report r\.md"):
        load_entries(tmp_path / "d")


def test_a_block_is_replaced_between_its_markers_only():
    text = "a\n<!-- t: generated -->\nold\nlines\n<!-- /t -->\nb\n"
    assert replace_block(text, "t", "new") == "a\n<!-- t: generated -->\nnew\n<!-- /t -->\nb\n"
    with pytest.raises(ValueError, match="no <!-- u:"):
        replace_block(text, "u", "new")


def test_the_leaderboard_page_and_the_readme_table_are_what_the_committed_reports_give():
    """docs/leaderboard.md and README.md's headline table, regenerated from docs/results/leaderboard/*.json + .md
    (python benchmarks/leaderboard.py writes them)."""
    for path, text in generated_pages(ROOT).items():
        assert path.read_text(encoding="utf-8") == text, f"{path.name}: run python benchmarks/leaderboard.py"
