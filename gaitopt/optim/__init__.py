"""Periodic gait optimisation by direct collocation, solved by Ipopt.

====================================  ============================================
:mod:`~gaitopt.optim.spec`            :class:`GaitSpec`, :class:`HZD`,
                                      :class:`SolverOptions`: the problem
:mod:`~gaitopt.optim.schemes`         collocation schemes: defects, quadrature,
                                      interpolants, index maps
:mod:`~gaitopt.optim.transcription`   the NLP's variables and constraint blocks,
                                      with their bounds
:mod:`~gaitopt.optim.sparse_nlp`      block-wise sparse derivatives for Ipopt
:mod:`~gaitopt.optim.guess`           initial guesses
:mod:`~gaitopt.optim.ipopt`           Ipopt options by start mode, status mapping
:mod:`~gaitopt.optim.warmstart`       the sequence of attempts of a solve
:mod:`~gaitopt.optim.continuation`    sweeps: each point's start predicted
                                      along the chain
:mod:`~gaitopt.optim.solve`           :func:`optimize_gait`, solver caches
:mod:`~gaitopt.optim.assemble`        a :class:`Gait` from an NLP solution
:mod:`~gaitopt.optim.gait`            :class:`Gait`, the result, and its file
:mod:`~gaitopt.optim.verify`          independent checks of a gait
:mod:`~gaitopt.optim.stability`       the stability report of a gait, and its
                                      file group
====================================  ============================================
"""

from .gait import Gait, GaitDomain, load_gait
from .solve import clear_solver_cache, optimize_gait, prepare
from .spec import HZD, GaitSpec, SolverOptions, StabilityCheck
from .stability import StabilityReport
from .verify import GaitCheck, Resimulation, check_gait, resimulate

__all__ = [
    "HZD",
    "Gait",
    "GaitCheck",
    "GaitDomain",
    "GaitSpec",
    "Resimulation",
    "SolverOptions",
    "StabilityCheck",
    "StabilityReport",
    "check_gait",
    "clear_solver_cache",
    "load_gait",
    "optimize_gait",
    "prepare",
    "resimulate",
]
