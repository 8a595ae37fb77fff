"""data stage of the SelfOracle pipeline."""
