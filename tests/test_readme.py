"""The README's Quickstart code block runs and prints exactly the output the README shows; its install block and
two commands are .ci/run's; the video block of docs/getting-started.md runs as written."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]


def _section(text: str, title: str) -> str:
    start = text.index(f"## {title}\n")
    end = text.find("\n## ", start + 1)
    return text[start : end if end != -1 else len(text)]


def test_quickstart_block_runs_and_prints_what_the_readme_shows():
    section = _section((ROOT / "README.md").read_text(), "Quickstart")
    code = re.search(r"```python\n(.*?)```", section, re.S)
    shown = re.search(r"```text\n(.*?)```", section, re.S)
    assert code and shown, "the Quickstart needs a python block and its output as a text block"
    assert code.start() < shown.start()
    proc = subprocess.run(
        [sys.executable, "-c", code.group(1)], cwd=ROOT, capture_output=True, text=True, timeout=300, check=False
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == shown.group(1)


def test_ci_runs_the_readme_install_block_and_commands_line_for_line():
    """.ci/run executes the README's install block and its two commands, in order and as written."""
    readme = (ROOT / "README.md").read_text()
    install = re.search(r"```bash\n(.*?)```", _section(readme, "Install"), re.S)
    commands = re.search(r"```bash\n(.*?)```", _section(readme, "The two commands"), re.S)
    assert install and commands
    wanted = [line.strip() for line in install.group(1).splitlines() if line.strip()]
    wanted += [line.split("#")[0].strip() for line in commands.group(1).splitlines() if line.strip()]
    assert any(line.startswith("python3 -m venv") for line in wanted), "the install block starts a venv"
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    position = -1
    for line in wanted:
        assert line in ci[position + 1 :], f".ci/run does not run the README's {line!r} (in order)"
        position = ci.index(line, position + 1)


@pytest.mark.slow
def test_video_block_writes_the_episode_it_names(tmp_path):
    """The "Recording a video" block of docs/getting-started.md, run as written in an empty folder, writes
    videos/edt-episode-0.mp4."""
    import pytest

    pytest.importorskip("moviepy", reason="the [video] extra is not installed")
    page = (ROOT / "docs" / "getting-started.md").read_text()
    code = re.search(r"```python\n(.*?)```", _section(page, "Recording a video"), re.S)
    assert code
    proc = subprocess.run(
        [sys.executable, "-c", code.group(1)], cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False
    )
    assert proc.returncode == 0, proc.stderr
    video = tmp_path / "videos" / "edt-episode-0.mp4"
    assert video.is_file() and video.stat().st_size > 1000


def _pytest_collect(*args: str) -> str:
    """The output of `python -m pytest -q --collect-only` on this file with these arguments (a second or so)."""
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "--collect-only", "-p", "no:cacheprovider", *args, __file__],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout


def test_the_readme_test_command_is_the_quick_loop_and_says_how_long():
    """`python -m pytest -q` leaves the slow tests out (and says so), `--runslow` runs them; the README states the
    quick loop's time and the whole-suite command with its time; .ci/run runs the slow ones after the README's
    command, and .ci/portability runs its exact-equality tests with the slow ones."""
    from conftest import WHOLE_SUITE

    slow = "test_video_block_writes_the_episode_it_names"
    quick = _pytest_collect()
    assert slow not in quick and re.search(r"\d+ deselected", quick), quick
    assert f"the whole suite: {WHOLE_SUITE}" in quick, quick
    assert slow in _pytest_collect("--runslow") and slow in _pytest_collect("-m", "slow")

    section = _section((ROOT / "README.md").read_text(), "The two commands")
    commands = re.search(r"```bash\n(.*?)```", section, re.S)
    assert commands and "python -m pytest -q " in commands.group(1)
    text = " ".join(section[commands.end() :].split())
    assert re.search(r"`python -m pytest -q` is the quick loop \([^)]*about \d+ min on 2 cores", text), text
    assert re.search(rf"`{re.escape(WHOLE_SUITE)}` \([^)]*about \d+(–\d+)? min on 2 cores", text), text

    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert ci.index("python -m pytest -q --runslow -m slow || slow_rc=$?") > ci.index("python -m pytest -q")
    portability = (ROOT / ".ci" / "portability").read_text()
    assert 'python -m pytest -q -p no:cacheprovider --runslow "${TESTS[@]}"' in portability
