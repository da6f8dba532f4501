"""CLI sub-commands; each module defines ``register(subparsers)`` (see :mod:`mubot_jax.cli`)."""
