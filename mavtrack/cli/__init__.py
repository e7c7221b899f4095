"""The ``mavtrack`` command line: thin wrappers over library functions.

Each subcommand lives in its own module exposing ``register(subparsers)``, which adds
its parser and sets ``func`` (called with the parsed args, returning an exit code). The
modules import only the core dependencies at the top, so ``--help`` and the core-only
commands (``fly``, ``sim``, ``tasks``) work without the extras (``mavtrack.extras``).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from mavtrack import __version__
from mavtrack.extras import MissingExtraError, extra_of, missing_module

SUBCOMMANDS: tuple[str, ...] = (
    "fly",
    "eval",
    "tasks",
    "sim",
    "train",
    "export",
    "experiment",
    "replay",
)
"""Modules under ``mavtrack.cli`` (named ``<cmd>_cmd``), in the order ``--help`` lists them."""


class CLIError(Exception):
    """A user error: printed as ``mavtrack: error: ...`` with exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mavtrack",
        description="Meta-TD3 UAV target tracking: evaluate, train, simulate and fly.",
    )
    parser.add_argument("--version", action="version", version=f"mavtrack {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMANDS:
        importlib.import_module(f"mavtrack.cli.{name}_cmd").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CLIError as exc:
        print(f"mavtrack {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except MissingExtraError as exc:  # one line, no traceback
        print(exc, file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:  # a path no command checked up front
        extra = extra_of(exc.name or "")
        if extra is None or missing_module(extra) is None:  # not an extra that is missing
            raise
        print(MissingExtraError(f"mavtrack {args.command}", extra, exc.name or ""), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mavtrack {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
