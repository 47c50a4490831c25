"""The ``alignest`` command line.

Errors the user can fix (bad arguments, malformed files, unobservable parameter
sets) are printed as one ``alignest: error: ...`` line naming the offending
argument, file, line or parameter, with exit status 2; never only a traceback.
A misspelt option or choice is reported with the usage of the sub-command it
was given to and the nearest known name ("did you mean --order?",
:mod:`difflib`).

Building the parsers imports no model, no plotting and no compiled kernels
(issue 14): each command module imports what it needs inside its ``run``, so
``alignest --help`` and ``alignest COMMAND --help`` answer at once
(``tests/test_cli_imports.py`` lists what they may import).
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import re
import sys
from collections.abc import Sequence

from . import __version__
from .commands import COMMANDS
from .errors import AlignestError
from .help_text import plain_text

__all__ = ["main", "build_parser", "closest"]

EPILOG = r"""examples (from the repository's root directory):
  alignest run scenarios/shuster_lopes_1994.toml --workers auto
  alignest reproduce shuster-lopes-1994 --workers auto
  alignest observability --order 2 --constraints full

'alignest COMMAND --help' describes a command, with examples."""


def closest(word: str, candidates: Sequence[str]) -> str | None:
    """The candidate nearest to a misspelt ``word`` (:func:`difflib.get_close_matches`,
    similarity >= 0.6), or None."""
    found = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    return found[0] if found else None


_INVALID_CHOICE = re.compile(r"^argument (?P<arg>.+?): invalid choice: (?:'(?P<q>[^']*)'|"
                             r"(?P<v>\S+))")


class AlignestArgumentParser(argparse.ArgumentParser):
    """:class:`argparse.ArgumentParser` that names the nearest option or choice.

    * An unknown option is reported by the sub-command's parser (its usage, not
      the top-level one) with the nearest option of that sub-command.
    * An invalid choice (``--model junocm``, ``alignest calibrat``) gets the
      nearest valid one.
    """

    def error(self, message: str):  # argparse's hook: prints usage, exits 2
        m = _INVALID_CHOICE.match(message)
        if m:
            value = m.group("q") if m.group("q") is not None else m.group("v")
            for action in self._actions:
                if argparse._get_action_name(action) == m.group("arg") and action.choices:
                    near = closest(value, [str(c) for c in action.choices])
                    if near is not None:
                        message += f"; did you mean {near!r}?"
                    break
        super().error(message)

    def parse_args(self, args=None, namespace=None):
        argv = list(sys.argv[1:] if args is None else args)
        ns, extras = self.parse_known_args(argv, namespace)
        if extras:
            commands = getattr(self, "commands", {})
            before = _before_command(argv, commands)
            top = [t for t in extras if t in before]
            if top:  # given to alignest itself (``alignest --verison run X``)
                self.error(unrecognized_message(self, top, before_command=True))
            parser = commands.get(getattr(ns, "command", None), self)
            parser.error(unrecognized_message(parser, extras))
        return ns


def _before_command(argv: Sequence[str], commands) -> list[str]:
    """The arguments before the sub-command's name (the top-level parser's own; it has
    no option that takes a value)."""
    for i, token in enumerate(argv):
        if token in commands:
            return list(argv[:i])
    return list(argv) if commands else []


def unrecognized_message(parser: argparse.ArgumentParser, extras: Sequence[str],
                         before_command: bool = False) -> str:
    """argparse's "unrecognized arguments" message, with the nearest known option of
    ``parser`` for each unknown one (``--ordr`` -> ``--order``).

    ``before_command``: the arguments were given to ``alignest`` itself, before the
    sub-command (``alignest --verison run X``); the message says so, so that they are not
    taken for the sub-command's."""
    known = [s for a in parser._actions for s in a.option_strings]
    hints: dict[str, str] = {}
    for token in extras:
        if token.startswith("-") and len(token) > 1 and not _is_number(token):
            name = token.split("=", 1)[0]
            near = closest(name, known)
            if near is not None:
                hints[name] = near
    msg = "unrecognized arguments: " + " ".join(extras)
    if before_command:
        msg = ("unrecognized option" + ("s" if len(extras) > 1 else "") + " of alignest itself "
               "(before the command): " + " ".join(extras))
    if len(hints) == 1:
        msg += f" (did you mean {next(iter(hints.values()))}?)"
    elif hints:
        msg += " (did you mean " + ", ".join(f"{v} for {k}" for k, v in hints.items()) + "?)"
    return msg


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def build_parser() -> argparse.ArgumentParser:
    """The ``alignest`` parser with every sub-command of :data:`alignest.commands.COMMANDS`.

    Imports the command modules, which import nothing heavy at module level.
    """
    parser = AlignestArgumentParser(
        prog="alignest",
        description="In-flight calibration of focal-plane sensors: alignment and distortion\n"
                    "estimated together, without the two fighting each other.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"alignest {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND",
                                parser_class=AlignestArgumentParser)
    sub.required = True
    for name in COMMANDS:
        mod = importlib.import_module(f".commands.{name.replace('-', '_')}", __package__)
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=plain_text(mod.__doc__),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    parser.commands = dict(sub.choices)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C: the command stops the way an interruption does
    (finished work kept, temporaries removed, worker processes ended)."""


def _on_sigterm(signum, frame):
    raise Terminated()


#: exit status when the reader of stdout went away (``alignest ... | head -1``): 128 +
#: SIGPIPE, as a shell reports a program killed by it
BROKEN_PIPE_STATUS = 141


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``alignest ARGS`` (``argv``: default ``sys.argv[1:]``); returns the exit status.

    A closed stdout (``alignest ... | head -1``) ends the command quietly with status
    141 (128 + SIGPIPE): no traceback, and devnull takes the place of stdout so that the
    interpreter's final flush does not raise again."""
    try:
        status = _main(argv)
        sys.stdout.flush()  # a reader gone while the last lines were buffered: caught here
        return status
    except BrokenPipeError:
        import os

        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            os.close(devnull)
        except (OSError, ValueError, AttributeError):
            pass  # stdout is not a file descriptor (a test's StringIO): nothing to redirect
        return BROKEN_PIPE_STATUS


def _main(argv: Sequence[str] | None) -> int:
    import signal
    import threading

    parser = build_parser()
    args = parser.parse_args(argv)
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return int(args._run(args) or 0)
    except AlignestError as exc:
        print(f"alignest: error: {exc}", file=sys.stderr)
        return 2
    except Terminated:
        print("alignest: terminated (SIGTERM)", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print("alignest: interrupted", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
