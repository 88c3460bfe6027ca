"""edt_lab._io: the folder lock (two runs into one folder: the second fails at once, in one line), atomic writes,
the output-folder check and the JSON reader; and train.py's run folder taking the lock (issue 27)."""

from __future__ import annotations

import contextlib
import io
import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from edt_lab import _io
from edt_lab._io import (
    LOCK_NAME,
    FolderLockedError,
    check_output_folder,
    holds_files,
    lock_folder,
    read_json_file,
    write_json_atomic,
)

HOLDER = (
    "import sys\n"
    "from edt_lab._io import lock_folder\n"
    "lock = lock_folder(sys.argv[1])\n"
    "print('held', flush=True)\n"
    "sys.stdin.read()\n"
)


@contextlib.contextmanager
def held_by_another_process(folder: Path):
    """``folder`` locked by a second Python process (as a second run would hold it) while the block runs."""
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(folder)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout.readline().strip() == "held"
        yield proc
    finally:
        proc.stdin.close()
        proc.wait(timeout=30)


def test_a_second_process_cannot_lock_a_held_folder(tmp_path):
    with held_by_another_process(tmp_path) as proc:
        with pytest.raises(
            FolderLockedError, match=rf"--out '{tmp_path}' is in use: another run \(process {proc.pid}\)"
        ):
            lock_folder(tmp_path, "--out")
    with lock_folder(tmp_path) as lock:  # released when the holder ends
        assert lock.held and (tmp_path / LOCK_NAME).is_file()
    assert not (tmp_path / LOCK_NAME).exists() and not holds_files(tmp_path)  # nothing left behind


def test_the_lock_of_a_killed_run_does_not_block_the_next(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(tmp_path)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout.readline().strip() == "held"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert (tmp_path / LOCK_NAME).is_file()  # left behind by kill -9 ...
    assert not holds_files(tmp_path)  # ... not counted as a run's file
    with lock_folder(tmp_path):  # ... and no longer locked: the kernel released it with the process
        pass


def test_the_lock_is_reentrant_within_a_process(tmp_path):
    outer = lock_folder(tmp_path)
    inner = lock_folder(tmp_path)
    inner.release()
    assert (tmp_path / LOCK_NAME).is_file()  # the outer holder still has it
    r = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from edt_lab._io import lock_folder; lock_folder(sys.argv[1])",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode != 0 and "is in use" in r.stderr
    outer.release()
    outer.release()  # twice is harmless
    assert not (tmp_path / LOCK_NAME).exists()


def test_lock_folder_refuses_a_missing_folder(tmp_path):
    with pytest.raises(ValueError, match=r"--work .*No such file"):
        lock_folder(tmp_path / "nope", "--work")


@pytest.mark.parametrize(
    ("path", "needle"),
    [
        ("", "--work is empty"),
        (" ", "--work is empty"),
        ("/proc/x", "system folder '/proc'"),
        ("/dev/shm/x", "system folder '/dev'"),
        ("/sys", "system folder '/sys'"),
    ],
)
def test_check_output_folder_refuses(path, needle):
    with pytest.raises(ValueError, match=needle):
        check_output_folder(path, "--work")


def test_check_output_folder_refuses_a_file_and_a_path_under_one(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(ValueError, match="is a file"):
        check_output_folder(tmp_path / "f", "--out")
    with pytest.raises(ValueError, match="lies under the file"):
        check_output_folder(tmp_path / "f" / "a" / "b", "--out")
    assert check_output_folder(tmp_path / "new" / "deep", "--out") == tmp_path / "new" / "deep"
    assert not (tmp_path / "new").exists()  # nothing created


def test_atomic_json_leaves_no_temporary_file(tmp_path, monkeypatch):
    target = tmp_path / "a.json"
    write_json_atomic(target, {"x": 1})
    assert json.loads(target.read_text()) == {"x": 1}

    def fail(*_a):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(_io.os, "replace", fail)
    with pytest.raises(OSError):
        write_json_atomic(target, {"x": 2})
    assert json.loads(target.read_text()) == {"x": 1}  # the old file is whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


@pytest.mark.parametrize(
    ("content", "needle"),
    [(b'{"a": ', "not valid JSON"), (b"[" * 50_000 + b"]" * 50_000, "nested too deeply"), (b"\xff", "cannot read")],
)
def test_read_json_file_names_the_file(tmp_path, content, needle):
    path = tmp_path / "s.json"
    path.write_bytes(content)
    with pytest.raises(ValueError, match=needle) as info:
        read_json_file(path, "settings file")
    assert str(path) in str(info.value)


def test_read_json_file_refuses_a_folder_and_a_large_file(tmp_path):
    with pytest.raises(ValueError, match="is not a file"):
        read_json_file(tmp_path, "settings file")
    big = tmp_path / "big.json"
    big.write_text(" " * 100 + "1")
    with pytest.raises(ValueError, match="more than 50"):
        read_json_file(big, "settings file", max_bytes=50)


# ------------------------------------------------------------------ train.py's run folder
def test_a_second_train_run_into_a_busy_folder_fails_at_once(tmp_path, monkeypatch):
    from edt_lab.training import cli

    def guard(*_a, **_k):
        raise AssertionError("the second run started building its model in a folder another run holds")

    monkeypatch.setattr("edt_lab.training.run.build", guard)
    out = tmp_path / "run"
    out.mkdir()
    argv = ["--algo", "ppo", "--scenario", "nominal", "--timesteps", "64", "--out", str(out), "--no-progress"]
    err = io.StringIO()
    with held_by_another_process(out):
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = cli.main(argv)
    assert rc == 2, err.getvalue()
    lines = err.getvalue().strip().splitlines()
    assert len(lines) == 1 and "is in use: another run" in lines[0] and str(out) in lines[0], lines
    assert sorted(p.name for p in out.iterdir()) == []  # the holder removed its lock file at exit; nothing written


def test_make_out_holds_the_folder_until_released(tmp_path):
    from edt_lab.training import folders
    from edt_lab.training.recipe import TrainError

    out = tmp_path / "a" / "run"
    created = folders.make_out(out)
    assert created == tmp_path / "a"
    probe = [sys.executable, "-c", "import sys; from pathlib import Path; from edt_lab.training import folders; "
             "folders.make_out(Path(sys.argv[1]))", str(out)]  # fmt: skip
    r = subprocess.run(probe, capture_output=True, text=True)
    assert r.returncode != 0 and "is in use" in r.stderr
    folders.release_out(out)
    assert subprocess.run(probe, capture_output=True, text=True).returncode == 0
    folders.make_out(out)
    folders.remove_created(created)  # a failed setup: lock released, folder gone
    assert not (tmp_path / "a").exists()
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / LOCK_NAME).write_text("123\n")  # what a killed run leaves
    folders.check_out(tmp_path / "b", False, False, False)  # not "already holds a run"
    (tmp_path / "b" / "model.zip").write_text("")
    with pytest.raises(TrainError, match="already holds a run"):
        folders.check_out(tmp_path / "b", False, False, False)
