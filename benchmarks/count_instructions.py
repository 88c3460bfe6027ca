"""Instructions per RK4 stage of the kernel, counted by valgrind's callgrind (repeatable, load-independent).

Runs ``kernel.rk4_plant`` under callgrind for two step counts (after a warm-up
run that compiles the kernel for valgrind's CPU model into numba's cache) and
divides the difference of the instruction totals by the difference of stages.
Needs ``valgrind``; takes a few minutes.

    python benchmarks/count_instructions.py
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUN = """
import sys
sys.path.insert(0, {root!r})
import numpy as np
from edt_gym import kernel
from edt_gym.dynamics import EDTModel
x = np.array([6.6e6, 0.0, 3.14, 0.2, 0.0, 1.29e-3, 0.0, 0.0])
kernel.rk4_plant(x, 1.0, -1.0, EDTModel().packed_params, 1e-3, int(sys.argv[1]))
"""


def _instructions(script: Path, steps: int, tmp: Path) -> int:
    cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={tmp / 'cg.out'}", sys.executable, str(script)]
    out = subprocess.run([*cmd, str(steps)], capture_output=True, text=True, check=True)
    return int(re.search(r"Collected : (\d+)", out.stderr).group(1))


def main() -> None:
    if shutil.which("valgrind") is None:
        sys.exit("count_instructions.py: error: valgrind is not installed (apt-get install valgrind)")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        script = tmp / "run.py"
        script.write_text(RUN.format(root=str(ROOT)))
        _instructions(script, 10, tmp)  # compile under valgrind's CPU model (cached)
        lo, hi = 1_000, 21_000
        n_lo, n_hi = _instructions(script, lo, tmp), _instructions(script, hi, tmp)
    per_stage = (n_hi - n_lo) / (4 * (hi - lo))
    print(f"{per_stage:.0f} instructions per RK4 stage ({n_lo:,} at {lo} steps, {n_hi:,} at {hi} steps)")


if __name__ == "__main__":
    main()
