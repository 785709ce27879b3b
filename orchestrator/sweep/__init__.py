"""``softarm sweep``: parameter grids and Monte Carlo draws over the co-simulation, run on Dask.

Modules: :mod:`~orchestrator.sweep.description` (the sweep TOML, checked completely before anything
runs), :mod:`~orchestrator.sweep.sampling` (grid points and random draws), :mod:`~orchestrator.sweep.task`
(one sample = one co-simulation through the FMUs, on a worker), :mod:`~orchestrator.sweep.runner`
(serial or Dask execution, journal, resume), :mod:`~orchestrator.sweep.table` (CSV, Parquet,
metadata.json) and :mod:`~orchestrator.sweep.figures`. Shipped studies are in ``studies/*.toml``.
"""
