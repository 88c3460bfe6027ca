"""Train an agent on an edt-gym scenario with Stable-Baselines3: ``python train.py --help``.

A thin script kept for ``python train.py ...``; the code is the package :mod:`edt_lab.training` (its command
line :mod:`edt_lab.training.cli`; also the console script ``edt-train`` and ``python -m edt_lab.training``).
"""

import sys

from edt_lab.training.cli import main

if __name__ == "__main__":
    sys.exit(main())
