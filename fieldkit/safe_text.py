"""Terminal-safe text: strings from a recording never reach a terminal (or a comment line) raw.

Topic names, message types, frame ids and metadata come from files other
people wrote. Printed as they are, an ANSI escape sequence in a topic name
clears the screen or recolours the output, a carriage return overwrites the
line, and a newline forges a line of its own (a fake ``[error]`` finding in
``fieldkit inspect``). :func:`escape` turns every control character into a
visible escape (``\\x1b``, ``\\n``, ``\\r``, ``\\u202e``), so one field
stays one field on one line; :func:`escape_lines` does the same for a block
of text whose own line breaks are meant (a rendered TOML file, a table).
:func:`document` is the one edge for reports (HTML and Markdown): every
string of a report passes through it before the page is written.
"""

from __future__ import annotations

import re
import unicodedata

__all__ = ["escape", "escape_lines", "one_line", "document"]

_NAMED = {"\n": "\\n", "\r": "\\r", "\t": "\\t", "\\": "\\\\"}
# bidirectional overrides and isolates reorder what follows them on a terminal ("Trojan source")
_BIDI = frozenset("\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069\u200e\u200f\u061c")


def _is_unsafe(ch: str) -> bool:
    if ch in _BIDI:
        return True
    cat = unicodedata.category(ch)
    return cat == "Cc" or cat in ("Zl", "Zp")  # C0, DEL, C1 controls; line and paragraph separators


def _code(ch: str) -> str:
    if ch in _NAMED:
        return _NAMED[ch]
    n = ord(ch)
    return f"\\x{n:02x}" if n < 0x100 else f"\\u{n:04x}"


_UNSAFE = re.compile("[\\\\\x00-\x1f\x7f-\x9f\u2028\u2029" + "".join(sorted(_BIDI)) + "]")


def escape(text: object) -> str:
    """``text`` as one terminal-safe line: control characters (newlines too) and backslashes escaped.

    Backslashes are doubled so the escaped form is unambiguous: a topic
    literally named ``a\\x1b`` prints differently from one holding ESC.
    """
    s = str(text)
    if not _UNSAFE.search(s):
        return s
    return "".join(_code(ch) if ch == "\\" or _is_unsafe(ch) else ch for ch in s)


def escape_lines(text: object) -> str:
    """``text`` with its line breaks kept and every other control character escaped.

    For output that is multi-line by design; strings from a recording inside
    it must have been passed through :func:`escape` when the text was built,
    or a newline they hold is indistinguishable from a real one.
    """
    return "\n".join(_escape_keep_tabs(line) for line in str(text).split("\n"))


def _escape_keep_tabs(line: str) -> str:
    if not _UNSAFE.search(line):
        return line
    return "".join(_code(ch) if ch not in "\t\\" and _is_unsafe(ch) else ch for ch in line)


def one_line(text: object) -> str:
    """An error message as one safe line: every control character escaped, newlines too (``\\n``).

    The message may quote a topic name; escaping its newline (rather than
    turning it into a space) keeps the name recognisable. Backslashes are
    left alone, so paths and regular expressions in messages read as written.
    """
    s = str(text).strip()
    if not _UNSAFE.search(s):
        return s
    return "".join(_code(ch) if ch != "\\" and _is_unsafe(ch) else ch for ch in s)


def document(text: object) -> str:
    """``text`` for a report (HTML or Markdown): every control character as a visible escape, nothing else changed.

    A topic name holding ESC, BEL, a CSI sequence, CR or U+202E would otherwise
    be written raw into ``report.md`` (a terminal ``cat`` runs it, a viewer
    reorders the line) and ``report.html``. Backslashes stay as written (paths);
    HTML and Markdown syntax is escaped by the renderer, not here.
    """
    s = str(text)
    if not _UNSAFE.search(s):
        return s
    return "".join(_code(ch) if ch != "\\" and _is_unsafe(ch) else ch for ch in s)
