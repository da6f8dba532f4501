"""The ``mubot-jax`` sub-commands, one module each (``register(subparsers)`` adds the parser and
sets ``func``; ``func(args)`` returns an exit code).  :mod:`.flags` holds the flags they share.

A command raises :class:`UsageError` (or the API's ``ValueError``) for bad input;
:func:`mubot_jax.cli.main` prints it as one line and exits with code 2.
"""


class UsageError(Exception):
    """A bad argument or input: reported as one line, exit code 2."""
