"""Test-suite settings shared by every module.

Hypothesis draws its examples from a fixed seed (``derandomize``) and keeps no example database:
the same tree always runs the same cases, as the project's rule on seeded randomness asks.
"""

from hypothesis import settings

settings.register_profile("coreach", derandomize=True, database=None)
settings.load_profile("coreach")
