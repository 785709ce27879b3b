"""``softarm sweep``: parameter grids and Monte Carlo draws over the co-simulation, run on Dask.

Modules: :mod:`.description` (the sweep TOML, checked completely before anything runs),
:mod:`.sampling` (grid points and random draws), :mod:`.task` (one sample = one co-simulation through
the FMUs, on a worker), :mod:`.runner` (serial or Dask execution, journal, resume), :mod:`.table` (CSV,
Parquet, metadata.json) and :mod:`.figures`. Shipped studies are in ``studies/*.toml``.
"""
