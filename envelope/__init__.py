"""Monte Carlo landing-envelope study: the control core flying the physics core in batches.

* :mod:`envelope.study` — the study description (pydantic; YAML/TOML files, validation
  before any work) and :mod:`envelope.presets` (``wind-maps``, ``strategies``,
  ``merged-zone``, ``gains``, ``paper``, ``standard``).
* :mod:`envelope.engine` — the closed loop of one chunk: LiDAR model → estimator → landing
  state machine + HLPC (50 Hz, batch) → NED setpoint → LLFC + physics (400 Hz); per-
  trajectory seeds, early stops, the success function at the first-contact snapshot.
* :mod:`envelope.runner` — chunk planning, in-process / Dask LocalCluster / external
  scheduler execution, adaptive trials, progress bar.
* :mod:`envelope.results` — the NetCDF result (xarray + h5netcdf), Wilson bounds, zones.
* :mod:`envelope.plots`, :mod:`envelope.gate` — figures; the merged zone as the control
  core's gating table and the companion's success map.
* :mod:`envelope.cli` — ``linelander envelope run | summarize | plot | export-gate |
  export-map | presets``.

Importing the package imports nothing heavy; each module imports what it uses.
"""
