"""sdc stage of the SelfOracle pipeline."""
