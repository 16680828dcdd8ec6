"""Monte Carlo experiments: `ncsm sweep` (spec → runner → store), `ncsm report` (store → stats → report) and `ncsm rerun`.

Modules: ``spec`` (what a sweep is, trial k's scenario), ``backends`` (where trials run: this
process, local worker processes, a Dask cluster), ``runner`` (the sweep loop), ``table`` (record →
analysis row), ``store`` (SQLite in the sweep directory), ``progress`` (terminal output),
``stats`` (Wilson interval, tolerance table), ``sweeps`` (sweep directories read for a report: labels,
outcomes, the re-run command), ``figures`` (PNGs), ``report`` (report.md), ``html_report`` (report.html),
``commands`` (the sub-commands: sweep, report, rerun).
"""
