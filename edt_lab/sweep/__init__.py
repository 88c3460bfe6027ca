"""Ray Tune sweeps of train.py's recipe with held-out evaluation (:mod:`edt_lab.sweep.cli`, ``edt-sweep``)."""
