"""Dynamical systems: LPV systems, the virtual object, coordination and stability."""
