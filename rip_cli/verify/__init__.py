"""Verification of a controller on the realistic closed loop: the engine, the plants drawn,
the Monte Carlo (in process or on Dask), balance and region checks, the figure, and sweep."""
