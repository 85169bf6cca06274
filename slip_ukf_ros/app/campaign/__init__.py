"""``slip-ukf-campaign``: Monte Carlo campaigns of many in-process runs, one table.

- :mod:`.spec` reads a campaign SPEC (a base parameter file, distributions and grids per
  parameter, the number of draws, a seed) and turns draw ``k`` into its ``--set`` overrides: a
  function of (SPEC, k) alone;
- :mod:`.worker` runs draws inside a worker process that imported and compiled once;
- :mod:`.engine` spreads draws over a local process pool or a Dask distributed cluster and
  journals every finished draw (resumable);
- :mod:`.tables` writes the Parquet table, the summary and the figures;
- :mod:`.cli` is the command.
"""
