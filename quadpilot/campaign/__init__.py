"""Robustness campaigns: many in-process closed-loop flights on Dask, one table, a summary.

A campaign file (TOML) names designs and factors; every combination is one
case, flown by ``quadpilot.closedloop.simulate_closed_loop`` on a Dask worker
(an embedded ``LocalCluster`` by default, or an existing scheduler).

    spec.py      the campaign file: schema, one-line errors, the factor table
    cases.py     designs × grid × random draws → cases, their keys, the
                 ``quadpilot simulate`` command that reproduces one alone
    designs.py   gain files loaded or designed, and hashed
    runner.py    what a worker does: a case's factors → one flight → one row
    results.py   the table, written one batch at a time (Parquet or CSV)
    engine.py    the Dask side: cluster, warm-up, batches, progress, resume
    summary.py   pass fractions, worst cases, plots, summary.md
"""
