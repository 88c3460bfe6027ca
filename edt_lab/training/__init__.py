"""Training agents on edt-gym scenarios with SB3: :mod:`edt_lab.training.cli` (``edt-train``, ``train.py``)."""
