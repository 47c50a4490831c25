"""The ``alignest`` command line.

Errors the user can fix (bad arguments, malformed files, unobservable parameter
sets) are printed as one ``alignest: error: ...`` line naming the offending
argument, file, line or parameter, with exit status 2; never only a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from . import __version__
from .commands import COMMANDS
from .errors import AlignestError

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="alignest",
        description="In-flight calibration of focal-plane sensors: alignment and distortion "
                    "estimated together, without the two fighting each other.",
    )
    parser.add_argument("--version", action="version", version=f"alignest {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        mod = importlib.import_module(f".commands.{name.replace('-', '_')}", __package__)
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except AlignestError as exc:
        print(f"alignest: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("alignest: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
