"""SelfOracle: misbehaviour prediction for DNN-driven cars from autoencoder reconstruction errors."""

__version__ = "0.1.0"
