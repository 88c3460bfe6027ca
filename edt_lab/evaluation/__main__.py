"""``python -m edt_lab.evaluation``: the ``edt-eval`` command."""

import sys

from edt_lab.evaluation.cli import main

sys.exit(main())
