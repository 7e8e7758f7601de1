"""Simulation of the paper's experiments: MuJoCo world, objects, person, motion capture, metrics.

Entry point: :func:`coreach.sim.scenarios.run_scenario` (``coreach run`` on the command line);
see docs/scenarios.md. Submodules are imported explicitly: this package pulls in no simulator.
"""
