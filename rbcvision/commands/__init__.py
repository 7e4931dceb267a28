"""One module per ``rbcvision`` subcommand: ``add_arguments(parser)`` and ``run(args)``.

Keep the top of each module free of heavy imports: argparse builds every
subcommand's parser for ``--help``.
"""

from ..errors import NotBuiltError


def not_built(command: str, issue: str):
    """Raise the error of a subcommand whose stage this release does not have yet."""
    raise NotBuiltError(f"'{command}' is not built yet ({issue}); no output was written")
