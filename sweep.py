"""Sweep train.py's recipe on Ray Tune (the code is the package :mod:`edt_lab.sweep`; its command line
:mod:`edt_lab.sweep.cli`, also the console script ``edt-sweep``).

python sweep.py --help
"""

import sys

from edt_lab.sweep.cli import main

if __name__ == "__main__":
    sys.exit(main())
