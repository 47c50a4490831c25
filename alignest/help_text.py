"""Terminal help from reStructuredText docstrings, and the examples in it.

A command module's docstring is both its API documentation (rendered by Sphinx)
and its ``alignest COMMAND --help`` description. :func:`plain_text` turns the
reStructuredText markup a terminal would show raw into plain text; the text is
otherwise kept as written (paragraphs, indentation, example blocks).

:func:`example_commands` finds the example command lines in a help text (the
lines starting with ``alignest``, with their backslash continuations), which
``tests/test_cli_help.py`` parses and runs: every example a user can copy runs.

This module imports only the standard library: it is used to build the parsers.
"""

from __future__ import annotations

import re

__all__ = ["plain_text", "example_commands"]

# :role:`text`, :role:`~pkg.mod.name`, :role:`title <target>`
_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`([^`<]*?)(?:\s*<[^`>]*>)?`")
_LITERAL = re.compile(r"``([^`]+)``")


def _role_text(match: re.Match) -> str:
    text = match.group(1).strip()
    if text.startswith("~"):
        text = text[1:].rsplit(".", 1)[-1]
    return f"`{text}`" if text else ""


def plain_text(doc: str | None) -> str:
    """A reStructuredText docstring as plain terminal text.

    Roles (``:data:`TARGETS```, ``:func:`~a.b.f```) become the name in backquotes
    (the last component for ``~``), inline literals lose their double backquotes,
    and a paragraph's closing ``::`` (a literal-block marker) becomes ``:``
    (a lone ``::`` line is dropped). Indentation and line breaks are kept (the
    parsers use :class:`argparse.RawDescriptionHelpFormatter`).

    Parameters
    ----------
    doc : str or None
        A docstring (``None``: empty text).

    Returns
    -------
    str
    """
    if not doc:
        return ""
    lines = doc.strip("\n").splitlines()
    # the docstring's own indentation (of lines after the first)
    indents = [len(ln) - len(ln.lstrip()) for ln in lines[1:] if ln.strip()]
    cut = min(indents) if indents else 0
    lines = [lines[0].strip()] + [ln[cut:] if len(ln) >= cut else ln.strip() for ln in lines[1:]]
    out = []
    for ln in lines:
        if ln.strip() == "::":
            continue
        if ln.rstrip().endswith("::"):
            ln = ln.rstrip()[:-1]
        out.append(ln.rstrip())
    text = _ROLE.sub(_role_text, "\n".join(out))  # markup may span a line break
    return _LITERAL.sub(r"\1", text).strip("\n")


def example_commands(text: str, program: str = "alignest") -> list[str]:
    """The example command lines of a help text, continuations joined.

    An example is an indented line whose first word is ``program`` (as in the
    literal blocks of the docstrings); a line ending in a
    backslash continues on the next (as in a shell). Comments (``# ...``) are
    kept; :func:`shlex.split` with ``comments=True`` drops them.

    Parameters
    ----------
    text : str
        The help text (``parser.format_help()``).
    program : str
        The program name examples start with.

    Returns
    -------
    list of str
        One string per example, continuation lines joined with a space.
    """
    out: list[str] = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        raw, ln = lines[i], lines[i].strip()
        indented = raw[:1].isspace()
        if indented and (ln == program or ln.startswith(program + " ")):
            parts = [ln]
            while parts[-1].endswith("\\") and i + 1 < len(lines):
                parts[-1] = parts[-1][:-1].rstrip()
                i += 1
                parts.append(lines[i].strip())
            out.append(" ".join(parts))
        i += 1
    return out
