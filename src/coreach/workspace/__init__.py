"""Reachable-workspace models and the feasible intercept search."""
