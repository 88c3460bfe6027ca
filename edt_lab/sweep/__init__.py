"""Ray Tune sweeps of the training recipe with held-out evaluation (``edt-sweep``, ``sweep.py``).

- :mod:`edt_lab.sweep.stats`: the IQM and stratified bootstrap confidence intervals;
- :mod:`edt_lab.sweep.runs`: the grid, the state of a run folder, the Ray Tune trials (``python -m edt_lab.training``);
- :mod:`edt_lab.sweep.evaluate`: held-out and validation evaluations with their cache, the model selection;
- :mod:`edt_lab.sweep.report`: the summary as JSON, Markdown and a figure;
- :mod:`edt_lab.sweep.cli`: the command line (parser and main).
"""
