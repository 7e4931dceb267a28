"""The ``rbcvision`` command: a thin layer over the Python API.

Each subcommand lives in :mod:`rbcvision.commands` as ``add_arguments(parser)``
and ``run(args) -> int``. Only argparse is imported up front so that
``rbcvision --help`` is instant; a command imports what it needs inside ``run``.
User mistakes (:class:`~rbcvision.errors.RbcVisionError`, missing files) print
one line on stderr and exit 2; ``--debug`` shows the traceback of anything.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import sys
import warnings

from . import __version__
from ._compile import compile_ahead

COMMANDS = {
    "process": "measure cells, tracks, pairs and clusters in one recording",
    "simulate": "run the 2D vesicle simulator (one case, or the paper's sweep)",
    "synth": "render a virtual experiment with known truth",
    "validate": "score a result folder against a truth folder",
    "fit-peaks": "fit one or two bi-Gaussian peaks to a column of a table",
    "tables": "the paper's physics tables (maximum velocity, capillary number)",
    "figures": "regenerate the paper's figures and tables from results",
    "batch": "process many recordings on dask.distributed",
}

log = logging.getLogger("rbcvision")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rbcvision",
        description="Red blood cells in microcapillary flow, after Claveria et al., "
        "Soft Matter 2016.",
    )
    parser.add_argument("--version", action="version", version=f"rbcvision {__version__}")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output (-vv for debug)")
    common.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors")
    common.add_argument("--debug", action="store_true",
                        help="show the full traceback of any error")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, help_text in COMMANDS.items():
        module = _command_module(name)
        p = sub.add_parser(name, help=help_text, description=help_text, parents=[common])
        module.add_arguments(p)
        p.set_defaults(_module=module)
    return parser


def _command_module(name: str):
    return importlib.import_module(f"rbcvision.commands.{name.replace('-', '_')}")


def _configure_logging(args) -> None:
    level = logging.WARNING if args.quiet else (
        logging.INFO if args.verbose < 2 else logging.DEBUG)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)
    # trackpy attaches its own stdout handler at import; the command keeps stdout
    # for results, so its chatter goes to stderr through ours, and only warnings.
    tp = logging.getLogger("trackpy")
    tp.handlers[:] = []
    tp.setLevel(logging.WARNING)
    tp.propagate = True
    handler.addFilter(_Once())


class _Once(logging.Filter):
    """Pass each message once: a warning raised by the library is also one of the
    summary's notes, which the command logs at the end; the user reads it once."""

    def __init__(self):
        super().__init__()
        self.seen: set[str] = set()

    def filter(self, record: logging.LogRecord) -> bool:
        text = record.getMessage().removeprefix("note: ")
        if text in self.seen:
            return False
        self.seen.add(text)
        return True


@contextlib.contextmanager
def _warnings_as_log_lines():
    """Show Python warnings as one log line of their message: no file path, no source
    line (the command's user did not write that code). Restored on the way out, so
    the library never changes the global warnings machinery itself."""
    def show(message, category, filename, lineno, file=None, line=None):
        log.warning(" ".join(str(message).split()))

    with warnings.catch_warnings():
        warnings.showwarning = show
        yield


def main(argv=None) -> int:
    """Entry point of the ``rbcvision`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    _configure_logging(args)
    from .errors import RbcVisionError

    try:
        with _warnings_as_log_lines(), compile_ahead(
                args.command, jobs=getattr(args, "jobs", None),
                config=getattr(args, "config", None)):
            return int(args._module.run(args) or 0)
    except RbcVisionError as exc:
        if args.debug:
            raise
        print(f"rbcvision {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except (FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        if args.debug:
            raise
        print(f"rbcvision {args.command}: error: {exc.strerror}: {exc.filename}",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"rbcvision {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into `head` and the like: stop quietly
        sys.stderr.close()
        return 0
    except Exception as exc:
        if args.debug:
            raise
        print(f"rbcvision {args.command}: internal error: {exc.__class__.__name__}: {exc} "
              "(rerun with --debug for the traceback and report it)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
