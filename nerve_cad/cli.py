"""Command line: ``nerve-cad COMMAND ...``. Thin: parse, call, report.

Each command lives in ``nerve_cad/commands/<name>.py`` with ``HELP`` (one line),
``add_arguments(parser)`` and ``run(args) -> int``; heavy imports stay inside ``run``.

Exit codes: 0 success; 1 the job ran but some items failed (e.g. build-dataset), or a
helper or worker process it talks to died (a broken pipe that is not stdout's);
2 bad input or usage (one line on stderr, no traceback); 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from . import __version__
from .errors import NerveInputError

# Command name -> module under nerve_cad.commands. Add a line to add a command.
COMMANDS: dict[str, str] = {
    "inspect": "inspect",
    "build-dataset": "build_dataset",
    "synth": "synth",
    "curves": "curves",
    "roundtrip": "roundtrip",
    "train": "train",
    "evaluate": "evaluate",
    "extract": "extract",
    "scan": "scan",
}


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse's own convention)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="nerve-cad",
        description="Sharp feature curves of mechanical parts as CAD geometry (NerVE).",
        epilog="Run 'nerve-cad COMMAND --help' for a command's options and examples.",
    )
    parser.add_argument("--version", action="version", version=f"nerve-cad {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, module_name in COMMANDS.items():
        mod = importlib.import_module(f"nerve_cad.commands.{module_name}")
        p = sub.add_parser(
            name,
            help=mod.HELP,
            description=mod.__doc__,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run, _exit_now=getattr(mod, "EXIT_WITHOUT_TEARDOWN", False))
    return parser


def _stdout_broken() -> bool:
    """Whether stdout is a pipe whose reader has gone (poll reports an error on it); False
    for a file, a terminal or a stream without a descriptor."""
    import select

    try:
        fd = sys.stdout.fileno()
        poller = select.poll()
        poller.register(fd, select.POLLOUT)
        return any(ev & select.POLLERR for _, ev in poller.poll(0))
    except (AttributeError, OSError, ValueError):
        return False


def _drop_stdout() -> None:
    """Point stdout's descriptor at /dev/null: its buffer is then flushed there at exit."""
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def check_converters() -> None:
    """Refuse a ``converters`` package that is not nerve-cad's (another distribution of that
    generic name installed over or before it), with where it lies and what to do.

    Raises:
        NerveInputError: the imported ``converters`` lacks nerve-cad's marker.
    """
    try:
        import converters
    except ImportError as err:
        raise NerveInputError(None, f"nerve-cad's converters package is missing ({err}); "
                              "reinstall nerve-cad") from err
    if not getattr(converters, "NERVE_CAD", False):
        where = getattr(converters, "__file__", None) or list(getattr(converters, "__path__", []))
        raise NerveInputError(where, "another package named 'converters' shadows nerve-cad's; "
                              "uninstall it or install nerve-cad in a virtual environment of "
                              "its own")


def main(argv: list[str] | None = None) -> int:
    """Run one command (``argv``: its arguments, default ``sys.argv[1:]``); the exit code."""
    return _dispatch(argv)[0]


def entry() -> None:
    """The ``nerve-cad`` console script: :func:`main`, then exit. A command whose module sets
    ``EXIT_WITHOUT_TEARDOWN`` (extract: its files are written, renamed and closed, its helper
    process joined when it returns) skips the interpreter's teardown of numpy, scipy and
    trimesh, 0.13 s of a 2-s run on the 2-core sandbox."""
    rc, args = _dispatch(None)
    if getattr(args, "_exit_now", False):
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        except (BrokenPipeError, ValueError):
            pass
        os._exit(rc)
    sys.exit(rc)


def _dispatch(argv: list[str] | None) -> tuple[int, argparse.Namespace | None]:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2, None
    try:
        check_converters()
        rc = int(args._run(args) or 0)
        sys.stdout.flush()
        return rc, args
    except BrokenPipeError as err:
        if _stdout_broken():  # the reader went away (`| head`): stop quietly, as Unix tools do
            _drop_stdout()
            return 0, args
        # a pipe to a helper or worker process: the job did not finish, and must not say so
        print(f"nerve-cad {args.command}: a pipe to another process broke ({err.strerror or err}"
              "): a helper or worker process died (out of memory?); run again",
              file=sys.stderr)
        return 1, args
    except NerveInputError as err:
        print(f"nerve-cad {args.command}: {err}", file=sys.stderr)
        return 2, args
    except KeyboardInterrupt:
        print(f"nerve-cad {args.command}: interrupted", file=sys.stderr)
        return 130, args
    except OSError as err:  # a full disk, a folder gone or made read-only during the run
        where = err.filename or "output"
        print(f"nerve-cad {args.command}: {where}: {err.strerror or err}; free space or fix "
              "the folder's permissions and run again", file=sys.stderr)
        _drop_stdout()  # what stdout still buffers would fail again at exit
        return 2, args


if __name__ == "__main__":  # pragma: no cover
    entry()
