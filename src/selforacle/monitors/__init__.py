"""monitors stage of the SelfOracle pipeline."""
