"""Sub-commands of the ``coreach`` command line; each module defines ``register(subparsers)``."""
