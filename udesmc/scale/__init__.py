"""Scale: batched Monte Carlo over the uncertainty set and parameter sweeps on an executor."""
