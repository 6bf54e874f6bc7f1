"""Studies built on the simulators: Q(u*) sweeps, thresholds, comparisons with measurements."""
