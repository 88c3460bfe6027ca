"""The numba cache guard: cached machine code goes when any compiled source changes."""

import io
import re
from pathlib import Path

import numba
import pytest
from numba.core import event

from edt_gym import _cache


def _package(tmp_path: Path) -> Path:
    pkg = tmp_path / "pkg"
    (pkg / "__pycache__").mkdir(parents=True)
    for name in _cache.COMPILED_MODULES:
        (pkg / name).parent.mkdir(parents=True, exist_ok=True)
        (pkg / name).write_text(f"# {name}\n")
    return pkg


def _cached_files(pkg: Path) -> list[Path]:
    (pkg / "physics" / "__pycache__").mkdir(exist_ok=True)
    files = [
        pkg / "__pycache__" / "transition.transition_batch-1.py311.nbi",
        pkg / "physics" / "__pycache__" / "kernel.x-2.py311.1.nbc",
    ]
    for f in files:
        f.write_bytes(b"machine code")
    (pkg / "__pycache__" / "transition.cpython-311.pyc").write_bytes(b"bytecode")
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
    (pkg / "physics" / "kernel.py").write_text("# kernel.py, edited\n")  # task.py's cache embeds the kernel
    assert _cache.drop_stale_caches(pkg)
    assert not any(f.exists() for f in files)
    assert (pkg / "__pycache__" / "transition.cpython-311.pyc").exists()  # bytecode is not ours to drop
    assert not _cache.drop_stale_caches(pkg)  # stamped again


def test_an_unwritable_cache_location_is_left_alone(tmp_path):
    # (as root a chmod does not stop writes: a file where the directory should be does)
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    for name in _cache.COMPILED_MODULES:
        (pkg / name).parent.mkdir(parents=True, exist_ok=True)
        (pkg / name).write_text(f"# {name}\n")
    (pkg / "__pycache__").write_bytes(b"not a directory")
    assert _cache.drop_stale_caches(pkg)  # no exception
    assert (pkg / "__pycache__").read_bytes() == b"not a directory"


# ------------------------------------------------------------------ the first-use notice
@pytest.fixture(autouse=True)
def _without_the_package_notice():
    """Unregister the notice importing edt_gym installed, so that only each test's own one speaks."""
    installed = [n for n in event._registered["numba:compile"] if isinstance(n, _cache.CompileNotice)]
    for n in installed:
        event.unregister("numba:compile", n)
    yield
    for n in installed:
        event.register("numba:compile", n)


def _fake_kernel():
    """A fresh (uncompiled) numba function that the notice takes for one of the package's."""

    def edt_fake_add(a, b):
        return a + b

    edt_fake_add.__module__ = "edt_gym.fake_kernels"
    edt_fake_add.__qualname__ = "edt_fake_add"
    return numba.njit(cache=False)(edt_fake_add)


def test_the_notice_speaks_when_a_kernel_compiles_and_not_when_it_is_compiled(monkeypatch):
    monkeypatch.setenv(_cache.NOTICE_ENV, "1")
    out = io.StringIO()
    notice = _cache.CompileNotice(stream=out)
    f = _fake_kernel()
    with event.install_listener("numba:compile", notice):
        f(1.0, 2.0)  # a compile (a cache miss): header and one line
        first = out.getvalue()
        f(3.0, 4.0)  # compiled already: silent
        assert out.getvalue() == first
        f(1, 2)  # another signature: counted in the totals, no second line (each function listed once)
        assert out.getvalue() == first
    lines = out.getvalue().splitlines()
    assert lines[0] == _cache.NOTICE_HEADER
    assert len(lines) == 2 and lines.count(_cache.NOTICE_HEADER) == 1
    assert re.fullmatch(r"edt-gym:   fake_kernels\.edt_fake_add: \d+\.\d s", lines[1])
    notice._done()
    assert re.fullmatch(r"edt-gym: compiled 2 functions in \d+\.\d s; .*", out.getvalue().splitlines()[-1])


@pytest.mark.parametrize("setting", ["0", None])
def test_the_notice_is_silent_when_switched_off_or_a_short_compile_goes_to_a_file(monkeypatch, setting):
    if setting is None:
        monkeypatch.delenv(_cache.NOTICE_ENV, raising=False)  # default: at once on a terminal only; StringIO is not one
    else:
        monkeypatch.setenv(_cache.NOTICE_ENV, setting)
    out = io.StringIO()
    notice = _cache.CompileNotice(stream=out, delay=60.0)  # a compile far shorter than the delay
    with event.install_listener("numba:compile", notice):
        _fake_kernel()(1.0, 2.0)
    notice._done()
    assert out.getvalue() == ""


@pytest.mark.parametrize("setting", ["auto", None])
def test_a_long_compile_speaks_on_a_stream_that_is_not_a_terminal(monkeypatch, setting):
    """stderr redirected to a file or a pipe: a compile longer than the delay speaks (once), then every later one."""
    if setting is None:
        monkeypatch.delenv(_cache.NOTICE_ENV, raising=False)
    else:
        monkeypatch.setenv(_cache.NOTICE_ENV, setting)
    assert _cache.notice_mode(io.StringIO()) == "late"
    out = io.StringIO()
    notice = _cache.CompileNotice(stream=out, delay=0.0)  # every compile is "long"
    f, g = _fake_kernel(), _fake_kernel()
    with event.install_listener("numba:compile", notice):
        f(1.0, 2.0)
        notice.delay = 60.0  # spoken once: later compiles speak at once, whatever their length
        g(1.0, 2.0)
    notice._done()
    lines = out.getvalue().splitlines()
    assert lines[0] == _cache.NOTICE_HEADER and lines.count(_cache.NOTICE_HEADER) == 1
    assert len(lines) == 3  # header, f's line, the totals: g has f's name, so it is counted, not listed again
    assert re.fullmatch(r"edt-gym:   fake_kernels\.edt_fake_add: \d+\.\d s", lines[1])
    assert re.fullmatch(r"edt-gym: compiled 2 functions in \d+\.\d s; .*", lines[2])


def test_the_header_gives_one_estimate_that_the_docs_repeat():
    """The estimate is stated once, in the header; README and getting-started quote that header, not another figure."""
    root = Path(__file__).resolve().parents[2]
    assert _cache.NOTICE_HEADER in (root / "docs" / "getting-started.md").read_text()
    readme = (root / "README.md").read_text()
    assert "about 1 min on 2 cores" in readme and "about 30 s" not in readme


def test_the_notice_ignores_other_packages_functions(monkeypatch):
    monkeypatch.setenv(_cache.NOTICE_ENV, "1")
    out = io.StringIO()
    notice = _cache.CompileNotice(stream=out)
    with event.install_listener("numba:compile", notice):
        numba.njit(cache=False)(lambda a: a + 1)(1.0)
    assert out.getvalue() == ""


def test_importing_the_package_installs_the_notice():
    import edt_gym  # noqa: F401

    assert _cache._NOTICE is not None
    assert _cache.install_compile_notice() is _cache._NOTICE  # once per process
