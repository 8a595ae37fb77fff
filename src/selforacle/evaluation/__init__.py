"""evaluation stage of the SelfOracle pipeline."""
