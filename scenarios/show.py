"""Values and keys from untrusted input, quoted and capped for messages: one line, bounded length."""

from __future__ import annotations

import re
import reprlib

#: longest quoted value or key shown in a message (the repr, before the "... (N characters)" note)
MAX_SHOWN = 60
#: a key shown bare in a field path (anything else is quoted: key['...'])
PLAIN_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_-]{0,39}")


def shown(value: object, limit: int = MAX_SHOWN) -> str:
    """``repr(value)`` on one line, cut to about ``limit`` characters (``reprlib``: never built in full).

    A repr escapes newlines and control characters in strings, so the result never starts a line
    of output (``"x\\n::error file=x::"`` stays ``'x\\n::error file=x::'``). Long strings, big integers
    and containers are cut, with the full length of a long string noted, so a 100 kB value gives
    a message of about ``limit`` characters.
    """
    short = _repr(limit)
    try:
        text = short.repr(value)
    except Exception:  # noqa: BLE001 - a value whose repr fails is still shown
        bits = f" of {value.bit_length()} bits" if isinstance(value, int) else ""
        text = f"<{type(value).__name__}{bits}>"
    text = text.replace("\n", "\\n").replace("\r", "\\r")[: 2 * limit]
    if isinstance(value, str) and len(value) > limit:
        text += f" ({len(value)} characters)"
    return text


def _repr(limit: int) -> reprlib.Repr:
    """A ``reprlib.Repr`` that shows a few items per container and strings up to ``limit``."""
    r = reprlib.Repr()
    r.maxlevel, r.maxdict, r.maxlist, r.maxtuple, r.maxset, r.maxfrozenset = 3, 4, 6, 6, 4, 4
    r.maxstring, r.maxlong, r.maxother = limit, 40, limit
    return r


def key(name: object) -> str:
    """A dict key in a field path: ``.name`` for a plain identifier, ``[<quoted>]`` otherwise."""
    if isinstance(name, str) and PLAIN_KEY.fullmatch(name):
        return f".{name}"
    return f"[{shown(name, 40)}]"
