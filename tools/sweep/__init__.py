"""Sweeps: thousands of offline (or lockstep) runs over a grid and a Monte Carlo draw of
scenario keys, per controller, on local processes or a Dask cluster (``abs-bench sweep``).

``spec`` reads the TOML spec, ``runs`` expands it into run descriptions, ``execute`` runs
them (one run, a batch, the executors), ``metrics`` holds the per-run figures by name,
``results`` writes and resumes ``results.parquet``, ``maps`` makes the summary table and
the heat maps.
"""
