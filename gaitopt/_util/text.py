"""Text that any UTF-8 file, JSON reader or web page takes."""

from __future__ import annotations

__all__ = ["valid_unicode"]


def valid_unicode(s: str) -> str:
    """``s`` as valid Unicode: a path's undecodable bytes (which Python keeps as lone
    surrogates, and no UTF-8 file, MATLAB string, JSON reader or web page takes) become
    U+FFFD."""
    return s.encode("utf-8", "surrogateescape").decode("utf-8", "replace")
