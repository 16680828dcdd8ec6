"""Typed errors raised at the library's boundaries, and the one-line form in which the CLI shows them."""

ECHO_CHARS = 100  # longest echo of a user's value or key inside a message
LINE_CHARS = 1000  # longest error line the CLI prints


class NcsmError(Exception):
    """Base class of every error ncsm raises on purpose."""


class ScenarioError(NcsmError, ValueError):
    """A scenario file or value is invalid. The message names the field path."""


class EstimationError(NcsmError, ValueError):
    """A camera-space model cannot be estimated from the given samples."""


class OutputError(NcsmError, OSError):
    """An output location (``--out``) cannot be written. The message names the option and the path."""


def one_line(text: str, limit: int = LINE_CHARS) -> str:
    """``text`` as one printable line: control characters (newlines …) escaped; if longer than ``limit``
    characters, its middle is replaced by the number of characters cut (both ends stay readable)."""
    text = str(text)
    keep = max(limit - 30, 2) // 2
    if len(text) <= limit:
        shown = _escape(text)
        if len(shown) <= limit:
            return shown
        return f"{shown[:keep]}…({len(shown) - 2 * keep} characters cut)…{shown[-keep:]}"
    head, tail = _escape(text[:keep])[:keep], _escape(text[-keep:])[-keep:]  # escape only what is shown
    return f"{head}…({len(text) - 2 * keep} characters cut)…{tail}"


def _escape(text: str) -> str:
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in text)


def echo(value: object, limit: int = ECHO_CHARS) -> str:
    """A user's value as shown inside a message: its ``repr`` (strings quoted), one line, at most ``limit`` characters."""
    return one_line(repr(value), limit)


def echo_name(name: object, limit: int = ECHO_CHARS) -> str:
    """A user's key or file name as shown inside a message: unquoted, one line, at most ``limit`` characters."""
    return one_line(str(name), limit)
