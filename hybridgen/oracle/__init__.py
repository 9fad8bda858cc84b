"""Oracle layer: an independent numpy + Pinocchio implementation of the laws (tests and benchmarks)."""
