"""Robustness: the mismatched plant (the one model with its optional errors on) and the
Monte-Carlo study of controllers on it."""
