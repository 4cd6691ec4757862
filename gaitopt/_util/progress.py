"""Progress reporting: one convention for every long-running function.

A ``progress`` argument is a :data:`Progress`, ``bool | Callable[[str], None]``:

``True``
    the function's own display: a tqdm bar with an ETA where it counts items
    (:func:`gaitopt.library.generate`), lines printed to stderr otherwise
    (:func:`gaitopt.apps.demo.run`): standard output is for results;
``False``
    nothing;
a callable
    receives every progress line (a ``str`` without a trailing newline) and
    nothing is printed or drawn.

``None`` is accepted as ``False``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

__all__ = ["Progress", "line_sink", "print_line"]

#: The type of a ``progress`` argument (see the module docstring).
Progress = bool | Callable[[str], None]


def print_line(line: str) -> None:
    """A progress line on stderr (the display of ``progress=True``)."""
    sys.stderr.write(line + "\n")
    sys.stderr.flush()


def line_sink(progress: Progress | None, name: str = "progress") -> Callable[[str], None] | None:
    """Where progress lines go: stderr for ``True``, ``None`` (nowhere) for ``False``
    or ``None``, the callable itself otherwise.

    Raises
    ------
    ValueError
        For anything else, naming the argument.
    """
    if progress is True:
        return print_line
    if progress is False or progress is None:
        return None
    if callable(progress):
        return progress
    raise ValueError(
        f"{name}: must be True, False or a callable taking a line of text, got {progress!r}"
    )
