"""``python -m edt_lab.training``: the ``edt-train`` command (what ``train.py`` and the sweep's trials run)."""

import sys

from edt_lab.training.cli import main

sys.exit(main())
