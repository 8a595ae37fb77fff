"""sim stage of the SelfOracle pipeline."""
