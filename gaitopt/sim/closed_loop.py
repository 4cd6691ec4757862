"""The closed loop as CasADi functions: plant + controller + reference + disturbances.

Structure and numbers are kept apart:

:class:`LoopStructure`
    everything built from the *structure* (model topology, controller type,
    reference kind and size, the kinds of disturbances and faults): the
    functions the simulator runs as generated C. One structure is built and
    compiled once and kept in a bounded, locked LRU cache
    (:data:`LOOP_CACHE`) keyed by :func:`structure_key`; it never holds the
    numbers of a run.
:class:`ClosedLoop`
    one run's binding: a cached :class:`LoopStructure` and the run's numbers
    (controller gains, reference tables, disturbance and fault data, the
    controller's initial states), packed by :meth:`ClosedLoop.data`.
    :func:`closed_loop` makes one.

The functions of a structure:

``step(X, t, h, data...) -> (X_next, diag)``
    one fixed-step RK4 step of the single-support dynamics, with the
    controller evaluated at every stage (continuous-time laws) or once per
    sample and held (sampled laws), and diagnostics at the step's start and
    end; the stages call one generated function of a state (the law and the
    dynamics, ``closed_loop_stage``; under a sampled law the dynamics alone,
    ``closed_loop_accel``, for the last three stages, the first sharing the law's
    terms), so its code is compiled once, not four times;
``chunk(X, t_k, h, data...)``
    ``K`` steps by ``mapaccum`` (the loop runs in C);
``impact(X_minus, t, faults) -> (X_plus, impulse, ...)``
    the plant's impact map with the leg relabelling, the controller's reset
    and the reference's phase reset;
``delta(X, t, u, data...)``
    the true uncertainty of the outputs' acceleration (the signal ``delta``)
    at a block of samples: computed after the run on the samples kept, not
    in every step;
``rhs(Xc, t, p_plant, data...)``
    the continuous right-hand side, for the adaptive integrator.

The nominal robot parameters are constants of the generated code (the loop
belongs to one model); the fault data, gains, reference tables and
disturbance numbers are inputs (``data...``: ``faults``, ``dist``, ``ctrl``,
then the reference's ``ref_<name>`` tables, then, with a non-ideal
:class:`~gaitopt.sim.plant.Plant`, its numbers ``plant``).

The closed-loop state is
``X = (x, z, tau, parity, latches, [u_held, s_c, [x_meas], [buf], [rng]])``:
the robot state, the controller states, the time since the last impact, the
number of impacts modulo 2, for every fault the parity when it began, and for
sampled controllers the held torques and the time since the last sample
(an impact makes the controller sample at once; with the plant's
``late_impact`` it samples that many periods later). With the plant's
measurement options (noise, quantisation, delay) a sampled loop also keeps
the measured state the controller holds (``x_meas``, 2 nq), with a delay the
``delay`` past measurements, oldest first (``buf``, 2 nq each), and with
noise the state of the Park-Miller generator (``rng``; 0 until the first
sample seeds it from the ``plant`` input). The law sees ``x_meas``, the
plant integrates ``x``; at an impact the measurements are relabelled like
the state.
"""

from __future__ import annotations

import hashlib
import re
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .._util.cache import LRUCache
from .._util.validate import WrongType, number, show
from ..controllers.base import ControlContext, Controller
from ..model import codegen
from ..model.biped import BipedModel
from ..optim.gait import Gait
from .disturbances import Disturbance, ParameterFault, unsupported_on_domains
from .domains import Cycle, ModePhysics
from .plant import LCG_MODULUS, LCG_MULTIPLIER, Plant, input_relabelling
from .reference import Reference, reference_from_gait

__all__ = [
    "LOOP_CACHE",
    "ClosedLoop",
    "FallLimits",
    "LoopStructure",
    "closed_loop",
    "structure_key",
]


@dataclass(frozen=True)
class FallLimits:
    """When a run counts as a fall.

    Parameters
    ----------
    hip_height : float, optional
        The hip below this height above the ground, m (default 0.6 leg
        lengths).
    torso_angle : float
        Any link outside the legs (a torso) beyond this angle from the
        vertical, rad (> 0, default 1.0; ``inf`` disables the check).
    ground_clearance : float
        A point other than the feet below this height, m (default 0: touching
        the ground).
    min_step_duration : float
        A touchdown this soon after the previous one ends the run (the feet
        shuffle on the spot), s (>= 0, default 0.02).
    """

    hip_height: float | None = None
    torso_angle: float = 1.0
    ground_clearance: float = 0.0
    min_step_duration: float = 0.02

    def __post_init__(self) -> None:
        s = object.__setattr__
        if self.hip_height is not None:
            s(self, "hip_height", number("FallLimits.hip_height", self.hip_height))
        s(
            self,
            "torso_angle",
            number(
                "FallLimits.torso_angle", self.torso_angle, lo=0.0, lo_open=True, allow_inf=True
            ),
        )
        s(self, "ground_clearance", number("FallLimits.ground_clearance", self.ground_clearance))
        s(
            self,
            "min_step_duration",
            number("FallLimits.min_step_duration", self.min_step_duration, lo=0.0),
        )


#: Samples per call of a structure's ``delta`` function.
DELTA_BLOCK = 250

#: The built and compiled structures, by :func:`structure_key` (bounded, locked).
LOOP_CACHE: LRUCache[LoopStructure] = LRUCache(maxsize=32)


class _Resets:
    """A set of a cycle's resets (:meth:`LoopStructure.resets`) and, once compiled, their
    compiled functions."""

    def __init__(self, key: tuple[str, str, bool], functions: list[ca.Function]) -> None:
        self.key = key
        self.functions = functions
        self.compiled: list[ca.Function] | None = None
        self.lock = threading.Lock()


#: The resets of the cycles of gaits of several domains, by (model hash, cycle key,
#: whether they take the plant's parameters): shared by the loops on them.
RESET_CACHE: LRUCache[_Resets] = LRUCache(maxsize=16)


def _pack(
    model: BipedModel,
    controller: Controller | None,
    reference: Reference | None,
    disturbances: tuple[Disturbance, ...],
    faults: tuple[ParameterFault, ...],
    plant: Plant | None = None,
) -> dict[str, np.ndarray]:
    """The numeric inputs of the compiled functions, in input order (``plant``:
    a non-ideal :class:`~gaitopt.sim.plant.Plant` or None)."""
    fdata = [v for f in faults for v in f.pack()]
    dist: list[float] = []
    for d in disturbances:
        values = list(d.pack(model))
        if len(values) != int(d.size(model)):
            raise ValueError(
                f"disturbances: {type(d).__name__}.pack gave {len(values)} numbers, "
                f"its size is {d.size(model)}"
            )
        dist += values
    ctrl: list[float] = []
    if controller is not None:
        for _, v in sorted(controller.parameters.items()):
            ctrl += list(np.asarray(v, float).ravel())
    out = {
        "faults": np.asarray(fdata, float),
        "dist": np.asarray(dist, float),
        "ctrl": np.asarray(ctrl, float),
    }
    if reference is not None:
        for k, v in reference.data.items():
            # Column-major, as CasADi reshapes it back.
            out[f"ref_{k}"] = np.asarray(v, float).ravel(order="F")
    if plant is not None:
        out["plant"] = plant.pack(model)
    return out


def structure_key(
    model: BipedModel,
    controller: Controller | None,
    reference: Reference | None,
    disturbances: tuple[Disturbance, ...] = (),
    faults: tuple[ParameterFault, ...] = (),
    *,
    n_ctrl: int | None = None,
    plant: Plant | None = None,
    cycle: Cycle | None = None,
) -> str:
    """What the generated code of a closed loop depends on (not the numbers).

    ``n_ctrl`` is the number of controller parameters (computed when not
    given); ``plant`` adds its :meth:`~gaitopt.sim.plant.Plant.structure`
    (an ideal plant is no plant); ``cycle`` the modes of a hybrid gait (the
    point-foot gait's is today's loop and adds nothing).
    """
    nz = 0 if controller is None else int(controller.state_size(model))
    if n_ctrl is None:
        n_ctrl = (
            0
            if controller is None
            else sum(int(np.asarray(v).size) for v in controller.parameters.values())
        )
    parts = [
        model.hash,
        "none" if controller is None else controller.structure(),
        "none" if reference is None else reference.structure(),
        ";".join(d.structure() for d in disturbances),
        ";".join(f.structure() for f in faults),
        str(nz),
        str((n_ctrl,)),
    ]
    if plant is not None and not plant.is_ideal:
        parts.append(plant.structure())
    if cycle is not None and not cycle.point_foot:
        parts.append(cycle.key())
    return hashlib.sha256("|".join(parts).encode()).hexdigest()[:16]


class LoopStructure:
    """The built (and, on demand, compiled) functions of one closed-loop structure.

    Built from one run's objects, of which only the structure is used (the
    controller's law and reset on symbolic parameters, the reference's
    lookups on symbolic tables, the disturbances' generalised forces on
    symbolic numbers); the numbers of every run are inputs. Thread-safe:
    the functions are built once under a lock.

    Parameters
    ----------
    model : BipedModel
    controller, reference, disturbances, faults
        Structural templates (see above).
    key : str
        The structure's :func:`structure_key`.
    data_sizes : dict
        Size of each numeric input, in input order.
    plant : Plant, optional
        The non-ideal plant options (structure only; an ideal plant is None).
    """

    def __init__(
        self,
        model: BipedModel,
        controller: Controller | None,
        reference: Reference | None,
        disturbances: tuple[Disturbance, ...],
        faults: tuple[ParameterFault, ...],
        key: str,
        data_sizes: dict[str, int],
        plant: Plant | None = None,
        cycle: Cycle | None = None,
    ) -> None:
        self.model = model
        #: The modes of a hybrid gait with more than the point foot (None: today's loop).
        self.cycle = None if cycle is None or cycle.point_foot else cycle
        self.physics = (
            []
            if self.cycle is None
            else [ModePhysics(model, m.contacts, self.cycle.watched) for m in self.cycle.modes]
        )
        self.key = key
        self.data_sizes = dict(data_sizes)
        self._controller = controller
        self._reference = reference
        self._disturbances = tuple(disturbances)
        self._dist_sizes = [int(d.size(model)) for d in self._disturbances]
        self._faults = tuple(faults)
        nq, nu = model.nq, model.nu
        self.nx = 2 * nq
        self.nz = 0 if controller is None else int(controller.state_size(model))
        self.sample_time = None if controller is None else controller.sample_time
        self.sampled = self.sample_time is not None
        self.n_faults = len(self._faults)
        layout = [
            ("x", self.nx),
            ("z", self.nz),
            ("tau", 1),
            ("parity", 1),
            ("latch", self.n_faults),
        ]
        self.plant = None if plant is None or plant.is_ideal else plant
        pl = self.plant
        self.measures = pl is not None and pl.measures
        if self.sampled:
            layout += [("u_held", nu), ("s_c", 1)]
            if pl is not None and pl.measures:
                layout.append(("x_meas", self.nx))
            if pl is not None and pl.delay:
                layout.append(("buf", pl.delay * self.nx))
            if pl is not None and pl.noisy:
                layout.append(("rng", 1))
        self.offsets: dict[str, slice] = {}
        k = 0
        for name, size in layout:
            self.offsets[name] = slice(k, k + size)
            k += size
        self.n_X = k
        self.n_cont = self.nx + self.nz + 1
        o = self.offsets
        #: The rows of ``X`` the ``delta`` function reads: x, tau, parity, latch.
        self.delta_rows = np.r_[
            np.arange(o["x"].start, o["x"].stop),
            o["tau"].start,
            o["parity"].start,
            np.arange(o["latch"].start, o["latch"].stop),
        ].astype(int)
        self._points = _fall_points(model)
        if self.cycle is not None:
            # The contact points touch the ground by design.
            self._points = [n for n in self._points if n not in model.robot.contact_points]
        self._leg_links = set(model.robot.legs[0]) | set(model.robot.legs[1])
        self._upper = [i for i, n in enumerate(model.coordinate_names) if n not in self._leg_links]
        self._lock = threading.RLock()
        self._functions: dict[str, ca.Function] | None = None
        self._plant: ca.Function | None = None
        self._compiled: dict[int, dict[str, ca.Function]] = {}
        self._maps: dict[tuple[int, int, int], ca.Function] = {}
        self.diag_names: list[tuple[str, int]] = []

    # ---------------------------------------------------------- symbolic
    def _symbols(self) -> dict[str, Any]:
        return {k: ca.SX.sym(k, n) for k, n in self.data_sizes.items()}

    def _p_nom(self) -> ca.SX:
        """The nominal robot parameters, as constants: the compiled loop belongs to
        one model (its hash is part of the structure), and constant parameters
        fold into smaller code."""
        return ca.SX(ca.DM(self.model.p_nominal))

    def _plant_params(
        self, p_nom: ca.SX, fdata: ca.SX, parity: ca.SX, latch: ca.SX, t: ca.SX
    ) -> ca.SX:
        """Plant parameters at time ``t`` in the current labelling."""
        model = self.model
        mirror = model.param_mirror
        if not self._faults and model.symmetric:
            # The labelling does not change the parameters: the plant is the
            # controller's nominal model (and they share their expressions).
            return p_nom
        P0 = [p_nom[i] for i in range(p_nom.numel())]
        for i, f in enumerate(self._faults):
            j = f.index(model)
            mj = int(mirror[j])
            start, scale, offset = fdata[3 * i], fdata[3 * i + 1], fdata[3 * i + 2]
            active = t >= start
            if j == mj:
                P0[j] = ca.if_else(active, scale * P0[j] + offset, P0[j])
            else:
                # The fault follows the physical link that had the role at its start.
                here = latch[i] < 0.5
                P0[j] = ca.if_else(ca.logic_and(active, here), scale * P0[j] + offset, P0[j])
                P0[mj] = ca.if_else(
                    ca.logic_and(active, ca.logic_not(here)), scale * P0[mj] + offset, P0[mj]
                )
        P0v = ca.vertcat(*P0)
        return ca.if_else(parity < 0.5, P0v, P0v[[int(k) for k in mirror]])

    def _external(
        self, q: ca.SX, t: ca.SX, p_plant: ca.SX, dist: ca.SX, mode: int | None = None
    ) -> tuple[ca.SX, ca.SX]:
        """Generalised disturbance force and the joint-torque disturbance (on the inputs).

        In a hybrid gait's ``mode`` each disturbance's forces at points
        (:meth:`~gaitopt.sim.disturbances.PointForces.point_forces`) act through
        the points' Jacobians about the mode's anchor, in place of the point-foot
        ``Q`` of its ``generalized_force`` (whose ``tau_d`` is kept)."""
        model = self.model
        nq, nu = model.nq, model.nu
        Q = ca.SX.zeros(nq)
        tau_d = ca.SX.zeros(nu)
        k = 0
        for d, n in zip(self._disturbances, self._dist_sizes):
            Qd, td = d.generalized_force(model, q, t, p_plant, dist[k : k + n])
            if mode is not None:
                forces = _point_forces(model, d, t, dist[k : k + n])
                Qd = self.physics[mode].point_load(forces, q, p_plant)[0]
            Qd, td = ca.vec(ca.SX(Qd)), ca.vec(ca.SX(td))
            if Qd.numel() != nq or td.numel() != nu:
                raise ValueError(
                    f"disturbances: {type(d).__name__}.generalized_force returned sizes "
                    f"({Qd.numel()}, {td.numel()}), expected ({nq}, {nu})"
                )
            Q += Qd
            tau_d += td
            k += n
        if nu:
            Q += ca.DM(model.B) @ tau_d
        return Q, tau_d

    def _push_sum(self, t: ca.SX, dist: ca.SX) -> ca.SX | None:
        """The sum of the disturbances' forces at points (world frame, N), which the
        contacts do not carry (a hybrid gait's modes); None when they name none."""
        F: ca.SX | None = None
        k = 0
        for d, n in zip(self._disturbances, self._dist_sizes):
            for _, f in _point_forces(self.model, d, t, dist[k : k + n]):
                F = f if F is None else F + f
            k += n
        return F

    def _plant_data(self, syms: dict[str, ca.SX]) -> dict[str, ca.SX]:
        """The plant's numbers (the ``plant`` input, see :meth:`Plant.pack`) by name."""
        pl = self.plant
        if pl is None:
            return {}
        nu = self.model.nu
        d = syms["plant"]
        out: dict[str, ca.SX] = {}
        k = 0
        if pl.saturates:
            out["limit"], k = d[k : k + nu], k + nu
        if pl.noisy:
            out["noise_q"], out["noise_dq"], out["seed"] = d[k], d[k + 1], d[k + 2]
            k += 3
        if pl.quantized:
            out["resolution"], k = d[k], k + 1
        if pl.friction:
            out["viscous"], out["coulomb"] = d[k : k + nu], d[k + nu : k + 2 * nu]
            out["width"] = d[k + 2 * nu]
        return out

    def _saturate(self, u: ca.SX, pd: dict[str, ca.SX]) -> ca.SX:
        """The applied torques for the commanded ``u`` (the actuators' saturation)."""
        if "limit" not in pd:
            return u
        return ca.fmin(ca.fmax(u, -pd["limit"]), pd["limit"])

    def _friction(self, dq: ca.SX, pd: dict[str, ca.SX]) -> ca.SX | None:
        """Joint friction torques ``-viscous w - coulomb tanh(w / width)``, ``w = B^T dq``."""
        if "viscous" not in pd:
            return None
        w = ca.mtimes(ca.DM(self.model.B).T, dq)
        return -pd["viscous"] * w - pd["coulomb"] * ca.tanh(w / pd["width"])

    def _measure(
        self, x: ca.SX, X: ca.SX, pd: dict[str, ca.SX]
    ) -> tuple[ca.SX, ca.SX | None, ca.SX | None]:
        """What the controller samples now: ``(seen, buf_next, rng_next)``.

        Sensor -> quantise (q) -> noise -> delay: the measurement of the true
        state ``x``, and the state the controller sees (the measurement
        ``delay`` samples ago), the shifted buffer and the generator's next
        state (None when off).
        """
        pl = self.plant
        assert pl is not None
        nq, nx = self.model.nq, self.nx
        o = self.offsets
        q, dq = x[:nq], x[nq:]
        if pl.quantized:
            res = pd["resolution"]
            q = res * ca.floor(q / res + 0.5)
        rng_next = None
        if pl.noisy:
            # Park-Miller (exact in doubles: 16807 (2^31 - 1) < 2^53) and Box-Muller;
            # a zero state is a generator not yet seeded.
            r = X[o["rng"]][0]
            r = ca.if_else(r < 0.5, pd["seed"], r)
            uniforms = []
            for _ in range(2 * ((nx + 1) // 2)):
                r = ca.fmod(LCG_MULTIPLIER * r, LCG_MODULUS)
                uniforms.append(r / LCG_MODULUS)
            g = []
            for i in range(0, len(uniforms), 2):
                rad = ca.sqrt(-2 * ca.log(uniforms[i]))
                ang = 2 * np.pi * uniforms[i + 1]
                g += [rad * ca.cos(ang), rad * ca.sin(ang)]
            gv = ca.vertcat(*g[:nx])
            q = q + pd["noise_q"] * gv[:nq]
            dq = dq + pd["noise_dq"] * gv[nq:]
            rng_next = r
        m_now = ca.vertcat(q, dq)
        if pl.delay:
            buf = X[o["buf"]]
            return buf[:nx], ca.vertcat(buf[nx:], m_now), rng_next
        return m_now, None, rng_next

    def _domain(self, mode: int | None) -> Any:
        """The contact domain of a hybrid gait's mode (None: today's loop, no domain)."""
        return None if mode is None else self.physics[mode].domain

    def _ref_outputs(
        self, q: ca.SX, dq: ca.SX, stage: ca.SX, syms: dict[str, ca.SX], mode: int | None
    ) -> Any:
        """The reference's outputs at ``(q, dq)``: in a hybrid gait's mode those it
        defines for the mode's domain (:meth:`Reference.domain_outputs`), else today's."""
        assert self._reference is not None
        rdata = {k[4:]: v for k, v in syms.items() if k.startswith("ref_")}
        if mode is None:
            return self._reference.outputs(self.model, q, dq, stage, rdata)
        return self._reference.domain_outputs(self.model, self._domain(mode), q, dq, stage, rdata)

    def _law(
        self,
        x: ca.SX,
        z: ca.SX,
        t: ca.SX,
        stage: ca.SX,
        syms: dict[str, ca.SX],
        mode: int | None = None,
    ) -> tuple[ca.SX, ca.SX, dict[str, ca.SX]]:
        """Torques, controller-state rates and signals at one state (``mode``: the
        hybrid gait's mode whose domain the law is built for; None: no domain, today's
        point-foot law)."""
        model = self.model
        nu = model.nu
        if self._controller is None:
            return ca.SX.zeros(nu), ca.SX.zeros(0), {}
        q, dq = x[: model.nq], x[model.nq :]
        ref = None if self._reference is None else self._ref_outputs(q, dq, stage, syms, mode)
        params = {}
        k = 0
        for name, v in sorted(self._controller.parameters.items()):
            n = int(np.asarray(v).size)
            shape = np.asarray(v).shape
            sym = syms["ctrl"][k : k + n]
            params[name] = sym if len(shape) <= 1 else ca.reshape(sym, *shape)
            k += n
        ctx = ControlContext(
            model=model,
            x=x,
            z=z,
            t=t,
            # None only for a law that tracks nothing (``needs_reference = False``).
            ref=ref,  # type: ignore[arg-type]
            params=params,  # type: ignore[arg-type]
            p_model=self._p_nom(),
            domain=self._domain(mode),
        )
        law = self._controller.law(ctx)
        u = ca.vec(ca.SX(law.u))
        if u.numel() != nu:
            raise ValueError(f"controller: the law returned {u.numel()} torques, expected {nu}")
        dz = ca.SX.zeros(self.nz) if law.dz is None else ca.vec(ca.SX(law.dz))
        if dz.numel() != self.nz:
            raise ValueError(f"controller: dz has {dz.numel()} entries, expected {self.nz}")
        return u, dz, {k: ca.vec(ca.SX(v)) for k, v in law.signals.items()}

    def _uncertainty(
        self,
        q: ca.SX,
        dq: ca.SX,
        u: ca.SX,
        ddq: ca.SX,
        stage: ca.SX,
        syms: dict[str, ca.SX],
        mode: int | None = None,
    ) -> tuple[ca.SX, ca.SX]:
        """The true tracking error and uncertainty of the outputs at the true state.

        ``y_true``: the reference's output error at the true state (what the
        controller's ``y`` would be with perfect sensors). ``delta = J (ddq
        - ddq_nom)``: what the plant does (its parameters, the disturbances)
        minus what the controller's nominal model predicts for the same state
        and the same commanded torques, in the coordinates of the reference's
        outputs (``d2y/dt2 = A u + b + delta``, the paper's lumped
        uncertainty). Both empty without a controller or a reference. In a hybrid
        gait's ``mode`` the outputs are the reference's for the mode's domain and the
        nominal accelerations the domain's constrained ones (its ``dynamics_ext``
        with the nominal parameters): the ``delta`` of the law built for the domain.
        """
        if self._controller is None or self._reference is None:
            return ca.SX(0, 1), ca.SX(0, 1)
        ref = self._ref_outputs(q, dq, stage, syms, mode)
        zeros = ca.SX.zeros(self.model.nq)
        if mode is None:
            P = self.model.parametric
            ddq_nom = P["forward_dynamics_ext"](q, dq, u, zeros, self._p_nom())
        else:
            D = self.physics[mode].domain.parametric
            ddq_nom = D["dynamics_ext"](q=q, dq=dq, u=u, tau=zeros, p=self._p_nom())["ddq"]
        return ca.vec(ref.y), ca.mtimes(ref.J, ddq - ddq_nom)

    def _core(self, mode: int | None = None) -> ca.Function:
        """The RK4 step as one SX function, with the reference's per-stage data as inputs
        (``mode``: the index of a hybrid gait's mode whose constrained dynamics it
        integrates; None: the pinned model's, today's loop)."""
        model = self.model
        nq, _nu, _nx, nz = model.nq, model.nu, self.nx, self.nz
        P = model.parametric
        syms = self._symbols()
        X = ca.SX.sym("X", self.n_X)
        t = ca.SX.sym("t")
        h = ca.SX.sym("h")
        ns = 0 if self._reference is None else self._reference.n_stage
        st0, sth, st1 = (ca.SX.sym(n, ns) for n in ("stage0", "stage_half", "stage1"))
        o = self.offsets
        x, z, tau = X[o["x"]], X[o["z"]], X[o["tau"]]
        parity = X[o["parity"]]
        latch = X[o["latch"]]
        p_plant = self._plant_params(self._p_nom(), syms["faults"], parity, latch, t)
        pd = self._plant_data(syms)

        def accel(xx: ca.SX, u: ca.SX, tt: ca.SX) -> list[ca.SX]:
            """``[ddq, tau_d, force]`` (``force``: a mode's contact wrench, else empty)."""
            qq, dqq = xx[:nq], xx[nq:]
            Q, tau_d = self._external(qq, tt, p_plant, syms["dist"], mode)
            tau_f = self._friction(dqq, pd)
            if tau_f is not None:
                Q = Q + ca.mtimes(ca.DM(model.B), tau_f)
            if mode is not None:
                ddq, force = self.physics[mode].dynamics(qq, dqq, self._saturate(u, pd), Q, p_plant)
                return [ddq, tau_d, force]
            ddq = P["forward_dynamics_ext"](qq, dqq, self._saturate(u, pd), Q, p_plant)
            return [ddq, tau_d, ca.SX(0, 1)]

        # Each RK4 stage calls one generated function (the law and the dynamics at a
        # state) instead of repeating its code four times: a quarter of the code to
        # compile, the same operations in the same order.
        plant_next: list[ca.SX] = []
        sig_names: list[str] = []
        if self.sampled:
            Ts = float(self.sample_time)  # type: ignore[arg-type]
            sample = X[o["s_c"]] >= Ts - 0.5 * h
            x_seen = x
            if self.measures:
                seen, buf_next, rng_next = self._measure(x, X, pd)
                x_seen = ca.if_else(sample, seen, X[o["x_meas"]])
                plant_next.append(x_seen)
                if buf_next is not None:
                    plant_next.append(ca.if_else(sample, buf_next, X[o["buf"]]))
                if rng_next is not None:
                    plant_next.append(ca.if_else(sample, rng_next, X[o["rng"]]))
            u_new, dz0, signals = self._law(x_seen, z, t, st0, syms, mode)
            u_use = ca.if_else(sample, u_new, X[o["u_held"]])
            z_next = ca.if_else(sample, z + Ts * dz0, z)
            s_next = ca.if_else(sample, 0, X[o["s_c"]]) + h
            plant_accel = _outline(
                "closed_loop_accel", accel, [(self.nx, 1), (model.nu, 1), (1, 1)]
            )

            def f(
                xx: ca.SX, zz: ca.SX, tt: ca.SX, st: ca.SX, first: bool = False
            ) -> tuple[ca.SX, ...]:
                # The first stage's dynamics stay inline: at the sampled state they share
                # the law's terms (its M, C, G at the same q).
                ddq, tau_d, force = (accel if first else plant_accel)(xx, u_use, tt)
                return ca.vertcat(xx[nq:], ddq), ca.SX.zeros(nz), u_use, ddq, tau_d, signals, force

        else:

            def stage(xx: ca.SX, zz: ca.SX, tt: ca.SX, st: ca.SX) -> list[ca.SX]:
                u, dz, sig = self._law(xx, zz, tt, st, syms, mode)
                sig_names[:] = sorted(sig)
                ddq, tau_d, force = accel(xx, u, tt)
                return [
                    ca.vertcat(xx[nq:], ddq),
                    dz,
                    u,
                    ddq,
                    tau_d,
                    force,
                    *(sig[k] for k in sig_names),
                ]

            law_accel = _outline(
                "closed_loop_stage", stage, [(self.nx, 1), (nz, 1), (1, 1), (ns, 1)]
            )

            def f(
                xx: ca.SX, zz: ca.SX, tt: ca.SX, st: ca.SX, first: bool = False
            ) -> tuple[ca.SX, ...]:
                # Every stage calls: the law and the dynamics share their terms inside.
                k, dz, u, ddq, tau_d, force, *sig = law_accel(xx, zz, tt, st)
                return k, dz, u, ddq, tau_d, dict(zip(sig_names, sig)), force

        # u0: the commanded torques at the step's start (the applied ones saturated).
        k1x, k1z, u0, ddq0, tau_d0, sig0, force0 = f(x, z, t, st0, first=True)
        xa, za = x + h / 2 * k1x, z + h / 2 * k1z
        k2x, k2z, *_ = f(xa, za, t + h / 2, sth)
        xb, zb = x + h / 2 * k2x, z + h / 2 * k2z
        k3x, k3z, *_ = f(xb, zb, t + h / 2, sth)
        xc, zc = x + h * k3x, z + h * k3z
        k4x, k4z, *_ = f(xc, zc, t + h, st1)
        x_next = x + h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        if self.sampled:
            z_out = z_next
        else:
            z_out = z + h / 6 * (k1z + 2 * k2z + 2 * k3z + k4z)
        if self._faults:
            # Each fault's latch holds the parity (leg labelling) when it began.
            starts = ca.vertcat(*[syms["faults"][3 * i] for i in range(len(self._faults))])
            latch_next = ca.if_else(t < starts, ca.repmat(parity, len(self._faults), 1), latch)
        else:
            latch_next = latch
        parts = [x_next, z_out, tau + h, parity, latch_next]
        if self.sampled:
            parts += [u_use, s_next, *plant_next]
        X_next = ca.vertcat(*parts)
        # Diagnostics: at the start (dynamics) and the end (kinematics) of the step.
        q0, dq0 = x[:nq], x[nq:]
        cf = P["contact_force"](q=q0, dq=dq0, ddq=ddq0, p=p_plant)
        energy = P["energy"](q=q0, dq=dq0, p=p_plant)["total"]
        qn, dqn = x_next[:nq], x_next[nq:]
        sw = P["swing_foot"](q=qn, dq=dqn, p=p_plant)
        sw0 = P["swing_foot"](q=q0, dq=dq0, p=p_plant)
        pts = P["points"](q=qn, p=p_plant)
        slope = p_plant[model.param_names.index("slope")]
        n_ground = ca.vertcat(ca.sin(slope), ca.cos(slope))
        heights = (
            ca.vertcat(*[ca.dot(n_ground, pts[name]) for name in self._points])
            if self._points
            else ca.SX(0, 1)
        )
        upper = ca.vertcat(*[ca.fabs(qn[i]) for i in self._upper]) if self._upper else ca.SX(0, 1)
        # The tracking error at the true state. The uncertainty ``delta`` (a
        # nominal forward dynamics more per step) is not a diagnostic of the
        # step: the ``delta`` function computes it on the kept samples.
        y_true, delta0 = self._uncertainty(q0, dq0, u0, ddq0, st0, syms, mode)
        diag = [
            ("u", self._saturate(u0, pd)),
            ("tau_d", tau_d0),
            # A hybrid gait's mode records ``delta`` at every step (its domain's
            # nominal dynamics; no separate function per mode).
            *([] if mode is None else [("delta", delta0)]),
            ("y_true", y_true),
            ("normal_force", cf["normal"]),
            ("tangential_force", cf["tangential"]),
            ("energy", energy),
            ("swing_height_start", sw0["height"]),
            ("swing_height", sw["height"]),
            ("swing_height_rate", sw["height_rate"]),
            ("swing_distance", sw["distance"]),
            ("hip_height", ca.dot(n_ground, pts["hip"])),
            ("point_heights", heights),
            ("upper_angles", upper),
        ]
        if "limit" in pd:
            diag.append(("u_command", u0))
        tau_f0 = self._friction(dq0, pd)
        if tau_f0 is not None:
            diag.append(("tau_f", tau_f0))
        if self.sampled and self.measures:
            diag.append(("x_meas", x_seen))
        for name, v in sorted(sig0.items()):
            diag.append((f"signal_{name}", v))
        if mode is not None:
            # The contact forces at the step's end, under the torques there.
            force1 = f(x_next, z_out, t + h, st1)[6]
            diag = self._mode_diagnostics(
                mode, diag, x, x_next, force0, force1, t, h, syms, p_plant
            )
        self.diag_names = [(n, int(v.numel())) for n, v in diag]
        inputs = [X, t, h, *syms.values(), st0, sth, st1]
        names = ["X", "t", "h", *syms.keys(), "stage0", "stage_half", "stage1"]
        return ca.Function(
            "closed_loop_core",
            inputs,
            [X_next, ca.vertcat(*[v for _, v in diag])],
            names,
            ["X_next", "diag"],
            {"cse": True},
        )

    def _mode_diagnostics(
        self,
        mode: int,
        diag: list[tuple[str, ca.SX]],
        x: ca.SX,
        x_next: ca.SX,
        force0: ca.SX,
        force1: ca.SX,
        t: ca.SX,
        h: ca.SX,
        syms: dict[str, ca.SX],
        p_plant: ca.SX,
    ) -> list[tuple[str, ca.SX]]:
        """A mode's diagnostics: today's names with the mode's values (forces summed
        over its contacts, heights and energy from its anchor), then per watched
        contact its force ``(t, n)`` at the step's start and end (zeros off the
        ground), its height at the start and end, height rate and distance along
        the ground from the anchor at the end. ``force0`` and ``force1`` are the
        mode's contact wrenches (its ``dynamics``) at the step's start and end."""
        model = self.model
        nq = model.nq
        phys = self.physics[mode]
        assert self.cycle is not None

        slope = p_plant[model.param_names.index("slope")]
        t_g = ca.vertcat(ca.cos(slope), -ca.sin(slope))
        n_g = ca.vertcat(ca.sin(slope), ca.cos(slope))

        def forces(f: ca.SX, tt: ca.SX) -> ca.SX:
            F = self._push_sum(tt, syms["dist"])
            if F is None:
                return f
            # The wrench's anchor carries what the other contacts do not of the whole
            # robot's m (a_com - g); the pushes carry their part.
            return ca.vertcat(f[0] - ca.dot(t_g, F), f[1] - ca.dot(n_g, F), f[2:])

        f0 = forces(force0, t)
        f1 = forces(force1, t + h)
        where = {c: i for i, c in enumerate(phys.contacts)}

        def spread(f: ca.SX) -> ca.SX:
            out: list[ca.SX] = []
            for c in self.cycle.watched:  # type: ignore[union-attr]
                i = where.get(c)
                out += [ca.SX(0), ca.SX(0)] if i is None else [f[2 * i], f[2 * i + 1]]
            return ca.vertcat(*out)

        q0, dq0 = x[:nq], x[nq:]
        qn, dqn = x_next[:nq], x_next[nq:]
        nw = len(self.cycle.watched)
        sw_i = phys.track.index(model.robot.feet[1].name)
        h0 = phys.heights(q0, dq0, p_plant)[0]
        h1, r1, d1 = phys.heights(qn, dqn, p_plant)
        rel = phys.relative(qn, p_plant)
        nc = len(phys.contacts)
        values = {
            "normal_force": sum((f0[2 * i + 1] for i in range(nc)), ca.SX(0)),
            "tangential_force": sum((f0[2 * i] for i in range(nc)), ca.SX(0)),
            "energy": phys.energy(q0, dq0, p_plant)[2],
            "swing_height_start": h0[sw_i],
            "swing_height": h1[sw_i],
            "swing_height_rate": r1[sw_i],
            "swing_distance": d1[sw_i],
            "hip_height": ca.dot(n_g, rel["hip"]),
            "point_heights": (
                ca.vertcat(*[ca.dot(n_g, rel[name]) for name in self._points])
                if self._points
                else ca.SX(0, 1)
            ),
        }
        out = [(n, values.get(n, v)) for n, v in diag]
        out += [
            ("contact_force", spread(f0)),
            ("contact_force_end", spread(f1)),
            ("contact_height_start", h0[:nw]),
            ("contact_height", h1[:nw]),
            ("contact_height_rate", r1[:nw]),
            ("contact_distance", d1[:nw]),
        ]
        return out

    def _reset_inputs(self) -> tuple[dict[str, ca.SX], ca.SX, ca.SX, ca.SX]:
        """The inputs of a reset function, ``(syms, X, t, p_plant)``: the run's
        symbols, the loop's state and time, and the plant's parameters at them."""
        syms = self._symbols()
        X = ca.SX.sym("X", self.n_X)
        t = ca.SX.sym("t")
        o = self.offsets
        p_plant = self._plant_params(
            self._p_nom(), syms["faults"], X[o["parity"]], X[o["latch"]], t
        )
        return syms, X, t, p_plant

    def _relabelled_state(self, X: ca.SX, q_plus: ca.SX, dq_plus: ca.SX) -> ca.SX:
        """The loop's state after an impact that relabels the legs: the plant's state
        ``(q_plus, dq_plus)`` (already relabelled), the controller reset, the phase
        restarted, the parity flipped; with a sampled controller the held torques
        (mapped to the same physical motors when it learns of the impact late) and
        the measured states relabelled. ``X`` is the state before the impact."""
        model = self.model
        nq = model.nq
        o = self.offsets
        z, parity = X[o["z"]], X[o["parity"]]
        z_plus = (
            z
            if self._controller is None or self.nz == 0
            else ca.vec(ca.SX(self._controller.reset(z, model)))
        )
        # The blocks by name, stacked in the layout's order (``offsets``).
        parts = {
            "x": ca.vertcat(q_plus, dq_plus),
            "z": z_plus,
            "tau": ca.SX(0),
            "parity": 1 - parity,
            "latch": X[o["latch"]],
        }
        if self.sampled:
            late = 0 if self.plant is None else self.plant.late_impact
            if late:
                # The controller learns of the impact ``late`` samples late: until
                # then it holds its torques on the same physical motors.
                Pu = ca.DM(input_relabelling(model))
                Ts = float(self.sample_time)  # type: ignore[arg-type]
                parts["u_held"] = ca.mtimes(Pu, X[o["u_held"]])
                parts["s_c"] = ca.SX((1 - late) * Ts)
            else:
                # The impact is an event the controller sees: it samples at once.
                parts["u_held"], parts["s_c"] = X[o["u_held"]], ca.SX(1e9)
            R = ca.DM(model.R)

            def relabel(block: ca.SX) -> ca.SX:
                """Measured states relabelled: the software knows the legs swapped."""
                n = block.numel() // self.nx
                out = []
                for i in range(n):
                    b = block[i * self.nx : (i + 1) * self.nx]
                    out += [ca.mtimes(R, b[:nq]), ca.mtimes(R, b[nq:])]
                return ca.vertcat(*out)

            for name in ("x_meas", "buf"):
                if name in o:
                    parts[name] = relabel(X[o[name]])
            if "rng" in o:
                parts["rng"] = X[o["rng"]]
        return ca.vertcat(*(parts[name] for name in o))

    @property
    def resets_take_p(self) -> bool:
        """Whether the resets of :meth:`resets` take the plant's parameters ``p`` (faults,
        or a model whose parameters the labelling mirrors); else they are the nominal
        ones, constants of the resets' code."""
        return bool(self._faults) or not self.model.symmetric

    def resets(self) -> list[ca.Function]:
        """Per switch of :meth:`switches`, the robot's reset ``(q, dq[, p]) -> (dq_plus,
        impulse, kinetic_minus, kinetic_plus, shift, v_released)`` (``p`` with
        :attr:`resets_take_p`; ``shift``: the world displacement of the anchor, m;
        ``v_released``: the normal velocity after the reset of each contact of the
        switch's mode not in its target, m/s). They depend on the model and the cycle
        alone: one set (and one compiled library) serves the loops of every controller
        and plant on them (:data:`RESET_CACHE`)."""
        return self._reset_entry().functions

    def _reset_entry(self) -> _Resets:
        """This loop's entry of :data:`RESET_CACHE` (built on first use)."""
        assert self.cycle is not None
        key = (self.model.hash, self.cycle.key(), self.resets_take_p)
        return RESET_CACHE.get_or_build(key, lambda: _Resets(key, self._build_resets()))

    def _build_resets(self) -> list[ca.Function]:
        model = self.model
        nq = model.nq
        q, dq = ca.SX.sym("q", nq), ca.SX.sym("dq", nq)
        p = ca.SX.sym("p", model.p_nominal.size) if self.resets_take_p else self._p_nom()
        # The reset acts on the contacts as named before the relabelling.
        mirror = self.cycle.mirror  # type: ignore[union-attr]
        out = []
        for k, (i, j, kind, relabel) in enumerate(self.switches()):
            src, dst = self.physics[i], self.physics[j]
            target = tuple(mirror[c] for c in dst.contacts) if relabel else dst.contacts
            dq_plus, impulse, shift, v_rel = src.reset(target, kind, q, dq, p)
            kin_minus = src.energy(q, dq, p)[0]
            kin_plus = model.domain(target).parametric["energy"](q=q, dq=dq_plus, p=p)["kinetic"]
            ins, names = (
                ([q, dq, p], ["q", "dq", "p"]) if self.resets_take_p else ([q, dq], ["q", "dq"])
            )
            out.append(
                ca.Function(
                    f"closed_loop_reset_{k}",
                    ins,
                    [dq_plus, impulse, kin_minus, kin_plus, shift, v_rel],
                    names,
                    ["dq_plus", "impulse", "kinetic_minus", "kinetic_plus", "shift", "v_released"],
                )
            )
        return out

    def compiled_resets(self) -> list[ca.Function]:
        """:meth:`resets` compiled (once per set, in a library of their own)."""
        entry = self._reset_entry()
        with entry.lock:
            if entry.compiled is None:
                digest = hashlib.sha256(repr(entry.key).encode()).hexdigest()[:16]
                entry.compiled = codegen.compile_functions(
                    entry.functions, name=f"closed_loop_resets_{digest}"
                )
            return entry.compiled

    def _switch_state_fn(self, relabel: bool) -> ca.Function:
        """The loop's state after a reset, ``(X, dq_plus) -> X_plus``: the velocities
        replaced; with ``relabel`` the legs swap names, the controller is reset and the
        phase restarts, as at today's impact."""
        nq = self.model.nq
        X = ca.SX.sym("X", self.n_X)
        dq_plus = ca.SX.sym("dq_plus", nq)
        ox = self.offsets["x"]
        q = X[ox][:nq]
        if relabel:
            R = ca.DM(self.model.R)
            X_plus = self._relabelled_state(X, R @ q, R @ dq_plus)
        else:
            X_plus = ca.vertcat(X[: ox.start], q, dq_plus, X[ox.stop :])
        name = "closed_loop_switch_relabel" if relabel else "closed_loop_switch_keep"
        return ca.Function(name, [X, dq_plus], [X_plus], ["X", "dq_plus"], ["X_plus"])

    def _switch_fn(self, k: int, relabel: bool, state: ca.Function) -> ca.Function:
        """The reset of switch ``k`` on the loop's state, ``(X, t, faults) -> (X_plus,
        impulse, kinetic_minus, kinetic_plus, shift, v_released)``: :meth:`resets`
        then ``state`` (:meth:`_switch_state_fn`); what the run does, in two calls."""
        nq = self.model.nq
        X = ca.MX.sym("X", self.n_X)
        t = ca.MX.sym("t")
        faults = ca.MX.sym("faults", self.data_sizes["faults"])
        x = X[self.offsets["x"]]
        args = [x[:nq], x[nq:]]
        if self.resets_take_p:
            args.append(self.plant_params()(X, t, faults))
        dq_plus, *rest = self.resets()[k](*args)
        return ca.Function(
            f"closed_loop_switch_{k}",
            [X, t, faults],
            [state(X, dq_plus), *rest],
            ["X", "t", "faults"],
            ["X_plus", "impulse", "kinetic_minus", "kinetic_plus", "shift", "v_released"],
        )

    def switches(self) -> list[tuple[int, int, str, bool]]:
        """The resets of the hybrid gait's switches, ``(from, to, kind, relabel)``, in
        the order of the ``switch_<k>`` functions: the planned ones, then every
        roll of the stance foot between its modes (a liftoff: release; a
        touchdown: impact)."""
        cycle = self.cycle
        if cycle is None:
            return []
        out: list[tuple[int, int, str, bool]] = []
        for i in range(len(cycle.modes)):
            for kind in ("touchdown", "liftoff"):
                for c in cycle.watched:
                    s = cycle.resolve(i, kind, c)
                    if s is None:
                        continue
                    for x in (s, cycle.alone(i, s)):
                        if x is None:
                            continue
                        key = (i, x.target, x.reset, x.relabel)
                        if key not in out:
                            out.append(key)
        return out

    def _impact_fn(self) -> ca.Function:
        model = self.model
        nq = model.nq
        P = model.parametric
        syms, X, t, p_plant = self._reset_inputs()
        x = X[self.offsets["x"]]
        q, dq = x[:nq], x[nq:]
        imp = P["impact"](q=q, dq=dq, p=p_plant)
        en_minus = P["energy"](q=q, dq=dq, p=p_plant)["kinetic"]
        # After the impact the legs have swapped: the parameters are mirrored.
        p_after = p_plant[[int(k) for k in model.param_mirror]]
        en_plus = P["energy"](q=imp["q_plus"], dq=imp["dq_plus"], p=p_after)["kinetic"]
        sw = P["swing_foot"](q=q, dq=dq, p=p_plant)
        X_plus = self._relabelled_state(X, imp["q_plus"], imp["dq_plus"])
        ins = [X, t, syms["faults"]]
        return ca.Function(
            "closed_loop_impact",
            ins,
            [X_plus, imp["impulse"], en_minus, en_plus, sw["distance"], imp["v_liftoff"]],
            ["X", "t", "faults"],
            ["X_plus", "impulse", "kinetic_minus", "kinetic_plus", "step_length", "v_liftoff"],
        )

    def _lookup_inputs(
        self, data_mx: dict[str, ca.MX], tau: ca.MX, h: ca.MX, mode: int | None = None
    ) -> list[ca.MX]:
        """The reference's stage data at ``tau``, ``tau + h / 2`` and ``tau + h``; in a
        hybrid gait's mode ``mode``, each stage in the interval of the step's middle
        (the fixed-step integrator ends its steps on the reference's knots; a
        zero-length step's, the interval before ``tau``), and in a planned mode the
        reference's for that domain."""
        if self._reference is None or self._reference.n_stage == 0:
            return [ca.MX(0, 1)] * 3
        rd = {k[4:]: v for k, v in data_mx.items() if k.startswith("ref_")}
        rd = {
            k: (
                ca.reshape(v, *self._reference.data[k].shape)
                if self._reference.data[k].ndim == 2
                else v
            )
            for k, v in rd.items()
        }
        ref = self._reference
        if mode is None or self.cycle is None:
            return [ref.lookup(rd, tau + c * h) for c in (0.0, 0.5, 1.0)]
        name = self.cycle.modes[mode].name if self.cycle.modes[mode].planned else None
        return [ref.lookup(rd, tau + c * h, name, (tau, h)) for c in (0.0, 0.5, 1.0)]

    def functions(self) -> dict[str, ca.Function]:
        """The MX functions ``step``, ``impact``, ``delta`` and ``rhs`` (built once)."""
        with self._lock:
            if self._functions is None:
                self._functions = self._build_functions()
            return self._functions

    def _build_functions(self) -> dict[str, ca.Function]:
        if self.cycle is not None:
            return self._build_mode_functions()
        core = self._core()
        impact = self._impact_fn()
        X = ca.MX.sym("X", self.n_X)
        t = ca.MX.sym("t")
        h = ca.MX.sym("h")
        dmx = {k: ca.MX.sym(k, n) for k, n in self.data_sizes.items()}
        tau = X[self.offsets["tau"].start]
        stages = self._lookup_inputs(dmx, tau, h)
        X_next, diag = core(X, t, h, *dmx.values(), *stages)
        step = ca.Function(
            "closed_loop_step",
            [X, t, h, *dmx.values()],
            [X_next, diag],
            ["X", "t", "h", *dmx.keys()],
            ["X_next", "diag"],
        )
        out = {"step": step, "impact": impact, "delta": self._delta_block(dmx)}
        if not self.sampled:
            out["rhs"] = self._rhs(dmx)
        return out

    def _build_mode_functions(self) -> dict[str, ca.Function]:
        """A hybrid gait's functions: ``step_m<i>`` per mode, ``switch_keep`` and
        ``switch_relabel`` (the loop's state after a reset, :meth:`_switch_state_fn`) and
        ``switch_<k>`` per reset (see :meth:`switches`: the reset of :meth:`resets`, then
        the state; a run calls the two, and compiles the resets in a library of their
        own, shared by the loops on the model and cycle); no ``delta`` function (each
        mode's step records the diagnostic ``delta``) and no ``rhs``. Each mode's law is
        built for the mode's contact domain (``ControlContext.domain``, the reference's
        :meth:`~gaitopt.sim.reference.Reference.domain_outputs`)."""
        assert self.cycle is not None
        dmx = {k: ca.MX.sym(k, n) for k, n in self.data_sizes.items()}
        out: dict[str, ca.Function] = {}
        names: list[tuple[str, int]] | None = None
        for i in range(len(self.cycle.modes)):
            core = self._core(i)
            if names is not None and self.diag_names != names:  # pragma: no cover
                raise AssertionError("the modes' diagnostics differ in their layout")
            names = self.diag_names
            X = ca.MX.sym("X", self.n_X)
            t = ca.MX.sym("t")
            h = ca.MX.sym("h")
            stages = self._lookup_inputs(dmx, X[self.offsets["tau"].start], h, i)
            X_next, diag = core(X, t, h, *dmx.values(), *stages)
            out[f"step_m{i}"] = ca.Function(
                f"closed_loop_step_m{i}",
                [X, t, h, *dmx.values()],
                [X_next, diag],
                ["X", "t", "h", *dmx.keys()],
                ["X_next", "diag"],
            )
        out["switch_keep"] = self._switch_state_fn(False)
        out["switch_relabel"] = self._switch_state_fn(True)
        for k, (_i, _j, _kind, relabel) in enumerate(self.switches()):
            state = out["switch_relabel" if relabel else "switch_keep"]
            out[f"switch_{k}"] = self._switch_fn(k, relabel, state)
        return out

    def _delta_block(self, dmx: dict[str, ca.MX]) -> ca.Function:
        """``delta`` of :data:`DELTA_BLOCK` samples at once (see :meth:`_uncertainty`).

        Inputs: the samples' states' rows ``delta_rows`` (``x``, ``tau``,
        ``parity``, ``latch``: ``(n_r, B)``), start times ``t``
        (``(1, B)``) and commanded torques ``u`` (``(nu, B)``: the signal
        ``u_command`` with a torque limit, else ``u``), and the run's numbers;
        output ``(n_delta, B)``. The sample's stage data are the reference's
        at its phase, as for the step's start.
        """
        model = self.model
        nq, nu = model.nq, model.nu
        P = model.parametric
        syms = self._symbols()
        nx, n_r = self.nx, len(self.delta_rows)
        X = ca.SX.sym("X", n_r)
        t = ca.SX.sym("t")
        u = ca.SX.sym("u", nu)
        ns = 0 if self._reference is None else self._reference.n_stage
        st0 = ca.SX.sym("stage0", ns)
        x = X[:nx]
        q0, dq0 = x[:nq], x[nq:]
        p_plant = self._plant_params(self._p_nom(), syms["faults"], X[nx + 1], X[nx + 2 :], t)
        pd = self._plant_data(syms)
        # The plant's acceleration at the sample, as at the step's start.
        Q, _ = self._external(q0, t, p_plant, syms["dist"])
        tau_f = self._friction(dq0, pd)
        if tau_f is not None:
            Q = Q + ca.mtimes(ca.DM(model.B), tau_f)
        ddq0 = P["forward_dynamics_ext"](q0, dq0, self._saturate(u, pd), Q, p_plant)
        _, delta = self._uncertainty(q0, dq0, u, ddq0, st0, syms)
        core = ca.Function(
            "closed_loop_delta_core", [X, t, u, *syms.values(), st0], [delta], {"cse": True}
        )
        Xm = ca.MX.sym("X", n_r)
        tm = ca.MX.sym("t")
        um = ca.MX.sym("u", nu)
        stage0 = self._lookup_inputs(dmx, Xm[nx], ca.MX(0))[0]
        one = ca.Function(
            "closed_loop_delta_one",
            [Xm, tm, um, *dmx.values()],
            [core(Xm, tm, um, *dmx.values(), stage0)],
        )
        B = DELTA_BLOCK
        blk = one.map(B)
        ins = [
            ca.MX.sym("X", n_r, B),
            ca.MX.sym("t", 1, B),
            ca.MX.sym("u", nu, B),
            *[ca.MX.sym(k, v.shape) for k, v in dmx.items()],
        ]
        return ca.Function(
            "closed_loop_delta",
            ins,
            [blk(*ins)],
            ["X", "t", "u", *dmx.keys()],
            ["delta"],
        )

    def _rhs(self, dmx: dict[str, ca.MX]) -> ca.Function:
        """``dX/dt`` of the continuous part (x, z, tau) for the adaptive integrator."""
        model = self.model
        nq = model.nq
        P = model.parametric
        syms = self._symbols()
        Xc = ca.SX.sym("Xc", self.n_cont)
        t = ca.SX.sym("t")
        pp = ca.SX.sym("p_plant", model.p_nominal.size)
        ns = 0 if self._reference is None else self._reference.n_stage
        st = ca.SX.sym("stage", ns)
        x, z = Xc[: self.nx], Xc[self.nx : self.nx + self.nz]
        pd = self._plant_data(syms)
        u, dz, _ = self._law(x, z, t, st, syms)
        Q, _ = self._external(x[:nq], t, pp, syms["dist"])
        tau_f = self._friction(x[nq:], pd)
        if tau_f is not None:
            Q = Q + ca.mtimes(ca.DM(model.B), tau_f)
        ddq = P["forward_dynamics_ext"](x[:nq], x[nq:], self._saturate(u, pd), Q, pp)
        core = ca.Function(
            "rhs_core", [Xc, t, pp, *syms.values(), st], [ca.vertcat(x[nq:], ddq, dz, 1)]
        )
        Xm = ca.MX.sym("Xc", self.n_cont)
        tm = ca.MX.sym("t")
        ppm = ca.MX.sym("p_plant", model.p_nominal.size)
        stage = self._lookup_inputs(dmx, Xm[-1], ca.MX(0))[0]
        out = core(Xm, tm, ppm, *dmx.values(), stage)
        return ca.Function(
            "closed_loop_rhs",
            [Xm, tm, ppm, *dmx.values()],
            [out],
            ["Xc", "t", "p_plant", *dmx.keys()],
            ["dXc"],
        )

    def plant_params(self) -> ca.Function:
        """``(X, t, faults) -> p_plant`` (for the adaptive integrator)."""
        with self._lock:
            if self._plant is None:
                syms = self._symbols()
                X = ca.SX.sym("X", self.n_X)
                t = ca.SX.sym("t")
                o = self.offsets
                p = self._plant_params(
                    self._p_nom(), syms["faults"], X[o["parity"]], X[o["latch"]], t
                )
                self._plant = ca.Function("closed_loop_plant_params", [X, t, syms["faults"]], [p])
            return self._plant

    def compiled(self, chunk: int) -> dict[str, ca.Function]:
        """Compiled ``step``, ``chunk`` (``chunk`` steps), ``impact``, ``delta``, ``plant`` and
        (continuous controllers) ``rhs``; the CasADi VM where no compiler is found."""
        chunk = int(chunk)
        fns = self.functions()
        plant = self.plant_params()
        with self._lock:
            cached = self._compiled.get(chunk)
            if cached is not None:
                return cached
            if self.cycle is not None:
                return self._compile_modes(fns, plant, chunk)
            acc = fns["step"].mapaccum("closed_loop_chunk_acc", chunk)
            # Wrap so that the constant inputs have their own sizes (broadcast
            # inside), for zero-copy calls with FastFunction.
            step = fns["step"]
            ins = [
                ca.MX.sym(step.name_in(i), step.sparsity_in(i).shape) for i in range(step.n_in())
            ]
            ins[1] = ca.MX.sym("t", 1, chunk)
            acc = ca.Function("closed_loop_chunk", ins, acc(*ins), step.name_in(), step.name_out())
            names = [*fns, "chunk", "plant"]
            todo = [*fns.values(), acc, plant]
            compiled = codegen.compile_functions(todo, name=f"closed_loop_{self.key}_{chunk}")
            self._compiled[chunk] = dict(zip(names, compiled))
            return self._compiled[chunk]

    def _compile_modes(
        self, fns: dict[str, ca.Function], plant: ca.Function, chunk: int
    ) -> dict[str, ca.Function]:
        """:meth:`compiled` of a hybrid gait: ``chunk_m<i>`` per mode too."""
        # ``switch_<k>`` is a reset (compiled on its own, shared) and a state function.
        todo = {n: f for n, f in fns.items() if not re.fullmatch(r"switch_\d+", n)}
        for name, step in fns.items():
            if not name.startswith("step_m"):
                continue
            i = name[len("step_m") :]
            acc = step.mapaccum(f"closed_loop_chunk_acc_m{i}", chunk)
            ins = [
                ca.MX.sym(step.name_in(k), step.sparsity_in(k).shape) for k in range(step.n_in())
            ]
            ins[1] = ca.MX.sym("t", 1, chunk)
            todo[f"chunk_m{i}"] = ca.Function(
                f"closed_loop_chunk_m{i}", ins, acc(*ins), step.name_in(), step.name_out()
            )
        todo["plant"] = plant
        compiled = codegen.compile_functions(
            list(todo.values()), name=f"closed_loop_{self.key}_{chunk}"
        )
        resets = {f"reset_{k}": f for k, f in enumerate(self.compiled_resets())}
        self._compiled[chunk] = {**dict(zip(todo, compiled)), **resets}
        return self._compiled[chunk]

    def mapped_chunk(self, chunk: int, n: int, threads: int = 1) -> ca.Function:
        """The compiled ``chunk`` function mapped over ``n`` runs (``threads``
        > 1: CasADi's thread map), kept: building a map of a large loop takes
        tens of milliseconds."""
        fn = self.compiled(chunk)["chunk"]
        key = (int(chunk), int(n), int(threads))
        with self._lock:
            f = self._maps.get(key)
            if f is None:
                f = fn.map(n, "thread", threads) if threads > 1 and n > 1 else fn.map(n)
                self._maps[key] = f
            return f

    @property
    def is_compiled(self) -> bool:
        """Whether the loop runs as generated C (False: not yet built, or the VM)."""
        with self._lock:
            return any(
                c["step" if "step" in c else "step_m0"].class_name() == "External"
                for c in self._compiled.values()
            )

    def diag_slices(self) -> dict[str, slice]:
        """Where each diagnostic lives in the ``diag`` output."""
        if not self.diag_names:
            self.functions()
        out = {}
        k = 0
        for name, n in self.diag_names:
            out[name] = slice(k, k + n)
            k += n
        return out

    @property
    def fall_points(self) -> list[str]:
        return list(self._points)


class ClosedLoop:
    """One run's closed loop: a cached :class:`LoopStructure` and the run's numbers.

    Construction checks the parts and looks the structure up in
    :data:`LOOP_CACHE` (building it when missing); nothing shared is changed,
    so two runs with different gains may use the same structure at once.

    Parameters
    ----------
    model : BipedModel
        The controller's (nominal) model; the plant has the same structure and
        its parameters are an input.
    controller : Controller or None
        ``None`` for a passive robot (zero torque).
    reference : Reference or None
        Needed by controllers that track a reference.
    disturbances : sequence of Disturbance
        Objects following the :class:`~gaitopt.sim.disturbances.Disturbance`
        protocol (:class:`JointTorque`, :class:`PushForce`, ...).
    faults : sequence of ParameterFault
    plant : Plant, optional
        Non-ideal actuators, sensors, friction and timing
        (:class:`~gaitopt.sim.plant.Plant`); None or ``Plant()`` for the
        ideal plant.
    bind : bool
        Bind the controller to the model and the reference
        (:meth:`~gaitopt.controllers.base.Controller.bind`; default). False:
        ``controller`` is the result of such a call already (the batched
        runner binds a controller shared by many runs once).
    cycle : Cycle, optional
        The modes of a hybrid gait (:func:`gaitopt.sim.domains.cycle_for`);
        None or the point-foot gait's: today's loop.
    """

    def __init__(
        self,
        model: BipedModel,
        controller: Controller | None = None,
        reference: Reference | None = None,
        disturbances: tuple[Disturbance, ...] | list = (),
        faults: tuple[ParameterFault, ...] | list = (),
        plant: Plant | None = None,
        *,
        bind: bool = True,
        cycle: Cycle | None = None,
    ) -> None:
        if not isinstance(model, BipedModel):
            raise WrongType(f"model: expected a BipedModel, got {type(model).__name__}")
        if controller is not None and not isinstance(controller, Controller):
            raise WrongType(f"controller: expected a Controller, got {type(controller).__name__}")
        if reference is not None and not isinstance(reference, Reference):
            raise WrongType(f"reference: expected a Reference, got {type(reference).__name__}")
        if controller is not None and bind:
            # Numbers fitted to the reference (e.g. the network's centres), before packing.
            controller = controller.bind(model, reference)
        self.model = model
        self.controller = controller
        self.reference = reference
        self.disturbances = tuple(disturbances)
        self.faults = tuple(faults)
        for d in self.disturbances:
            if not isinstance(d, Disturbance):
                raise WrongType(f"disturbances: unknown disturbance {d!r}")
            d.check(model)
            why = "" if cycle is None or cycle.point_foot else unsupported_on_domains(d)
            if why:
                raise ValueError(f"disturbances: {why}")
        for f in self.faults:
            if not isinstance(f, ParameterFault):
                raise WrongType(f"faults: expected ParameterFault, got {show(f)}")
            f.check(model)
        if controller is not None and reference is None and _needs_reference(controller):
            raise ValueError("reference: this controller tracks a reference; give one")
        if plant is not None:
            if not isinstance(plant, Plant):
                raise WrongType(f"plant: expected a Plant, got {type(plant).__name__}")
            plant.check(model, controller)
        #: The plant as given; an ideal one is the same loop as none.
        self.plant = plant
        active = None if plant is None or plant.is_ideal else plant
        self._data = _pack(model, controller, reference, self.disturbances, self.faults, active)
        sizes = {k: int(v.size) for k, v in self._data.items()}
        key = structure_key(
            model,
            controller,
            reference,
            self.disturbances,
            self.faults,
            n_ctrl=sizes["ctrl"],
            plant=active,
            cycle=cycle,
        )
        self.loop = LOOP_CACHE.get_or_build(
            key,
            lambda: LoopStructure(
                model,
                controller,
                reference,
                self.disturbances,
                self.faults,
                key,
                sizes,
                active,
                cycle,
            ),
        )
        if self.loop.data_sizes != sizes:
            raise ValueError(
                f"closed loop {key}: the numeric inputs have sizes {sizes}, its structure "
                f"expects {self.loop.data_sizes} (a structure() that misses a size)"
            )

    # ------------------------------------------------------------ numbers
    def data(self) -> dict[str, np.ndarray]:
        """The numeric inputs of the compiled functions (in input order)."""
        return dict(self._data)

    def initial_state(self, x0: np.ndarray, z0: np.ndarray | None = None) -> np.ndarray:
        """The closed-loop state for a robot state ``x0`` at the start of a step."""
        X = np.zeros(self.n_X)
        X[self.offsets["x"]] = np.asarray(x0, float).ravel()
        if self.nz:
            X[self.offsets["z"]] = (
                self.controller.initial_state(self.model)  # type: ignore[union-attr]
                if z0 is None
                else np.asarray(z0, float)
            )
        if self.sampled:
            X[self.offsets["s_c"]] = 1e9  # sample at the first step
            # Until the first samples reach the controller it sees the initial state.
            if "x_meas" in self.offsets:
                X[self.offsets["x_meas"]] = X[self.offsets["x"]]
            if "buf" in self.offsets:
                buf = self.offsets["buf"]
                X[buf] = np.tile(X[self.offsets["x"]], (buf.stop - buf.start) // self.nx)
            # "rng" stays 0: the generator seeds itself from the plant's data.
        return X

    def breakpoints(self, t_final: float) -> list[float]:
        """Sorted times in ``(0, t_final)`` where a disturbance or fault switches."""
        times = {b for d in self.disturbances for b in d.breakpoints()}
        times |= {b for f in self.faults for b in f.breakpoints()}
        return sorted(b for b in times if 0 < b < t_final)

    # --------------------------------------------------------- structure
    def structure(self) -> str:
        """What the generated code depends on (not the numbers): the cache key."""
        return self.loop.key

    @property
    def nx(self) -> int:
        return self.loop.nx

    @property
    def nz(self) -> int:
        return self.loop.nz

    @property
    def n_X(self) -> int:
        return self.loop.n_X

    @property
    def n_cont(self) -> int:
        return self.loop.n_cont

    @property
    def offsets(self) -> dict[str, slice]:
        return self.loop.offsets

    @property
    def sample_time(self) -> float | None:
        return self.loop.sample_time

    @property
    def sampled(self) -> bool:
        return self.loop.sampled

    @property
    def diag_names(self) -> list[tuple[str, int]]:
        if not self.loop.diag_names:
            self.loop.functions()
        return self.loop.diag_names

    @property
    def fall_points(self) -> list[str]:
        return self.loop.fall_points

    @property
    def cycle(self) -> Cycle | None:
        """The modes of the hybrid gait (None: today's point-foot loop)."""
        return self.loop.cycle

    @property
    def is_compiled(self) -> bool:
        """Whether the loop runs as generated C (False: not yet built, or the VM)."""
        return self.loop.is_compiled

    def functions(self) -> dict[str, ca.Function]:
        """The MX functions ``step``, ``impact``, ``delta`` and ``rhs`` (see
        :class:`LoopStructure`)."""
        return self.loop.functions()

    def compiled(self, chunk: int) -> dict[str, ca.Function]:
        """The compiled functions (see :meth:`LoopStructure.compiled`)."""
        return self.loop.compiled(chunk)

    def plant_params(self) -> ca.Function:
        """``(X, t, faults) -> p_plant``."""
        return self.loop.plant_params()

    def diag_slices(self) -> dict[str, slice]:
        """Where each diagnostic lives in the ``diag`` output."""
        return self.loop.diag_slices()


def closed_loop(
    model: BipedModel,
    controller: Controller | None = None,
    reference: Reference | Gait | None = None,
    disturbances: tuple[Disturbance, ...] | list = (),
    faults: tuple[ParameterFault, ...] | list = (),
    plant: Plant | None = None,
    cycle: Cycle | None = None,
) -> ClosedLoop:
    """The closed loop of one run, on a cached compiled structure.

    A :class:`~gaitopt.optim.gait.Gait` as ``reference`` becomes its default
    reference (:func:`~gaitopt.sim.reference.reference_from_gait`); ``plant``
    is a :class:`~gaitopt.sim.plant.Plant` (see :class:`ClosedLoop`).
    """
    if isinstance(reference, Gait):
        reference = reference_from_gait(model, reference)
    return ClosedLoop(model, controller, reference, disturbances, faults, plant, cycle=cycle)


def _fall_points(model: BipedModel) -> list[str]:
    """Points whose touching the ground is a fall: all but those at the feet."""
    rng = np.random.default_rng(0)
    q = rng.uniform(-0.5, 0.5, model.nq)
    pts = model.points(q=q)
    feet = [np.asarray(pts["stance_foot"]).ravel(), np.asarray(pts["swing_foot"]).ravel()]
    out = []
    for name in model.point_names:
        if name in ("stance_foot", "swing_foot", "com") or name in (
            f.name for f in model.robot.feet
        ):
            continue
        p = np.asarray(pts[name]).ravel()
        if any(np.linalg.norm(p - f) < 1e-9 for f in feet):
            continue
        out.append(name)
    return out


def _point_forces(
    model: BipedModel, d: Disturbance, t: ca.SX, data: ca.SX
) -> tuple[tuple[str, ca.SX], ...]:
    """``d``'s forces at points (:class:`~gaitopt.sim.disturbances.PointForces`), checked."""
    out = []
    for item in d.point_forces(model, t, data):  # type: ignore[attr-defined]
        name, f = item
        f = ca.vec(ca.SX(f))
        if name not in model.point_names or f.numel() != 2:
            raise ValueError(
                f"disturbances: {type(d).__name__}.point_forces must give (point, (Fx, Fy)) "
                f"pairs with a point of {list(model.point_names)}, got {name!r} and "
                f"{f.numel()} numbers"
            )
        out.append((name, f))
    return tuple(out)


def _needs_reference(controller: Controller) -> bool:
    return getattr(controller, "needs_reference", True)


def _outline(
    name: str, fn: Callable[..., list[ca.SX]], shapes: list[tuple[int, int]]
) -> Callable[..., list[ca.SX]]:
    """``fn`` as a generated function that its callers call rather than copy.

    ``fn`` is evaluated once on symbols of ``shapes``; the symbols of the
    caller's scope that its outputs depend on besides those (gains, tables,
    parameters) become one more input, passed on at each call. Inside an SX
    function the call stays a call (CasADi's ``never_inline``): its code is
    generated once however often it is called, and each call does the
    operations of ``fn`` in the same order.
    """
    args = [ca.SX.sym(f"_{name}_{i}", *shape) for i, shape in enumerate(shapes)]
    outs = [ca.SX(o) for o in fn(*args)]
    own = {s.name() for a in args for s in ca.symvar(a)}
    used = ca.symvar(ca.vertcat(*[ca.vec(o) for o in outs])) if outs else []
    free = [s for s in used if s.name() not in own]
    scope = ca.vertcat(*free) if free else ca.SX(0, 1)
    inner = ca.SX.sym(f"_{name}_scope", scope.numel())
    body = ca.Function(name, [*args, scope], outs)
    # Rebuild on a symbol of its own, so that the generated function's inputs
    # are its arguments and one scope vector.
    sub = ca.Function(name, [*args, inner], body(*args, inner), {"never_inline": True, "cse": True})

    def call(*values: ca.SX) -> list[ca.SX]:
        res = sub(*values, scope)
        return list(res) if isinstance(res, (list, tuple)) else [res]

    return call
