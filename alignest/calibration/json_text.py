"""The text of ``json.dumps(obj, indent=2)``, built a column at a time.

With an ``indent`` the standard library encodes in Python, one call per value:
the ``calibration.json`` of 5000 frames (about 175,000 residual rows of eight
values each) took over ten seconds. :func:`dumps_indented` writes exactly the same
characters, but encodes a list of like records (dicts with the same keys, lists of
the same length) one *field* at a time: every field's values are formatted by one
``map`` of the encoder the standard library itself uses (``float.__repr__``,
``int.__repr__``, the C string escaper), and the records are then assembled by
string concatenation over the columns. Anything else (mixed or unusual values) goes
value by value through the same rules, and a value :mod:`json` refuses is handed to
:func:`json.dumps`, which raises its own ``TypeError``. Texts already made for the
same float objects (a CSV file of the same rows) can be handed over (``known``).

Equality with :func:`json.dumps` is tested on the calibration outputs and on random
nested objects (``tests/calibration/test_json_text.py``).
"""

from __future__ import annotations

import json
import json.encoder as _enc
from collections.abc import Sequence
from contextvars import ContextVar
from itertools import repeat
from operator import itemgetter
from typing import Any

__all__ = ["dumps_indented"]

_INDENT = "  "
_escape = _enc.encode_basestring_ascii  # json.dumps' default (ensure_ascii=True)
_SPECIAL = {"nan": "NaN", "inf": "Infinity", "-inf": "-Infinity"}
_BOOL = {True: "true", False: "false"}


_KNOWN: ContextVar[dict | None] = ContextVar("known_float_texts", default=None)


def dumps_indented(obj: Any, known: Sequence[tuple[Sequence[float], Sequence[str]]] = ()
                   ) -> str:
    """``json.dumps(obj, indent=2)``, faster on long lists of like records.

    Parameters
    ----------
    obj : JSON-serialisable object
    known : sequence of (floats, texts), optional
        Texts already made for some floats (``float.__repr__`` of each, e.g. for a CSV
        file written beside): a field of like records whose values are *the same
        objects*, in the same order (checked by identity), takes them instead of
        formatting every value again.
    """
    index: dict = {}
    for objs, texts in known:
        if len(objs) and len(objs) == len(texts):
            index.setdefault((len(objs), id(objs[0])), []).append((objs, texts))
    token = _KNOWN.set(index)
    try:
        return _value(obj, 0)
    except RecursionError:
        # a circular (or absurdly deep) object: json.dumps says which, in its own words
        # (ValueError "Circular reference detected", or its own RecursionError)
        return json.dumps(obj, indent=2)
    finally:
        _KNOWN.reset(token)


def _float(v: float) -> str:
    s = float.__repr__(v)
    return _SPECIAL.get(s, s)


def _scalar(v: Any) -> str | None:
    """One scalar as json encodes it (the order of json's own checks); None if not one."""
    if isinstance(v, str):
        return _escape(v)
    if v is None:
        return "null"
    if v is True:
        return "true"
    if v is False:
        return "false"
    if isinstance(v, int):
        return int.__repr__(v)
    if isinstance(v, float):
        return _float(v)
    return None


def _key(k: Any) -> str:
    if isinstance(k, str):
        return _escape(k)
    if isinstance(k, float):
        return _escape(_float(k))
    if k is True or k is False or k is None:
        return _escape(_scalar(k))
    if isinstance(k, int):
        return _escape(int.__repr__(k))
    raise TypeError(f"keys must be str, int, float, bool or None, not {k.__class__.__name__}")


def _value(o: Any, level: int) -> str:
    """``o`` encoded at nesting ``level`` (its items indented by ``level + 1``)."""
    s = _scalar(o)
    if s is not None:
        return s
    if isinstance(o, list | tuple):
        if not o:
            return "[]"
        pad = "\n" + _INDENT * (level + 1)
        return ("[" + pad + ("," + pad).join(_column(list(o), level + 1)) + "\n"
                + _INDENT * level + "]")
    if isinstance(o, dict):
        if not o:
            return "{}"
        pad = "\n" + _INDENT * (level + 1)
        return ("{" + pad + ("," + pad).join(_key(k) + ": " + _value(v, level + 1)
                                             for k, v in o.items())
                + "\n" + _INDENT * level + "}")
    return json.dumps(o)  # raises json's TypeError for what it cannot encode


def _floats(vals: list) -> list[str]:
    out = None
    index = _KNOWN.get() or {}
    for objs, texts in index.get((len(vals), id(vals[0])) if vals else None, ()):
        if list(map(id, objs)) == list(map(id, vals)):  # the very same float objects
            out = list(texts)
            break
    if out is None:
        out = list(map(float.__repr__, vals))
    if _SPECIAL.keys().isdisjoint(out):
        return out
    return [_SPECIAL.get(s, s) for s in out]


_FAST = {float: _floats,
         int: lambda vals: list(map(int.__repr__, vals)),
         str: lambda vals: list(map(_escape, vals)),
         bool: lambda vals: list(map(_BOOL.__getitem__, vals)),
         type(None): lambda vals: ["null"] * len(vals)}


def _column(vals: list, level: int) -> list[str]:
    """The encodings of ``vals``, every one at nesting ``level``."""
    types = set(map(type, vals))
    if len(types) == 1:
        (t,) = types
        fast = _FAST.get(t)
        if fast is not None:
            return fast(vals)
        if t is dict:
            keys = tuple(vals[0])
            # string keys only: 1, 1.0 and True are equal as keys but json writes
            # them "1", "1.0" and "true"
            if keys and all(type(k) is str for k in keys) and \
                    set(map(len, vals)) == {len(keys)} and \
                    all(map(keys.__eq__, map(tuple, vals))):
                return _records(vals, keys, level)
        elif t is list or t is tuple:
            m = len(vals[0])
            if m and set(map(len, vals)) == {m}:
                return _arrays(vals, m, level)
    return [_value(v, level) for v in vals]


def _join(columns: list[list[str]], heads: list[str], close: str) -> list[str]:
    """Per record: ``heads[0] + columns[0][i] + heads[1] + ... + close``."""
    n = len(columns[0])
    parts = []
    for head, col in zip(heads, columns, strict=True):
        parts += [repeat(head, n), col]
    parts.append(repeat(close, n))
    return list(map("".join, zip(*parts, strict=True)))


def _records(vals: list[dict], keys: tuple, level: int) -> list[str]:
    pad = "\n" + _INDENT * (level + 1)
    columns = [_column(list(map(itemgetter(k), vals)), level + 1) for k in keys]
    heads = ["{" + pad + _key(keys[0]) + ": "] + ["," + pad + _key(k) + ": " for k in keys[1:]]
    return _join(columns, heads, "\n" + _INDENT * level + "}")


def _arrays(vals: list, m: int, level: int) -> list[str]:
    pad = "\n" + _INDENT * (level + 1)
    columns = [_column(list(map(itemgetter(j), vals)), level + 1) for j in range(m)]
    heads = ["[" + pad] + ["," + pad] * (m - 1)
    return _join(columns, heads, "\n" + _INDENT * level + "]")
