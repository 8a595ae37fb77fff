"""bridge stage of the SelfOracle pipeline."""
