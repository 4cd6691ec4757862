"""Gait libraries: grids of gaits generated offline, in parallel or on Dask, into a folder.

=============================  =================================================
:func:`generate`               solve every grid point by continuation into a library
:class:`GaitLibrary`           open a library: lookup, interpolation, summary
:func:`migrate`                convert a version-1 library file into a folder
:class:`Grid`                  the axes (``speed``, ``step_length``, ``slope``)
:func:`parse_range`            ``"0.3:1.2:0.1"`` to values
:class:`LibraryReference`      gait transitions: the library's gait per step
                               in closed loop (:mod:`~gaitopt.library.transitions`)
:class:`TransitionReport`      such a run, step by step
=============================  =================================================

The library's status vocabularies (``entry_status`` of a stored point:
:data:`ENTRY_STATUSES`; ``status`` of an interpolated gait:
:data:`INTERPOLATION_STATUSES`) are described in :mod:`gaitopt.library.query`.
See :mod:`gaitopt.library.store` for the library's schema (an SQLite index and HDF5
shards; version-1 files are read too) and its crash safety,
:mod:`gaitopt.library.executors` for where solves run, and
:mod:`gaitopt.library.grid` for the continuation chains.
"""

from .generate import LibraryReport, generate
from .grid import Grid, GridPoint, parse_range
from .query import INTERPOLATION_STATUSES, GaitLibrary, InterpolationStatus
from .store import ENTRY_STATUSES, EntryStatus, migrate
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
    "migrate",
    "parse_range",
]
