"""Reading a gait library: lookup, interpolation between grid points, summaries.

>>> lib = GaitLibrary("lib")                          # doctest: +SKIP
>>> len(lib), lib.grid                                 # doctest: +SKIP
>>> gait = lib.query(speed=0.72, slope=0.01)           # the nearest solved gait
>>> lib.nearest(3, speed=0.72)                         # [(key, distance), ...]
>>> between = lib.interpolate(speed=0.72, slope=0.01)  # a gait between grid points
>>> refined = lib.interpolate(speed=0.72, slope=0.01, refine="auto")  # periodic
>>> table = lib.summary()                              # structured array (or DataFrame)

``len(lib)`` counts the solved gaits and iteration yields them (as
:class:`~gaitopt.optim.gait.Gait`, in grid order); :attr:`GaitLibrary.entries`
lists every stored point, failed ones included, with its status and message.

**Nearest** (:meth:`GaitLibrary.query`, and :meth:`GaitLibrary.nearest` for
the ``k`` nearest keys and their distances): the solved point closest to the
request in the grid's units, each axis divided by its grid spacing (a step
along any axis counts the same); axes not given are free; equal distances go
to the first point in grid order. A k-d tree over the solved points
(:class:`scipy.spatial.cKDTree`, one per set of axes asked for) answers in
about ``O(log n)``: microseconds to a millisecond on 100,000 points
(``benchmarks/bench_scale.py``).

**Opening and reading.** Opening a library reads its compact index (keys,
grid values, entry statuses) in one consistent snapshot; a row's messages and
metrics are read when asked for (:attr:`GaitLibrary.entries`), and a gait
when asked for (:meth:`GaitLibrary.gait`; its shard file is opened for it).
:meth:`GaitLibrary.summary` streams the index, reading no gait. A library
opened while it is being generated shows the points committed when it was
opened.

**Interpolation** (:meth:`GaitLibrary.interpolate`): multilinear between the
``2^d`` grid points around the request (all must be solved; an axis with one
value is fixed). Trajectories are blended in normalised time ``tau = t / T``:
angles and torques directly, rates as ``dq T``, accelerations as ``ddq T^2``
(rates in ``dq/dtau`` blend consistently), then rescaled by the blended
duration (the request's own duration where its spec fixes one: step length
over speed on a speed axis); HZD libraries blend the Bezier coefficients and the phase range as
well, which is what a phase-based controller uses. The result is checked:
``metrics["periodicity_residual"]`` is ``max |Delta(x-) - x+|`` with the
model's impact map at the request's slope (a solved gait has it near 1e-12),
and for HZD gaits ``metrics["zero_dynamics_mismatch"]`` compares the
restricted Poincaré map's fixed point with the blended gait's own ``sigma^2 /
2`` before impact. Above ``tol`` (default 0.05) the gait's ``status`` is
``not_periodic`` and ``success`` is False. The blend also carries its
corners' solver states blended with the same weights (NLP variables and
multipliers, where every corner has one of the same structure), so that it
warm-starts :func:`~gaitopt.optim.solve.optimize_gait` like a neighbour
(Ipopt's primal-dual warm start).

**Refinement** (``interpolate(..., refine=True)``, or ``refine="auto"`` to
refine only a blend above ``tol``): the request's own problem (the grid
point's spec and robot, :func:`~gaitopt.library.grid.spec_for` and
:func:`~gaitopt.library.grid.robot_for`) is solved by
:func:`~gaitopt.optim.solve.optimize_gait` warm-started from the blend, each
attempt capped at ``refine_max_iter`` iterations (default
:data:`REFINE_MAX_ITER`). The model is the one given (``model=``, or to the
constructor; its hash must be the library's) or is built from the stored
robot. The result is then an optimised gait at the request, with the solver's
status (``optimal``, ...), its iterations, and a message saying it was refined
from the interpolant (``metrics["interpolant_residual"]`` keeps the blend's
residual; where the warm start fails, the solver's own fallbacks, a cold
solve among them, run under the same cap, and the message names them). A
refinement that fails returns the blend with its own status
(``interpolated`` or ``not_periodic``) and the solver's outcome in its
message; it never raises. The default is ``refine=False``: a blend needs no
solver and no compiled NLP, and keeps the status vocabulary below. Where the
problem has several local optima a refined gait need not be the one a cold
solve finds (``benchmarks/bench_library.py`` shows where).

Status vocabularies
-------------------
A library entry has its own vocabulary; its gaits use the one vocabulary of
:attr:`gaitopt.optim.gait.Gait.status` (:data:`gaitopt.optim.gait.STATUSES`):

* :data:`~gaitopt.library.store.ENTRY_STATUSES` (:class:`EntryStatus`), per
  stored point (``entries[key]["entry_status"]``): ``solved``, ``failed``
  (the stored gait's ``status`` says why) or ``error`` (no gait was produced).
* stored gaits carry an Ipopt outcome (:data:`~gaitopt.optim.gait.SOLVE_STATUSES`:
  ``optimal``, ``acceptable``, ...);
* a gait made by :meth:`GaitLibrary.interpolate` without refinement (or
  whose refinement failed), which no solver produced, carries one of
  :data:`~gaitopt.optim.gait.INTERPOLATION_STATUSES`:
  ``interpolated`` (it closes through the impact map within ``tol``;
  ``success`` True) or ``not_periodic`` (it does not; ``success`` False).
  Stored gaits never carry these.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections import OrderedDict
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .._util.validate import WrongType, choice, integer, number, show
from ..model.biped import BipedModel, build_model, model_hash
from ..model.robot import RobotSpec
from ..optim.gait import INTERPOLATION_STATUSES, Gait, InterpolationStatus, read_gait
from ..optim.solve import optimize_gait
from ..optim.spec import GaitSpec
from ..optim.warmstart import usable_state
from .entry import DECODE_ERRORS as _DECODE_ERRORS
from .grid import Grid, GridPoint, robot_for, spec_for
from .store import open_store

__all__ = ["INTERPOLATION_STATUSES", "REFINE_MAX_ITER", "GaitLibrary", "InterpolationStatus"]

#: The ``status`` of an interpolated gait (see the module docstring).


#: The default Ipopt iteration cap of each attempt of a refinement
#: (:meth:`GaitLibrary.interpolate`): on the five_link HZD libraries of
#: ``benchmarks/bench_library.py`` a refinement converges in 9 to 26 iterations.
REFINE_MAX_ITER = 50

#: How many corner gaits :meth:`GaitLibrary.interpolate` keeps read (requests that
#: move along the grid reuse their corners).
CORNER_CACHE = 64


def _blend_state(gaits: list[Gait], w: np.ndarray) -> dict[str, Any]:
    """The corners' solver states blended with the weights ``w`` (NLP variables and
    multipliers), where every corner has a usable one of the same structure; else
    empty."""
    states = [g.solver_state for g in gaits]
    if not all(usable_state(st) and {"lam_x", "lam_g"} <= set(st) for st in states):
        return {}
    keys = ("w", "lam_x", "lam_g")
    shapes = {tuple(np.shape(st[k]) for k in keys) for st in states}
    if len({st.get("structure") for st in states}) != 1 or len(shapes) != 1:
        return {}
    out: dict[str, Any] = {
        k: np.tensordot(w, np.stack([np.asarray(st[k], float) for st in states]), axes=1)
        for k in keys
    }
    out["structure"] = states[0]["structure"]
    return out


def _check_grid_positions(
    path: Any, grid: Grid, keys: list[str], points: np.ndarray, idx: np.ndarray
) -> None:
    """Every stored point's multi-index lies inside the grid, and the grid's values at
    it are the point's values (else a damaged library, naming the entry)."""
    for j, name in enumerate(grid.names):
        values = np.asarray(grid.axes[name], float)
        col = idx[:, j] if len(keys) else np.zeros(0, np.int64)
        bad = np.flatnonzero((col < 0) | (col >= len(values)))
        if bad.size:
            k = int(bad[0])
            raise ValueError(
                f"{path}: damaged library: entry {keys[k]!r}: point_index[{j}] is {int(col[k])}, "
                f"outside the {name} axis (0 to {len(values) - 1})"
            )
        off = np.flatnonzero(values[col] != points[:, j]) if len(keys) else col
        if off.size:
            k = int(off[0])
            at, want = int(col[k]), float(values[col[k]])
            raise ValueError(
                f"{path}: damaged library: entry {keys[k]!r}: {name} is {float(points[k, j])!r}, "
                f"but the grid's value at point_index[{j}] = {at} is {want!r}"
            )


class GaitLibrary:
    """A gait library (see the module docstring).

    Parameters
    ----------
    path : path-like
        The library folder written by :func:`gaitopt.library.generate` (or a
        version-1 library file, read as well: :mod:`gaitopt.library.store`).
    model : BipedModel, optional
        When given, the library's model hash must match ``model.hash``.
    """

    def __init__(self, path: str | os.PathLike[str], model: Any = None) -> None:
        if not isinstance(path, (str, os.PathLike)) or not str(path):
            raise ValueError(f"path: expected a library file path, got {path!r}")
        if model is not None and not isinstance(model, BipedModel):
            raise ValueError(f"model: expected a BipedModel or None, got {type(model).__name__}")
        self.path = Path(path)
        self._store = open_store(self.path)
        header = self._store.header
        if model is not None and model.hash != header["model_hash"]:
            raise ValueError(
                f"{self.path}: built for model {header['model_hash']}, not for this model "
                f"({model.hash})"
            )
        self.model_hash: str = header["model_hash"]
        try:
            self.robot = RobotSpec.from_dict(header["robot"])
            self.base_spec = GaitSpec.from_dict(header["spec"])
            self.grid = Grid.from_dict(header["grid"])
        except _DECODE_ERRORS as exc:
            raise ValueError(f"{self.path}: damaged library header: {exc}") from None
        self.stability_controller: str = header.get("stability", "")
        self.created: str = str(header.get("created", ""))
        self.version: int = int(self._store.version)
        # The compact index of one snapshot (what lookups need; rows are read on demand).
        keys, points, idx, status = self._store.columns()
        if tuple(self._store.header["grid"]) != self.grid.names:
            raise ValueError(f"{self.path}: damaged library header: the grid's axes differ")
        _check_grid_positions(self.path, self.grid, keys, points, idx)
        self._keys = keys
        self._pos = {k: i for i, k in enumerate(keys)}
        self._points = points
        self._idx = idx
        self._status = np.asarray(status, dtype="U6")
        self._solved = np.flatnonzero(self._status == "solved")  # positions, a snapshot
        order = np.lexsort(idx.T[::-1]) if len(keys) else np.zeros(0, np.int64)
        self._rank = np.empty(len(keys), np.int64)
        self._rank[order] = np.arange(len(keys))
        self._trees: dict[tuple[str, ...], tuple[Any, np.ndarray]] = {}
        self._corners: OrderedDict[str, Gait] = OrderedDict()
        self._models: dict[str, Any] = {}
        if model is not None:
            self._models[model.hash] = model

    @classmethod
    def open(cls, path: str | os.PathLike[str], model: Any = None) -> GaitLibrary:
        """Open a library file (the same as the constructor)."""
        return cls(path, model)

    # ----------------------------------------------------------- access
    @property
    def hzd(self) -> bool:
        return self.base_spec.hzd is not None

    @property
    def entries(self) -> Mapping[str, dict[str, Any]]:
        """Every stored point by key: ``point``, ``index``, ``entry_status``,
        ``status``, ``message`` and a few metrics (a mapping that reads each row
        from the index when asked; iterating it streams the index)."""
        return _Entries(self)

    def _row(self, key: str) -> dict[str, Any] | None:
        if key not in self._pos:
            return None
        row = self._store.row(key)
        if row is None:  # rows are only ever added: the index is damaged
            raise ValueError(
                f"{self.path}: damaged library: the index listed {key!r} when it was opened "
                "and has no row for it now"
            )
        return row

    def _solved_keys(self) -> list[str]:
        solved = self._solved
        return [self._keys[i] for i in solved[np.argsort(self._rank[solved])]]

    def __len__(self) -> int:
        return int(self._solved.size)

    def __iter__(self) -> Iterator[Gait]:
        for key in self._solved_keys():
            yield self.gait(key)

    def __contains__(self, key: object) -> bool:
        return key in self._pos

    def gait(self, key: str) -> Gait:
        """The stored gait of one point (by key; failed solves too)."""
        row = self._row(key)
        if row is None:
            raise KeyError(f"{self.path}: no point {key!r}")
        with self._store.group(key, row) as (g, where):
            if "format" not in g.attrs:
                raise ValueError(f"{self.path}: point {key} has no gait ({row['entry_message']})")
            try:
                return read_gait(g, where)
            except _DECODE_ERRORS as exc:
                if str(exc).startswith(str(self.path)):
                    raise ValueError(str(exc)) from None
                raise ValueError(f"{where}: damaged gait: {exc}") from None

    def _corner(self, key: str) -> Gait:
        """A stored gait for a blend, from a small cache of the last ones read (the
        blend copies what it uses, so the cached gaits are never handed out)."""
        cache = self._corners
        if key in cache:
            cache.move_to_end(key)
            return cache[key]
        gait = cache[key] = self.gait(key)
        while len(cache) > CORNER_CACHE:
            cache.popitem(last=False)
        return gait

    def stability(self, key: str) -> dict[str, Any] | None:
        """The stored stability analysis of one point, with its eigenvalues."""
        row = self._row(key)
        if row is None or row.get("stability") is None:
            return None
        with self._store.group(key, row) as (g, _):
            out = dict(row["stability"])
            ev = g["stability"]["eigenvalues"]
            kind = getattr(getattr(ev, "dtype", None), "kind", None)  # a group has none
            if kind is None or kind not in "iufc" or ev.ndim != 1:
                raise ValueError(
                    f"{self.path}: damaged library: entry {key!r}: stability/eigenvalues must "
                    f"be a vector of numbers, got {getattr(ev, 'dtype', type(ev).__name__)}"
                )
            out["eigenvalues"] = np.asarray(ev[()], complex)
        return out

    # ------------------------------------------------------------ lookup
    def _request(self, values: dict[str, float], need_all: bool) -> dict[str, float]:
        for k, v in values.items():
            if k not in self.grid.axes:
                raise ValueError(
                    f"{k}: not an axis of this library (axes: {', '.join(self.grid.names)})"
                )
            number(k, v)
        if need_all:
            for k, vals in self.grid.axes.items():
                if k not in values:
                    if len(vals) == 1:
                        values = {**values, k: vals[0]}
                    else:
                        raise ValueError(
                            f"{k}: give a value (the grid spans {vals[0]}..{vals[-1]})"
                        )
        return {k: float(v) for k, v in values.items()}

    def _spacing(self, axis: str) -> float:
        vals = np.asarray(self.grid.axes[axis])
        return float(np.min(np.diff(np.sort(vals)))) if vals.size > 1 else 1.0

    def _tree(self, axes: tuple[str, ...]) -> tuple[Any, np.ndarray]:
        """A k-d tree over the solved points on ``axes`` (in grid steps), and the
        solved points' positions in the index."""
        if axes not in self._trees:
            from scipy.spatial import cKDTree

            solved = self._solved
            cols = np.array([self.grid.names.index(a) for a in axes], np.int64)
            scale = np.array([1.0 / self._spacing(a) for a in axes])
            x = self._points[np.ix_(solved, cols)] * scale
            self._trees[axes] = (cKDTree(x), solved)
        return self._trees[axes]

    def nearest(self, k: int = 1, **values: float) -> list[tuple[str, float]]:
        """The ``k`` solved points nearest to ``values``, nearest first.

        Distances are in grid steps: each axis is divided by its grid spacing
        (a step along any axis counts the same); axes not given are free. Equal
        distances are ordered by the grid's order. A k-d tree over the solved
        points (built once per set of axes given) answers in about
        ``O(log n)``.

        Parameters
        ----------
        k : int
            How many points, >= 1 (fewer if the library has fewer solved).
        **values : float
            The request, on any of the grid's axes.

        Returns
        -------
        list of (str, float)
            Each point's key and its distance.

        Raises
        ------
        LookupError
            The library has no solved gait.
        """
        k = integer("k", k, lo=1)
        req = self._request(values, need_all=False)
        axes = tuple(a for a in self.grid.names if a in req)
        solved = self._solved
        if solved.size == 0:
            raise LookupError(f"{self.path}: the library has no solved gait")
        if not axes:  # every solved point is at distance 0
            pos = solved[np.argsort(self._rank[solved])][:k]
            return [(self._keys[i], 0.0) for i in pos]
        tree, solved = self._tree(axes)
        x = np.array([req[a] / self._spacing(a) for a in axes])
        kk = min(k, solved.size)
        d, _ = tree.query(x, k=kk)
        d_k = float(np.atleast_1d(d)[-1])
        # Every point as near as the k-th (ties, in grid order).
        near = np.asarray(tree.query_ball_point(x, r=d_k * (1 + 1e-9) + 1e-12), np.int64)
        dist = np.linalg.norm(tree.data[near] - x, axis=1)
        pos = solved[near]
        order = np.lexsort((self._rank[pos], np.round(dist, 12)))[:kk]
        return [(self._keys[pos[j]], float(dist[j])) for j in order]

    def query(self, **values: float) -> Gait:
        """The solved gait nearest to ``values`` (see the module docstring)."""
        if self._solved.size == 0:
            self._request(values, need_all=False)
            raise LookupError(f"{self.path}: the library has no solved gait")
        return self.gait(self.nearest(1, **values)[0][0])

    # ----------------------------------------------------- interpolation
    def _model_for(self, robot: RobotSpec) -> Any:
        h = model_hash(robot)
        if h not in self._models:
            self._models[h] = build_model(robot)
        return self._models[h]

    def _check_model(self, model: Any) -> None:
        """Refuse a ``model`` of another hash; remember the library's own."""
        if not isinstance(model, BipedModel):
            raise WrongType(f"model: expected a BipedModel or None, got {type(model).__name__}")
        if model.hash != self.model_hash:
            raise ValueError(
                f"model: {self.path} was built for model {self.model_hash}, not for this "
                f"model ({model.hash}); pass the library's model, or none to build it from "
                "the stored robot"
            )
        self._models.setdefault(model.hash, model)

    def interpolate(
        self,
        tol: float = 0.05,
        *,
        refine: bool | str = False,
        refine_max_iter: int = REFINE_MAX_ITER,
        model: Any = None,
        **values: float,
    ) -> Gait:
        """A gait between the grid points around ``values`` (see the module docstring).

        Parameters
        ----------
        tol : float
            The largest periodicity residual (and, for HZD, relative
            zero-dynamics mismatch) of a blend that counts as periodic, > 0
            (default 0.05).
        refine : {False, True, "auto"}
            ``False`` (default): return the blend. ``True``: solve the
            request's own problem warm-started from the blend and return the
            optimised gait. ``"auto"``: refine only a blend above ``tol``
            (status ``not_periodic``). See "Refinement" in the module
            docstring.
        refine_max_iter : int
            Ipopt iteration cap of each attempt of the refinement, >= 1
            (default :data:`REFINE_MAX_ITER`; the spec's own ``max_iter``
            where smaller).
        model : BipedModel, optional
            The library's model (its hash must be the library's), used for
            the request's robot when that is the library's robot; otherwise
            (another slope, or none given) the model is built from the stored
            robot, once per robot (a model given to the constructor counts as
            given here).
        **values : float
            The request, one value per grid axis (an axis with one value may
            be left out).

        Returns
        -------
        Gait
            Unrefined, its ``status`` is one of :data:`INTERPOLATION_STATUSES`
            (``interpolated`` or ``not_periodic``), never a solver's. Refined,
            the solver's status (``optimal``, ...), with a message saying it
            was refined from the interpolant and in how many iterations; a
            refinement that fails returns the blend (its own status) with the
            solver's outcome in its message, never raises.

        Raises
        ------
        ValueError
            A value outside the grid, a missing axis, a corner that is not
            solved, a bad option, or a ``model`` of another hash.
        """
        number("tol", tol, lo=0.0, lo_open=True)
        if isinstance(refine, str):
            mode = choice("refine", refine, ("auto",))
        elif isinstance(refine, (bool, np.bool_)):
            mode = "always" if refine else "never"
        else:
            raise WrongType(f"refine: must be True, False or 'auto', got {show(refine)}")
        refine_max_iter = integer("refine_max_iter", refine_max_iter, lo=1)
        if model is not None:
            self._check_model(model)
        req = self._request(values, need_all=True)
        corners: list[tuple[tuple[int, ...], float]] = [((), 1.0)]
        for axis in self.grid.names:
            vals = np.asarray(self.grid.axes[axis])
            v = req[axis]
            order = np.argsort(vals)
            sv = vals[order]
            if not sv[0] - 1e-12 <= v <= sv[-1] + 1e-12:
                raise ValueError(f"{axis}: {v} is outside the grid [{sv[0]}, {sv[-1]}]")
            if sv.size == 1:
                pairs = [(int(order[0]), 1.0)]
            else:
                j = int(np.clip(np.searchsorted(sv, v) - 1, 0, sv.size - 2))
                w = (v - sv[j]) / (sv[j + 1] - sv[j])
                pairs = [(int(order[j]), 1.0 - w), (int(order[j + 1]), w)]
            corners = [((*idx, i), wt * w) for idx, wt in corners for i, w in pairs if w > 0]
        gaits, weights = [], []
        for idx, wt in corners:
            p = GridPoint(
                idx, tuple((a, self.grid.axes[a][i]) for a, i in zip(self.grid.names, idx))
            )
            row = self._row(p.key)
            if row is None or row["entry_status"] != "solved":
                why = "missing" if row is None else row["status"]
                raise ValueError(f"interpolate: the grid point {p.key} is {why}, not solved")
            gaits.append(self._corner(p.key))
            weights.append(wt)
        blend = self._blend(gaits, np.asarray(weights) / np.sum(weights), req, tol)
        if mode == "always" or (mode == "auto" and not blend.success):
            return self._refine(blend, refine_max_iter)
        return blend

    def _refine(self, blend: Gait, max_iter: int) -> Gait:
        """The request's problem solved from ``blend`` (see the module docstring)."""
        model = self._model_for(blend.robot)
        spec = blend.spec
        if max_iter < spec.solver.max_iter:
            spec = spec.replace(solver=dataclasses.replace(spec.solver, max_iter=max_iter))
        gait = optimize_gait(model, spec, guess=blend)
        residual = blend.metrics["periodicity_residual"]
        budget = f"{gait.iterations} Ipopt iterations (at most {max_iter} per attempt)"
        if not gait.success:
            message = (
                f"{blend.message}; the refinement from it failed after {budget}: "
                f"{gait.status}: {gait.message}"
            )
            return dataclasses.replace(blend, message=message)
        message = (
            f"refined from the interpolant (periodicity residual {residual:.2e}) in {budget}: "
            f"{gait.message}"
        )
        metrics = {**gait.metrics, "interpolant_residual": residual}
        return dataclasses.replace(gait, metrics=metrics, message=message)

    def _blend(self, gaits: list[Gait], w: np.ndarray, req: dict[str, float], tol: float) -> Gait:
        g0 = gaits[0]
        for g in gaits[1:]:
            if (g.scheme, g.degree, g.intervals) != (g0.scheme, g0.degree, g0.intervals):
                raise ValueError("interpolate: the corner gaits have different meshes")
        point = GridPoint((), tuple(sorted(req.items())))
        spec = spec_for(self.base_spec, point)
        # The request's duration where its spec fixes one (a speed axis: step
        # length over speed), else the blend.
        T = spec.duration_fixed or float(np.dot(w, [g.duration for g in gaits]))

        def mix(f: Any) -> np.ndarray:
            return np.tensordot(w, np.stack([np.asarray(f(g), float) for g in gaits]), axes=1)

        nq = g0.nq
        q = mix(lambda g: g.q)
        dq = mix(lambda g: g.dq * g.duration) / T
        ddq = mix(lambda g: g.ddq * g.duration**2) / T**2

        def state_mix(attr: str) -> np.ndarray:
            x = mix(
                lambda g: np.concatenate(
                    [getattr(g, attr)[:nq], getattr(g, attr)[nq:] * g.duration]
                )
            )
            return np.concatenate([x[:nq], x[nq:] / T])

        x_minus, x_plus = state_mix("x_minus"), state_mix("x_plus")
        robot = robot_for(self.robot, point)
        bezier = phase_range = None
        if all(g.bezier is not None for g in gaits):
            bezier = mix(lambda g: g.bezier)
            lo, hi = (float(v) for v in mix(lambda g: np.asarray(g.phase_range)))
            phase_range = (lo, hi)
        # The request's robot differs from the library's in its slope at most: the
        # library's model evaluates its impact map with that slope as a parameter
        # (no model is built per slope; the restricted map of HZD gaits needs one).
        base = self._model_for(self.robot)
        p = base.param_vector(slope=robot.slope)
        imp = base.parametric["impact"](q=x_minus[:nq], dq=x_minus[nq:], p=p)
        x_pred = np.concatenate(
            [np.asarray(imp["q_plus"]).ravel(), np.asarray(imp["dq_plus"]).ravel()]
        )
        residual = float(np.abs(x_pred - x_plus).max())
        metrics = {
            "duration": T,
            "step_length": float(np.dot(w, [g.metrics.get("step_length", np.nan) for g in gaits])),
            "periodicity_residual": residual,
            "peak_torque": float(np.abs(mix(lambda g: g.u)).max()) if g0.u.size else 0.0,
        }
        metrics["speed"] = metrics["step_length"] / T
        ok = residual <= tol
        message = f"blended from {len(gaits)} grid points; periodicity residual {residual:.2e}"
        status: InterpolationStatus = "interpolated"
        gait = Gait(
            status=status,
            success=True,
            message=message,
            cost=float(np.dot(w, [g.cost for g in gaits])),
            iterations=0,
            timing={},
            spec=spec,
            robot=robot,
            model_hash=model_hash(robot),
            scheme=g0.scheme,
            degree=g0.degree,
            intervals=g0.intervals,
            duration=T,
            t=g0.t / g0.duration * T,
            q=q,
            dq=dq,
            ddq=ddq,
            t_u=g0.t_u / g0.duration * T,
            u=mix(lambda g: g.u),
            x_minus=x_minus,
            x_plus=x_plus,
            impulse=mix(lambda g: g.impulse),
            metrics=metrics,
            constraint_violation=math.nan,
            bezier=bezier,
            phase_range=phase_range,
            phase=g0.phase,
            solver_state=_blend_state(gaits, w),
        )
        if bezier is not None:
            from ..sim.zero_dynamics import restricted_map

            rm = restricted_map(self._model_for(robot), gait)
            mismatch = abs(rm.zeta_star - rm.zeta_gait) / max(abs(rm.zeta_gait), 1e-12)
            metrics["zero_dynamics_mismatch"] = float(mismatch)
            metrics["zero_dynamics_delta2"] = float(rm.delta2)
            ok = ok and mismatch <= tol
            message += f"; zero-dynamics fixed point off by {mismatch:.2%}"
        if not ok:
            message += f" (above tol = {tol})"
            status = "not_periodic"
            return dataclasses.replace(gait, status=status, success=False, message=message)
        return dataclasses.replace(gait, message=message)

    # ----------------------------------------------------------- summary
    def summary(self, as_pandas: bool | None = None) -> Any:
        """One row per stored point: the axes, status, cost, iterations, time and the
        main metrics (and the stability when stored). A pandas DataFrame when pandas
        is installed (or ``as_pandas=True``), else a numpy structured array."""
        names = list(self.grid.names)
        metric_names = [
            m
            for m in (
                "duration",
                "step_length",
                "speed",
                "cost_of_transport",
                "peak_torque",
                "min_clearance",
                "periodicity_residual",
            )
            if m not in names
        ]
        dtype = (
            [("key", "U96")]
            + [(n, "f8") for n in names]
            + [
                ("entry_status", "U16"),
                ("status", "U24"),
                ("success", "?"),
                ("cost", "f8"),
                ("iterations", "i8"),
                ("elapsed", "f8"),
            ]
            + [(m, "f8") for m in metric_names]
            + [("stable", "?"), ("max_abs_eigenvalue", "f8")]
        )
        rows = []
        ranks = []
        for key, r in self._store.rows():  # streamed from the index
            if key not in self._pos:  # stored after this library was opened
                continue
            st = r["stability"] or {}
            ranks.append(self._rank[self._pos[key]])
            rows.append(
                (
                    key,
                    *[r["point"].get(n, np.nan) for n in names],
                    r["entry_status"],
                    r["status"],
                    r["success"],
                    r["cost"],
                    r["iterations"],
                    r["elapsed"],
                    *[float(r["metrics"].get(m, np.nan)) for m in metric_names],
                    bool(st.get("stable", False)),
                    float(st.get("max_abs", np.nan)),
                )
            )
        rows = [rows[i] for i in np.argsort(np.asarray(ranks, np.int64))]
        arr = np.array(rows, dtype=dtype)
        if as_pandas is False:
            return arr
        try:
            import pandas as pd  # optional, and slow to import: only when asked for
        except ImportError:
            if as_pandas:
                raise
            return arr
        return pd.DataFrame.from_records(arr).set_index("key")

    def __repr__(self) -> str:
        return (
            f"GaitLibrary({str(self.path)!r}, {len(self)} solved of {len(self._keys)} stored, "
            f"grid {self.grid})"
        )


class _Entries(Mapping[str, dict[str, Any]]):
    """A library's stored points by key, each row read from the index when asked."""

    def __init__(self, lib: GaitLibrary) -> None:
        self._lib = lib

    def __getitem__(self, key: str) -> dict[str, Any]:
        row = self._lib._row(key)
        if row is None:
            raise KeyError(key)
        return row

    def __iter__(self) -> Iterator[str]:
        return iter(self._lib._keys)

    def __len__(self) -> int:
        return len(self._lib._keys)

    def __contains__(self, key: object) -> bool:
        return key in self._lib._pos

    def items(self) -> Any:  # streamed: one read of the index, not one per key
        return [(k, r) for k, r in self._lib._store.rows() if k in self._lib._pos]

    def values(self) -> Any:
        return [r for _, r in self.items()]
