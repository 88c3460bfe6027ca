"""Cold and warm start of the two commands: wall and CPU time of ``edt-eval paper`` and of the tests.

A cold run has an empty numba cache (a fresh ``NUMBA_CACHE_DIR``), as a fresh clone or a CI job
has: numba compiles every kernel the command needs.  The warm run repeats the command with the
cache the cold run filled.  CPU time (user + sys of the child processes, s) is reported beside the
wall time because the machine may be shared: on a loaded machine the wall time grows, the CPU
time much less.  Each command runs with ``EDT_GYM_COMPILE_NOTICE=1``, so its first-use notice
(``edt_gym._cache.CompileNotice``) shows in the captured stderr; the notice lines are kept.

``--ref GITREF`` measures another commit too, side by side in the same run (a temporary
``git worktree`` of it, removed afterwards), e.g. the commit before a change.

    python benchmarks/cold_start.py [--what paper,tests] [--caches cold,warm] [--tests-args "-x tests/env/test_env.py"]
        [--paper-args "--orbits 3"] [--ref GITREF] [--out cold_start.json [--overwrite]] [--timeout 3600]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import resource
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, NoReturn

ROOT = Path(__file__).resolve().parents[1]
WHATS = ("paper", "tests")
CACHES = ("cold", "warm")
NOTICE_PREFIX = "edt-gym:"
_EDT_EVAL = "import sys; from edt_lab.evaluation.cli import main; sys.exit(main(sys.argv[1:]))"


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2, no usage block)."""

    def error(self, message: str) -> NoReturn:
        _fail(message)


def _fail(message: str) -> NoReturn:
    print(f"cold_start.py: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def _choices(value: str, allowed: tuple[str, ...], option: str) -> list[str]:
    items = [v.strip() for v in value.split(",") if v.strip()]
    bad = [v for v in items if v not in allowed]
    if not items or bad:
        _fail(f"{option} takes a comma-separated list of {', '.join(allowed)}, got {value!r}")
    return list(dict.fromkeys(items))


def _split(value: str, option: str) -> list[str]:
    try:
        return shlex.split(value)
    except ValueError as e:
        _fail(f"{option} is not a valid shell-quoted argument list ({e}): {value!r}")


def _git(*args: str, cwd: Path = ROOT) -> str:
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True).stdout.strip()


def _resolve_ref(ref: str) -> str:
    try:
        return _git("rev-parse", "--verify", "--quiet", f"{ref}^{{commit}}")
    except (subprocess.CalledProcessError, FileNotFoundError):
        _fail(f"--ref {ref!r} is not a commit of the repository at {ROOT}")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The checked arguments (every check before any long work: one line on stderr and exit 2 otherwise)."""
    p = _Parser(description=__doc__.splitlines()[0])
    p.add_argument("--what", default="paper,tests", help="comma-separated: paper (edt-eval paper), tests (pytest)")
    p.add_argument("--caches", default="cold,warm", help="comma-separated: cold (empty cache), warm (after cold)")
    p.add_argument("--tests-args", default="", help="extra pytest arguments, e.g. \"-m 'not slow'\" or a subset")
    p.add_argument("--paper-args", default="", help='extra edt-eval paper arguments, e.g. "--orbits 0.5"')
    p.add_argument("--ref", help="also measure this commit (a temporary git worktree of it)")
    p.add_argument("--out", type=Path, help="write the results as JSON here")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--timeout", type=float, default=3600.0, help="per command, s")
    args = p.parse_args(argv)
    args.what = _choices(args.what, WHATS, "--what")
    args.caches = _choices(args.caches, CACHES, "--caches")
    if args.caches == ["warm"]:
        _fail("--caches warm needs cold too (the warm run reuses the cache the cold run filled)")
    args.tests_argv = _split(args.tests_args, "--tests-args")
    args.paper_argv = _split(args.paper_args, "--paper-args")
    if not (args.timeout > 0 and args.timeout < float("inf")):
        _fail(f"--timeout must be a positive number of seconds, got {args.timeout!r}")
    if args.out is not None:
        if args.out.exists() and not args.overwrite:
            _fail(f"{args.out} exists; pass --overwrite to replace it")
        if args.out.is_dir():
            _fail(f"--out {args.out} is a directory")
        parent = args.out.resolve().parent
        if not parent.is_dir() or not os.access(parent, os.W_OK):
            _fail(f"--out {args.out}: the folder {parent} does not exist or is not writable")
    args.ref_commit = _resolve_ref(args.ref) if args.ref else None
    return args


def machine() -> dict[str, Any]:
    """CPU model, cores, load averages and versions of the machine."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu_model": model,
        "cores": os.cpu_count(),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "platform": platform.platform(),
        "python": platform.python_version(),
    }


def _children_cpu() -> tuple[float, float]:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime, r.ru_stime


def run_once(argv: list[str], cwd: Path, env: dict[str, str], timeout: float) -> dict[str, Any]:
    """Run ``argv`` once; wall, user and sys time (s; the child and its waited-for children), output, notice lines."""
    u0, s0 = _children_cpu()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False)
        code, out, err = proc.returncode, proc.stdout, proc.stderr
    except subprocess.TimeoutExpired as e:
        code, out, err = "timeout", str(e.stdout or ""), str(e.stderr or "")
    wall = time.perf_counter() - t0
    u1, s1 = _children_cpu()
    notice = [line for line in err.splitlines() if line.startswith(NOTICE_PREFIX)]
    tail = [line for line in (out.strip().splitlines() or [""])][-1]
    return {
        "returncode": code,
        "wall_s": round(wall, 2),
        "cpu_s": round((u1 - u0) + (s1 - s0), 2),
        "user_s": round(u1 - u0, 2),
        "sys_s": round(s1 - s0, 2),
        "load_average_1min_before": load,
        "notice": notice,
        "stdout_last_line": tail,
        "stderr_tail": err.strip().splitlines()[-5:] if code != 0 else [],
    }


def commands(what: str, checkout: Path, out_dir: Path, args: argparse.Namespace) -> tuple[list[str], str]:
    """(argv, the command as a user types it) of ``what`` in ``checkout``."""
    if what == "paper":
        argv = [sys.executable, "-c", _EDT_EVAL, "paper", "--out", str(out_dir), *args.paper_argv]
        return argv, shlex.join(["edt-eval", "paper", "--out", str(out_dir), *args.paper_argv])
    # tee-sys: pytest still captures each test's output, but lets it through, so the notice that a test's first
    # use of a kernel prints reaches the captured stderr (with fd capture it would vanish into the test's capture)
    argv = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--capture=tee-sys", *args.tests_argv]
    return argv, shlex.join(["python", "-m", "pytest", "-q", "--capture=tee-sys", *args.tests_argv])


def measure(label: str, checkout: Path, args: argparse.Namespace, commit: str) -> list[dict[str, Any]]:
    """Cold then warm runs of every ``--what`` in ``checkout`` (a fresh numba cache per command)."""
    rows = []
    for what in args.what:
        with tempfile.TemporaryDirectory(prefix="nbc-cold-start-") as tmp:
            env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tmp) / "numba"), "EDT_GYM_COMPILE_NOTICE": "1"}
            env["PYTHONPATH"] = os.pathsep.join([str(checkout), *filter(None, [os.environ.get("PYTHONPATH")])])
            for cache in args.caches:
                out_dir = Path(tmp) / f"out-{cache}"
                argv, shown = commands(what, checkout, out_dir, args)
                print(f"[{label}] {what}, {cache} cache: {shown} ...", file=sys.stderr, flush=True)
                row = {"checkout": label, "commit": commit, "what": what, "cache": cache, "command": shown}
                row.update(run_once(argv, checkout, env, args.timeout))
                for line in row["notice"]:
                    print(f"    {line}", file=sys.stderr)
                print(f"    wall {row['wall_s']:.1f} s, cpu {row['cpu_s']:.1f} s, exit {row['returncode']}",
                      file=sys.stderr, flush=True)  # fmt: skip
                rows.append(row)
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    """The results as a plain-text table."""
    head = f"{'checkout':<24} {'what':<6} {'cache':<5} {'wall s':>8} {'cpu s':>8} {'load':>5} {'exit':>7}  notice"
    lines = [head, "-" * len(head)]
    for r in rows:
        load = r["load_average_1min_before"]
        lines.append(
            f"{r['checkout']:<24} {r['what']:<6} {r['cache']:<5} {r['wall_s']:8.1f} {r['cpu_s']:8.1f} "
            f"{'' if load is None else f'{load:5.1f}'} {r['returncode']!s:>7}  {len(r['notice'])} lines"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    started = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    head = _git("rev-parse", "HEAD")
    dirty = bool(_git("status", "--porcelain", "--untracked-files=no"))
    rows = measure(f"this checkout{' (modified)' if dirty else ''}", ROOT, args, head)
    if args.ref_commit:
        tmp = Path(tempfile.mkdtemp(prefix="cold-start-ref-"))
        tree = tmp / "tree"
        try:
            _git("worktree", "add", "--detach", str(tree), args.ref_commit)
            rows += measure(f"ref {args.ref} ({args.ref_commit[:8]})", tree, args, args.ref_commit)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, capture_output=True)
            shutil.rmtree(tmp, ignore_errors=True)
    print(table(rows))
    for r in rows:
        if r["notice"]:
            print(f"\nfirst-use notice ({r['checkout']}, {r['what']}, {r['cache']} cache):")
            print("\n".join(f"  {line}" for line in r["notice"]))
    report = {
        "date": started,
        "script": "benchmarks/cold_start.py",
        "argv": sys.argv[1:] if argv is None else argv,
        "machine": {**machine(), "load_average_at_start": rows[0]["load_average_1min_before"] if rows else None},
        "runs": rows,
    }
    if args.out is not None:
        if args.out.exists() and not args.overwrite:  # appeared while measuring
            _fail(f"{args.out} exists; pass --overwrite to replace it")
        args.out.write_text(json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.out}")
    return 0 if all(r["returncode"] == 0 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
