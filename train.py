"""Train an agent on an edt-gym scenario with Stable-Baselines3: ``python train.py --help``.

A thin script kept for ``python train.py ...``; the code is :mod:`edt_lab.training.cli` (console script
``edt-train``).
"""

import sys

from edt_lab.training.cli import main

if __name__ == "__main__":
    sys.exit(main())
