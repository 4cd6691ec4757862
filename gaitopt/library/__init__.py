"""Gait libraries: grids of gaits generated offline, in parallel or on Dask, in one HDF5 file.

=============================  =================================================
:func:`generate`               solve every grid point by continuation into a file
:class:`GaitLibrary`           open a library: lookup, interpolation, summary
:class:`Grid`                  the axes (``speed``, ``step_length``, ``slope``)
:func:`parse_range`            ``"0.3:1.2:0.1"`` to values
:class:`LibraryReference`      gait transitions: the library's gait per step
                               in closed loop (:mod:`~gaitopt.library.transitions`)
:class:`TransitionReport`      such a run, step by step
=============================  =================================================

The library's status vocabularies (``entry_status`` of a stored point:
:data:`ENTRY_STATUSES`; ``status`` of an interpolated gait:
:data:`INTERPOLATION_STATUSES`) are described in :mod:`gaitopt.library.query`.
See :mod:`gaitopt.library.store` for the file's schema and its crash safety,
:mod:`gaitopt.library.executors` for where solves run, and
:mod:`gaitopt.library.grid` for the continuation chains.
"""

from .generate import LibraryReport, generate
from .grid import Grid, GridPoint, parse_range
from .query import INTERPOLATION_STATUSES, GaitLibrary, InterpolationStatus
from .store import ENTRY_STATUSES, EntryStatus
from .transitions import LibraryReference, TransitionReport

__all__ = [
    "ENTRY_STATUSES",
    "INTERPOLATION_STATUSES",
    "EntryStatus",
    "GaitLibrary",
    "Grid",
    "GridPoint",
    "InterpolationStatus",
    "LibraryReference",
    "LibraryReport",
    "TransitionReport",
    "generate",
    "parse_range",
]
