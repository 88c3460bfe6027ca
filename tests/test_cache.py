"""The numba cache guard: cached machine code goes when any compiled source changes."""

from pathlib import Path

from edt_gym import _cache


def _package(tmp_path: Path) -> Path:
    pkg = tmp_path / "pkg"
    (pkg / "__pycache__").mkdir(parents=True)
    for name in _cache.COMPILED_MODULES:
        (pkg / name).write_text(f"# {name}\n")
    return pkg


def _cached_files(pkg: Path) -> list[Path]:
    files = [pkg / "__pycache__" / "task.transition_batch-1.py311.nbi", pkg / "__pycache__" / "kernel.x-2.py311.1.nbc"]
    for f in files:
        f.write_bytes(b"machine code")
    (pkg / "__pycache__" / "task.cpython-311.pyc").write_bytes(b"bytecode")
    return files


def test_cache_is_kept_while_the_sources_stay_the_same(tmp_path):
    pkg = _package(tmp_path)
    assert _cache.drop_stale_caches(pkg)  # first run: no stamp yet
    files = _cached_files(pkg)
    assert not _cache.drop_stale_caches(pkg)
    assert all(f.exists() for f in files)


def test_editing_one_compiled_module_drops_all_cached_machine_code(tmp_path):
    pkg = _package(tmp_path)
    _cache.drop_stale_caches(pkg)
    files = _cached_files(pkg)
    (pkg / "kernel.py").write_text("# kernel.py, edited\n")  # task.py's cache embeds the kernel
    assert _cache.drop_stale_caches(pkg)
    assert not any(f.exists() for f in files)
    assert (pkg / "__pycache__" / "task.cpython-311.pyc").exists()  # bytecode is not ours to drop
    assert not _cache.drop_stale_caches(pkg)  # stamped again


def test_an_unwritable_cache_location_is_left_alone(tmp_path):
    # (as root a chmod does not stop writes: a file where the directory should be does)
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    for name in _cache.COMPILED_MODULES:
        (pkg / name).write_text(f"# {name}\n")
    (pkg / "__pycache__").write_bytes(b"not a directory")
    assert _cache.drop_stale_caches(pkg)  # no exception
    assert (pkg / "__pycache__").read_bytes() == b"not a directory"
