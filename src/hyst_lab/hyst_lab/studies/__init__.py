"""Parameter studies on the offline loop: sweeps (dask) and tuning."""
