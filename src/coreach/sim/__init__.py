"""MuJoCo world, simulated objects, motion capture, scenarios and metrics."""
