"""The ``mubot-jax`` sub-commands, one module each (``register(subparsers)`` adds the parser and
sets ``func``; ``func(args)`` returns an exit code).  The flags they share live in one module per
concept: :mod:`.arguments` (argparse types, output paths), :mod:`.study_args` (a study's search
protocol and model options), :mod:`.swim_args` (one swim's model, gait and integration flags),
:mod:`.objective_args`, :mod:`.work` (refusing work this machine cannot finish),
:mod:`.result_warnings` and :mod:`.trajectory_file` (the ``.npz`` of ``simulate --out``).

A command raises :class:`UsageError` (or the API's ``ValueError``) for bad input;
:func:`mubot_jax.cli.main` prints it as one line and exits with code 2.
"""


class UsageError(Exception):
    """A bad argument or input: reported as one line, exit code 2."""
