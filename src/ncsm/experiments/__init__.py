"""Monte Carlo experiments: `ncsm sweep` (spec → runner → store) and `ncsm report` (store → stats → report).

Modules: ``spec`` (what a sweep is, trial k's scenario), ``backends`` (where trials run: this
process, local worker processes, a Dask cluster), ``runner`` (the sweep loop), ``table`` (record →
analysis row), ``store`` (SQLite in the sweep directory), ``progress`` (terminal output),
``stats`` (Wilson interval, tolerance table), ``figures`` (PNGs), ``report`` (report.md),
``commands`` (the two sub-commands).
"""
