"""Campaigns (issue #11): many lockstep flights over scenarios x controllers x seeds x sampled parameters, flown
as Dask tasks, stored in one SQLite file per campaign directory, reported with confidence intervals; and
Optuna gain tuning on the same engine. ``spec`` (the file), ``engine`` (Dask), ``flight`` (one flight),
``store`` (SQLite), ``report``, ``tune``."""
