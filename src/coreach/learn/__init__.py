"""Learning LPV dynamical systems from demonstrations."""
