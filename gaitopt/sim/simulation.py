"""Hybrid closed-loop simulation of walking: ``simulate(...) -> SimResult``.

The flow: single-support dynamics under the controller's torques (zero when
passive) and the disturbances; an impact when the swing foot's height above
the sloped ground crosses zero downwards after the foot has passed the
stance foot (``swing_distance > guard_distance``), located to ``event_tol``
seconds; the impact map with the leg relabelling; the controller told (its
states reset by its :meth:`~gaitopt.controllers.base.Controller.reset`, the
reference's phase reset); repeat.

One loop runs every integrator (:mod:`gaitopt.sim.integrators`: fixed-step
RK4 in compiled chunks, the default, or adaptive DOP853 for reference
checks): the integrator advances to the next event, and the loop records the
samples, and at each impact the event, the pre-impact sample (with the
diagnostics of the pre-impact state itself) and the checks that may end
the run, the same way for both. The settings of a run are a
:class:`~gaitopt.sim.settings.SimSettings`.

A run ends with a ``status`` of :data:`~gaitopt.sim.settings.SimStatus`
(``"completed"``, ``"max_steps"``, ``"fell"`` or ``"diverged"``; their
meanings are listed in :mod:`gaitopt.sim.settings`) and a ``message``.
No NaN data is returned: a run that diverges keeps the samples before.
"""

from __future__ import annotations

import itertools
import json
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._util.h5io import (
    atomic_h5,
    describe,
    read_h5,
    require_format,
    scalar_attr,
    write_array,
    write_attrs,
    write_json,
)
from .._util.tables import format_table
from .._util.validate import WrongType, is_number, number, show
from .._version import __version__
from ..controllers.base import Controller
from ..model.biped import BipedModel
from ..optim.gait import Gait

if TYPE_CHECKING:
    from ..hybrid import HybridGait
from . import integrators
from .closed_loop import ClosedLoop, FallLimits, closed_loop
from .disturbances import Disturbance, ParameterFault
from .domains import Cycle, Switch, cycle_for
from .events import DomainEvents, DomainRecord, Events, ImpactRecord
from .metrics import tracking_error
from .plant import Plant
from .reference import Reference, reference_from_gait
from .settings import SIM_STATUSES, SimSettings, SimStatus

__all__ = ["SIM_FORMAT_VERSION", "STATUSES", "Events", "SimResult", "load_sim", "simulate"]

SIM_FORMAT_VERSION = 1
STATUSES = SIM_STATUSES
#: The order in which ``save`` writes the ``events`` datasets (schema version 1).
_H5_EVENTS = (
    "t",
    "x_minus",
    "x_plus",
    "z_plus",
    "impulse",
    "step_length",
    "duration",
    "energy_lost",
    "speed",
)


@dataclass(frozen=True, eq=False)
class SimResult:
    """The outcome of a closed-loop walking simulation.

    Attributes
    ----------
    status : SimStatus
        ``"completed"``, ``"max_steps"``, ``"fell"`` or ``"diverged"`` (see
        :mod:`gaitopt.sim.simulation`).
    message : str
        Why the run ended, in words.
    t : (n,) array
        Sample times, s (every integration step, and just before each impact).
    x : (2 nq, n) array
        Robot states (model labelling: the stance leg is always ``feet[0]``'s).
    u : (nu, n) array
        Applied joint torques, N m.
    z : (nz, n) array
        Controller states.
    energy : (n,) array
        Total mechanical energy of the plant, J (potential from the current
        stance foot).
    signals : dict
        Per-sample diagnostics: ``normal_force``, ``tangential_force`` (N),
        ``tau_d`` (joint-torque disturbance, N m), ``y_true`` (the
        tracking error of the actuated outputs at the true state, rad: the
        controller's ``signal_y`` is computed from what its sensors
        measure), ``delta`` (the true
        uncertainty of the outputs' acceleration, rad/s^2: what the plant
        does minus what the controller's nominal model predicts for the same
        state and torques, ``J (ddq - ddq_nom)``; with a controller and a
        reference), ``swing_height`` (m),
        ``hip_height`` (m), and the controller's named signals
        (``signal_y``: tracking error of the actuated outputs, rad; ...).
    events : Events
        One entry per impact: ``t``, ``x_minus``, ``x_plus`` (``(2 nq, k)``),
        ``z_plus`` (controller states after the impact),
        ``impulse`` (``(2, k)``, N s), ``step_length`` (m), ``duration`` (s),
        ``speed`` (m/s), ``energy_lost`` (J, kinetic energy lost at impact);
        also readable as a mapping (``events["t"]``).
    info : dict
        The run's settings, the model hash and the robot, timing (``wall``,
        ``build``, ``run``), the number of right-hand-side evaluations, the
        closed loop's structure key (``loop``: one compiled loop per key) and
        how many times the reference changed its numbers at an impact
        (``reference_updates``; see
        :meth:`~gaitopt.sim.reference.Reference.at_impact`).
    domains : DomainEvents or None
        With a hybrid gait (``simulate(..., hybrid=...)``): every visit of a
        contact domain, when it began, how long it lasted, the reset's
        impulses and the contact wrench at its end, and what ended it
        (:class:`~gaitopt.sim.events.DomainEvents`); None without one.
    """

    status: SimStatus
    message: str
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    z: np.ndarray
    energy: np.ndarray
    signals: dict[str, np.ndarray]
    events: Events
    info: dict[str, Any] = field(default_factory=dict)
    domains: DomainEvents | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.events, Events) and isinstance(self.events, Mapping):
            object.__setattr__(self, "events", Events.from_mapping(self.events))

    @property
    def success(self) -> bool:
        """Whether the robot was still walking when the run ended."""
        return self.status in ("completed", "max_steps")

    @property
    def n_steps(self) -> int:
        """Number of impacts (walking steps completed)."""
        return self.events.n

    @property
    def q(self) -> np.ndarray:
        return self.x[: self.x.shape[0] // 2]

    @property
    def dq(self) -> np.ndarray:
        return self.x[self.x.shape[0] // 2 :]

    def to_dataframe(self, table: str = "samples") -> Any:
        """The run as a pandas DataFrame indexed by time ``t`` (s; an impact time appears
        twice, before and after), with named columns ``q_<link>``, ``dq_<link>``,
        ``u_<joint>``, ``energy`` and the signals (:func:`gaitopt.export.to_dataframe`;
        ``table="events"`` for the impacts). Needs pandas (``pip install
        "gaitopt[pandas]"``)."""
        from ..export import to_dataframe  # lazy: importing gaitopt never imports pandas

        return to_dataframe(self, table)

    def summary(self) -> str:
        """A table of the run's outcome and per-step averages."""
        ev = self.events
        rows = [
            ["status", self.status],
            ["message", self.message],
            ["duration", f"{self.t[-1] if self.t.size else 0.0:.3f} s"],
            ["steps", str(self.n_steps)],
        ]
        if self.n_steps:
            rows += [
                ["mean step length", f"{np.mean(ev['step_length']):.4f} m"],
                ["mean step duration", f"{np.mean(ev['duration']):.4f} s"],
                ["mean speed", f"{np.mean(ev['speed']):.4f} m/s"],
                ["mean energy lost per impact", f"{np.mean(ev['energy_lost']):.4f} J"],
            ]
        if self.domains is not None and self.domains.n:
            d = self.domains
            counts = {name: d.name.count(name) for name in dict.fromkeys(d.name)}
            visits = ", ".join(f"{name} x{k}" for name, k in counts.items())
            unplanned = int(np.sum(~d.planned[:-1])) if d.n > 1 else 0
            rows.append(["domain visits", f"{visits} ({unplanned} unplanned switches)"])
        y = tracking_error(self)
        if y is not None and y.size:
            rows.append(["RMS tracking error", f"{np.sqrt(np.mean(y**2)):.3e} rad"])
        if self.u.size:
            rows.append(["peak torque", f"{np.abs(self.u).max():.2f} N m"])
        info = self.info
        rows.append(["integrator", f"{info.get('integrator')} (h = {info.get('h')} s)"])
        if "wall" in info:
            rt = self.t[-1] / info["wall"] if info["wall"] > 0 and self.t.size else float("nan")
            rows.append(["wall time", f"{info['wall']:.3f} s ({rt:.0f}x real time)"])
        return format_table(["quantity", "value"], rows)

    # ----------------------------------------------------------- storage
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write to HDF5 atomically (``format = "gaitopt.sim"``, ``version = 1``).

        Schema: root attributes ``status``, ``message``, ``model_hash``,
        ``info_json`` (and, for a hybrid gait's run, ``domains_json``: the
        :class:`~gaitopt.sim.events.DomainEvents` as JSON); datasets ``t``,
        ``x``, ``u``, ``z``, ``energy``; groups ``signals`` and ``events``
        with one dataset per entry.
        """
        path = Path(path)
        with atomic_h5(path) as fh:
            write_attrs(
                fh,
                {
                    "format": "gaitopt.sim",
                    "version": SIM_FORMAT_VERSION,
                    "gaitopt_version": __version__,
                    "status": self.status,
                    "message": self.message,
                    "model_hash": str(self.info.get("model_hash", "")),
                },
            )
            write_json(fh, "info_json", _plain(self.info))
            if self.domains is not None:
                write_json(fh, "domains_json", self.domains.to_dict())
            for key in ("t", "x", "u", "z", "energy"):
                write_array(fh, key, getattr(self, key), float)
            g = fh.create_group("signals")
            for k, v in self.signals.items():
                write_array(g, k, v, float)
            g = fh.create_group("events")
            for k in _H5_EVENTS:
                write_array(g, k, self.events[k], float)
        return path


def load_sim(path: str | os.PathLike[str]) -> SimResult:
    """Read a result written by :meth:`SimResult.save` (plain data only).

    Checks the format and version, that ``status`` is one of :data:`STATUSES`
    and ``message`` a string, that ``info_json`` holds a JSON object, that
    every array holds real numbers, that ``/t`` is finite and non-decreasing,
    and the shapes of ``/x``, ``/u``, ``/z`` and ``/energy`` against ``/t``; the
    file must hold only its own objects (:func:`gaitopt._util.h5io.read_h5`).
    """
    import h5py  # here, not at the top: solving and simulating never load h5py

    path = Path(path)

    def array(node: Any, key: str, where: str) -> np.ndarray:
        if key not in node or not isinstance(node[key], h5py.Dataset):
            raise ValueError(f"{path}: {where}{key}: missing dataset")
        a = np.asarray(node[key][()])
        if a.dtype.kind not in "fiu":
            raise ValueError(f"{path}: {where}{key}: must hold real numbers, got dtype {a.dtype}")
        return a

    with read_h5(path) as fh:
        require_format(fh, "gaitopt.sim", SIM_FORMAT_VERSION, path)
        status = scalar_attr(fh, "status", "str", path)
        message = scalar_attr(fh, "message", "str", path)
        text = scalar_attr(fh, "info_json", "str", path)
        try:
            info = json.loads(text)
        except (ValueError, RecursionError) as exc:
            raise ValueError(f"{path}: info_json: not valid JSON ({type(exc).__name__})") from None
        if not isinstance(info, dict):
            raise ValueError(f"{path}: info_json: must hold a JSON object, got {describe(info)}")
        domains = None
        if "domains_json" in fh.attrs:
            dtext = scalar_attr(fh, "domains_json", "str", path)
            try:
                ddata = json.loads(dtext)
            except (ValueError, RecursionError) as exc:
                raise ValueError(
                    f"{path}: domains_json: not valid JSON ({type(exc).__name__})"
                ) from None
            domains = DomainEvents.from_dict(ddata, f"{path}: domains_json")
        arrays = {k: array(fh, k, "/") for k in ("t", "x", "u", "z", "energy")}
        for group in ("signals", "events"):
            if not isinstance(fh.get(group), h5py.Group):
                raise ValueError(f"{path}: /{group}: missing group")
        signals = {k: array(fh["signals"], k, "/signals/") for k in fh["signals"]}
        events = Events.from_mapping(
            {k: array(fh["events"], k, "/events/") for k in fh["events"]}, f"{path}: /events"
        )
    if status not in STATUSES:
        raise ValueError(f"{path}: status: must be one of {', '.join(STATUSES)}, got {status!r}")
    t = arrays["t"]
    if t.ndim != 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise ValueError(f"{path}: /t: must be a 1-D array of finite, non-decreasing times")
    n = t.size
    for k in ("x", "u", "z"):
        if arrays[k].ndim != 2 or arrays[k].shape[1] != n:
            raise ValueError(f"{path}: /{k} has shape {arrays[k].shape}, expected (*, {n})")
    if arrays["energy"].shape != (n,):
        raise ValueError(f"{path}: /energy has shape {arrays['energy'].shape}, expected ({n},)")
    return SimResult(
        status=status,
        message=message,
        signals=signals,
        events=events,
        info=info,
        domains=domains,
        **arrays,
    )


def _plain(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    return obj


# ------------------------------------------------------------------- driver
_SETTING_DEFAULTS = {
    "h": 1e-3,
    "integrator": "rk4",
    "chunk": 200,
    "max_steps": None,
    "fall": None,
    "guard_distance": None,
    "event_tol": 1e-10,
    "rtol": 1e-10,
    "atol": 1e-10,
}


def simulate(
    model: BipedModel,
    controller: Controller | None = None,
    reference: Reference | Gait | None = None,
    x0: Any = None,
    t_final: float = 10.0,
    disturbances: tuple[Disturbance, ...] | list = (),
    faults: tuple[ParameterFault, ...] | list = (),
    *,
    h: float = 1e-3,
    integrator: str = "rk4",
    chunk: int = 200,
    max_steps: int | None = None,
    fall: FallLimits | None = None,
    guard_distance: float | None = None,
    event_tol: float = 1e-10,
    rtol: float = 1e-10,
    atol: float = 1e-10,
    settings: SimSettings | None = None,
    scenario: Any = None,
    z0: Any = None,
    plant: Plant | None = None,
    hybrid: HybridGait | None = None,
    start_domain: str | None = None,
) -> SimResult:
    """Simulate walking in closed loop (see the module docstring).

    Parameters
    ----------
    model : BipedModel
        The robot (and the controller's nominal model).
    controller : Controller, optional
        ``None`` for a passive robot.
    reference : Reference or Gait, optional
        What the controller tracks; a Gait becomes its default reference
        (phase-based for HZD gaits, time-based otherwise).
    x0 : array, optional
        Initial state ``(q, dq)`` at the start of a step; default: the
        reference gait's post-impact state.
    t_final : float
        Duration of the run, s (> 0).
    disturbances : sequence of Disturbance
        :class:`~gaitopt.sim.disturbances.JointTorque`,
        :class:`~gaitopt.sim.disturbances.PushForce` or any object of the
        :class:`~gaitopt.sim.disturbances.Disturbance` protocol.
    faults : sequence of ParameterFault
    h, integrator, chunk, max_steps, fall, guard_distance, event_tol, rtol, atol
        The run's settings: see :class:`~gaitopt.sim.settings.SimSettings`.
    settings : SimSettings, optional
        All of them at once (then leave those keywords at their defaults).
    scenario : problems.scenarios.Scenario, optional
        Adds its disturbances and faults, and its plant (and records its
        name).
    z0 : array, optional
        Initial controller states (default: the controller's).
    plant : Plant, optional
        Non-ideal actuators, sensors, friction and timing
        (:class:`~gaitopt.sim.plant.Plant`); give it here or through the
        scenario, not both. The controller sees only the measured state;
        with a torque limit ``u`` is the applied torque and
        ``signals["u_command"]`` the commanded one; with measurement options
        ``signals["x_meas"]`` is what the controller saw; with friction
        ``signals["tau_f"]`` the friction torques.
    hybrid : HybridGait, optional
        The cycle of contact domains to step through
        (:class:`gaitopt.hybrid.HybridGait`; see :mod:`gaitopt.sim.domains`);
        default: the reference gait's ``hybrid`` when it has ``domains`` (a
        gait of several domains walks them, from its first state in its first
        domain). None, or the point-foot gait (``HybridGait.point_foot(robot)``): the
        point foot, today's loop, whose results are the same number for number
        (with the gait, ``domains`` records its domain per step, and a
        friction coefficient of its domain is checked). With several domains:
        fixed-step RK4 only (another integrator is refused, naming it; so is
        such a gait in :func:`~gaitopt.sim.batch.rollouts`), disturbances of
        the :class:`~gaitopt.sim.disturbances.PointForces` protocol (a
        ``PushForce`` acts through the point's Jacobian about each domain's
        anchor, and the contact forces are what the ground carries), the signal
        ``domain`` (each sample's mode, an index into ``domains.names``), the
        per-contact signals ``contact_force`` (``(t, n)`` per watched contact,
        N), ``contact_height`` (m; both at each sample's own state) and
        ``delta`` (the outputs' acceleration uncertainty, on the domain's
        nominal dynamics).
    start_domain : str, optional
        The name of the hybrid gait's domain ``x0`` is in (default its
        first); ``x0`` must satisfy its contacts (on the ground, at rest,
        within ``X0_CONTACT_TOL``) and have no other contact point more than
        0.1 mm below the ground (a ``ValueError`` names the contact and its
        height).

    Returns
    -------
    SimResult
        With ``status`` one of ``"completed"``, ``"max_steps"``, ``"fell"``,
        ``"diverged"``, ``"slipped"``.
    """
    t_start = time.perf_counter()
    given: dict[str, Any] = {
        "h": h,
        "integrator": integrator,
        "chunk": chunk,
        "max_steps": max_steps,
        "fall": fall,
        "guard_distance": guard_distance,
        "event_tol": event_tol,
        "rtol": rtol,
        "atol": atol,
    }
    if settings is None:
        settings = SimSettings(**given)
    else:
        if not isinstance(settings, SimSettings):
            raise WrongType(
                f"settings: expected a SimSettings(...) or None, got {type(settings).__name__}"
            )
        both = [k for k, v in given.items() if not _is_default(v, _SETTING_DEFAULTS[k])]
        if both:
            raise WrongType(
                f"settings: give either settings= or the keywords {', '.join(both)}, not both"
            )
    disturbances = _items("disturbances", disturbances, Disturbance, _DISTURBANCE_KINDS)
    faults = _items("faults", faults, ParameterFault, "ParameterFault")
    if plant is not None and not isinstance(plant, Plant):
        raise WrongType(f"plant: expected a Plant(...) or None, got {type(plant).__name__}")
    _check_scenario(scenario)
    if scenario is not None:
        disturbances += tuple(scenario.disturbances)
        faults += tuple(scenario.faults)
        scenario_plant = getattr(scenario, "plant", None)
        if scenario_plant is not None:
            if plant is not None:
                raise ValueError(
                    f"plant: the scenario {getattr(scenario, 'name', '?')!r} has a plant; "
                    "give plant= or a scenario with a plant, not both"
                )
            plant = scenario_plant
    if hybrid is None:
        hybrid = gait_hybrid(reference)
        if hybrid is not None and start_domain is None and x0 is None:
            start_domain = _step_start(reference)
    reference, t_final, x0 = _check_run(model, controller, reference, x0, t_final, settings)
    cycle = None if hybrid is None else cycle_for(model, hybrid)
    if cycle is not None and not cycle.point_foot and settings.integrator != "rk4":
        raise ValueError(
            f"integrator: a hybrid gait of several domains runs with 'rk4' only, got "
            f"{settings.integrator!r}"
        )
    start = _start(cycle, start_domain)
    if cycle is not None and not cycle.point_foot:
        _check_in_domain(model, cycle.modes[start], x0)
    cl = closed_loop(model, controller, reference, disturbances, faults, plant, cycle=cycle)
    t_build = time.perf_counter()
    z0 = _check_z0(cl, z0)
    out = _run(cl, settings, x0, z0, t_final, cycle, start)
    t_end = time.perf_counter()
    info = _info(
        model,
        controller,
        reference,
        settings,
        t_final,
        disturbances,
        faults,
        getattr(scenario, "name", "custom" if disturbances or faults else "nominal"),
        out,
        plant=plant,
        build=t_build - t_start,
        wall=t_end - t_start,
        compiled=cl.is_compiled,
        cl_key=cl.structure(),
    )
    if cycle is not None:
        info["hybrid"] = [
            {
                "name": m.name,
                "contacts": list(m.contacts),
                "planned": m.planned,
                "friction": m.friction,
                "min_normal_force": m.min_normal_force,
            }
            for m in cycle.modes
        ]
    return SimResult(info=info, **out)


def gait_hybrid(reference: Any) -> HybridGait | None:
    """The hybrid gait of a reference gait of several domains (``gait.hybrid`` of a
    Gait, or of a reference's ``gait``, whose ``domains`` are not empty), else None."""
    gait = reference if isinstance(reference, Gait) else getattr(reference, "gait", None)
    if not isinstance(gait, Gait) or not getattr(gait, "domains", ()):
        return None
    return getattr(gait, "hybrid", None)


def _step_start(reference: Any) -> str:
    """The domain a gait of several domains' step starts in: the one its relabelling
    enters (where its reference's first state is)."""
    from .reference import step_domains

    gait = reference if isinstance(reference, Gait) else reference.gait
    return str(gait.domains[step_domains(gait)[0]].name)


def _start(cycle: Cycle | None, name: Any) -> int:
    """The index of the mode named ``name`` among the cycle's planned ones (0 for None)."""
    if name is None:
        return 0
    planned = [] if cycle is None else [m.name for m in cycle.modes if m.planned]
    if cycle is None:
        raise ValueError("start_domain: needs a hybrid gait (hybrid=...)")
    if not isinstance(name, str) or name not in planned:
        raise ValueError(
            f"start_domain: must be one of the hybrid gait's domains ({', '.join(planned)}), "
            f"got {show(name)}"
        )
    return planned.index(name)


#: How far a hybrid gait's impact may be off physical: a released contact's normal
#: velocity after the impact into the ground, m/s (a speed below it is at rest; a
#: contact that then sinks deeper than ``integrators.STRIKE_TOL`` ends the run too),
#: and a normal impulse that pulls: at most the impulse that changes the robot's
#: momentum by its mass times this speed, N s (the ground only pushes; a foot that
#: comes down at rest, at a fraction of a mm/s, has impulses of 1e-5 N s whose signs
#: are rounding's, against the 1 to 5 N s of a strike).
RELEASE_SPEED_TOL = 1e-3


def impulse_tol(model: BipedModel) -> float:
    """The most a hybrid gait's impact's normal impulse may pull, N s: the robot's mass
    times :data:`RELEASE_SPEED_TOL`."""
    return float(model.total_mass) * RELEASE_SPEED_TOL


#: How far above the ground the other contacts of a sole may be, m, for a tilted strike
#: whose single-contact impact would pull to be the whole sole's (see _tilted_strike).
SOLE_STRIKE_TOL = 2e-3


def _struck(cycle: Cycle, sw: Switch) -> list[str]:
    """The contacts on the ground after switch ``sw``, named before its relabelling."""
    target = cycle.modes[sw.target].contacts
    return [cycle.mirror[c] for c in target] if sw.relabel else list(target)


def _unphysical_impact(
    before: Sequence[str],
    after: Sequence[str],
    impulse: np.ndarray,
    v_released: np.ndarray,
    tol: float,
) -> str | None:
    """Why an impact from the contacts ``before`` into ``after`` (names before any
    relabelling; ``impulse`` ``(t, n)`` per contact of ``after``, N s; ``v_released``
    the normal velocity after it of each contact of ``before`` not in ``after``, m/s)
    is not physical: a normal impulse that pulls, or a released contact that moves
    into the ground; None if it is (a release has no impulse and no ``v_released``)."""
    for c, n in zip(after, impulse[1::2]):
        if n < -tol:
            return (
                f"needs a pulling ground: a normal impulse of {n:.3g} N s at {c} (a plastic "
                f"impact's normal impulses are >= 0)"
            )
    if v_released.size == 0:  # a release
        return None
    released = [c for c in before if c not in after]
    for c, v in zip(released, v_released.ravel(), strict=True):
        if v < -RELEASE_SPEED_TOL:
            return (
                f"leaves the released {c} moving into the ground at {v:.3g} m/s (a contact "
                f"the impact releases must not move into the ground)"
            )
    return None


#: How far ``x0`` may be off its domain's contacts: m for heights, m/s for velocities.
X0_CONTACT_TOL = 1e-6


def _check_in_domain(model: BipedModel, mode: Any, x0: np.ndarray) -> None:
    """Raise unless ``x0`` has the mode's contacts on the ground and at rest, and no
    other contact point below the ground."""
    dom = model.domain(mode.contacts)
    q, dq = x0[: model.nq], x0[model.nq :]
    value = np.asarray(dom.functions["constraints"](q), float).ravel()
    for (c, axis), v in zip(dom.rows, value, strict=True):
        if axis == "n" and abs(v) > X0_CONTACT_TOL:
            raise ValueError(
                f"x0: not in the domain {mode.name!r}: {c} is {v:.3g} m from the ground "
                f"(its contacts {list(mode.contacts)} must be on it within {X0_CONTACT_TOL} m)"
            )
    heights = np.asarray(dom.functions["heights"](q=q, dq=dq)["height"], float).ravel()
    # As deep as a run's contact may go (the return map's perturbed states start there).
    tol = integrators.STRIKE_TOL
    for c, h in zip(model.robot.contact_points, heights, strict=True):
        if c not in mode.contacts and h < -tol:
            raise ValueError(
                f"x0: {c} is {-h:.3g} m below the ground in the domain {mode.name!r} (a "
                f"contact point off the domain's contacts {list(mode.contacts)} must be at or "
                f"above the ground, within {tol} m)"
            )
    rate = np.asarray(dom.functions["J_c"](q), float) @ dq
    for (c, axis), v in zip(dom.rows, rate, strict=True):
        if abs(v) > X0_CONTACT_TOL:
            raise ValueError(
                f"x0: not at rest in the domain {mode.name!r}: {c} moves at {v:.3g} m/s "
                f"({'along' if axis == 't' else 'off'} the ground; its contacts must be at rest "
                f"within {X0_CONTACT_TOL} m/s)"
            )


_DISTURBANCE_KINDS = "JointTorque, PushForce or an object of the Disturbance protocol"


def _is_default(value: Any, default: Any) -> bool:
    """Whether a settings keyword was left at its default (no array comparison)."""
    if value is None or default is None:
        return value is default
    return type(value) is type(default) and value == default


def _items(name: str, value: Any, kind: type, what: str) -> tuple[Any, ...]:
    """``value``, a list or tuple of ``kind``, as a tuple (a lone item, a string or a
    dict is refused)."""
    if not isinstance(value, (list, tuple)):
        raise WrongType(
            f"{name}: must be a list or tuple of {what}, got {type(value).__name__} {show(value)}"
        )
    for i, item in enumerate(value):
        if not isinstance(item, kind):
            raise WrongType(f"{name}[{i}]: unknown {name[:-1]} {show(item)}; expected a {what}")
    return tuple(value)


def _check_scenario(scenario: Any) -> None:
    """Raise unless ``scenario`` is None or a Scenario (``problems.scenarios.get(name)``).

    Checked by its parts (the presets' layer is above this one): a ``name``, and
    ``disturbances`` and ``faults`` as tuples.
    """
    if scenario is None:
        return
    if (
        isinstance(getattr(scenario, "name", None), str)
        and isinstance(getattr(scenario, "disturbances", None), tuple)
        and isinstance(getattr(scenario, "faults", None), tuple)
    ):
        return
    hint = (
        f" (for the named scenario use problems.scenarios.get({scenario!r}))"
        if isinstance(scenario, str) and len(scenario) < 40
        else ""
    )
    raise WrongType(
        f"scenario: must be a Scenario (problems.scenarios.get(name)) or None, got "
        f"{type(scenario).__name__} {show(scenario)}{hint}"
    )


def state_vector(name: str, value: Any, n: int, what: str) -> np.ndarray:
    """``value`` as ``n`` finite floats, or a :class:`ValueError` saying what is wrong:
    the type, an entry that is not a number, the size or shape, or the first
    non-finite entry."""
    must = f"{name}: must be {n} finite numbers ({what})"
    if isinstance(value, (str, bytes, Mapping, set, frozenset)) or not isinstance(
        value, (list, tuple, np.ndarray)
    ):
        raise WrongType(f"{must}, got {type(value).__name__} {show(value)}")
    numeric = isinstance(value, np.ndarray) and value.dtype.kind in "iuf"
    if not numeric:
        try:
            items = np.asarray(value, dtype=object).ravel()
        except ValueError:  # ragged nesting
            items = np.asarray([value], dtype=object)
        bad = [v for v in items if not is_number(v)]
        if bad:
            raise WrongType(f"{must}, got an entry {show(bad[0])} (not a number)")
    arr = np.asarray(value, dtype=float)
    if arr.size != n:
        raise ValueError(f"{must}, got {arr.size} values (shape {arr.shape})")
    if sum(d > 1 for d in arr.shape) > 1:
        raise ValueError(f"{must}, got an array of shape {arr.shape} (not a vector)")
    arr = arr.ravel()
    nonfinite = np.flatnonzero(~np.isfinite(arr))
    if nonfinite.size:
        i = int(nonfinite[0])
        raise ValueError(f"{must}, got {arr[i]} at index {i}")
    return arr


#: Most integration steps of one run (``t_final / h``).
MAX_RUN_STEPS = 10**8


def _check_run(
    model: BipedModel,
    controller: Controller | None,
    reference: Reference | Gait | None,
    x0: Any,
    t_final: Any,
    settings: SimSettings,
) -> tuple[Reference | None, float, np.ndarray]:
    """Check one run's parts; the reference (a Gait's default), ``t_final`` and ``x0``."""
    if not isinstance(model, BipedModel):
        raise WrongType(
            f"model: expected a BipedModel (gaitopt.build_model(robot)), got {type(model).__name__}"
        )
    if controller is not None and not isinstance(controller, Controller):
        raise WrongType(
            f"controller: expected a Controller or None (passive), got {type(controller).__name__}"
        )
    try:
        t_final = number("t_final", t_final, lo=0.0, lo_open=True)
    except ValueError as exc:
        raise type(exc)(f"t_final: must be a finite number > 0, got {show(t_final)}") from None
    if t_final < settings.h:
        raise ValueError(
            f"t_final: must be >= h = {settings.h} s (at least one integration step), got {t_final}"
        )
    if t_final / settings.h > MAX_RUN_STEPS:
        raise ValueError(
            f"t_final: at most {MAX_RUN_STEPS:.0e} steps of h = {settings.h} s, i.e. "
            f"t_final <= {MAX_RUN_STEPS * settings.h:g} s, got {t_final}"
        )
    if isinstance(reference, Gait):
        if reference.model_hash != model.hash:
            raise ValueError(
                f"reference: a gait of robot {getattr(reference.robot, 'name', '?')!r} (model "
                f"{reference.model_hash}) does not fit this model of robot "
                f"{model.robot.name!r} ({model.hash})"
            )
        reference = reference_from_gait(model, reference)
    if reference is not None and not isinstance(reference, Reference):
        raise WrongType(
            f"reference: expected a Reference, a Gait or None, got {type(reference).__name__}"
        )
    if reference is not None and np.size(reference.x0) != model.nx:
        raise ValueError(
            f"reference: its states have {np.size(reference.x0)} entries, the model's "
            f"{model.nx} (a reference of another model)"
        )
    if controller is not None and controller.sample_time is not None:
        ratio = controller.sample_time / settings.h
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"controller.sample_time: must be a whole multiple of h = {settings.h} s, got "
                f"{controller.sample_time}"
            )
        if settings.integrator == "adaptive":
            raise ValueError("integrator: 'adaptive' needs a continuous-time controller")
    if x0 is None:
        if reference is None:
            raise ValueError("x0: give an initial state (or a reference gait to start from)")
        x0 = reference.x0
    x0 = state_vector("x0", x0, model.nx, f"q, dq: 2 x nq = 2 x {model.nq}")
    return reference, float(t_final), x0


def _check_z0(cl: ClosedLoop, z0: Any) -> np.ndarray | None:
    """The initial controller states as an array of the loop's size (or None)."""
    if z0 is None:
        return None
    return state_vector("z0", z0, cl.nz, f"the controller's {cl.nz} states")


def _info(
    model: BipedModel,
    controller: Controller | None,
    reference: Reference | None,
    settings: SimSettings,
    t_final: float,
    disturbances: tuple[Disturbance, ...],
    faults: tuple[ParameterFault, ...],
    scenario: str,
    out: dict[str, Any],
    *,
    plant: Plant | None = None,
    build: float,
    wall: float,
    compiled: bool,
    cl_key: str = "",
) -> dict[str, Any]:
    """A result's ``info`` (pops the timing entries of :func:`_collect`'s ``out``)."""
    return {
        "integrator": settings.integrator,
        "h": settings.h,
        "t_final": t_final,
        "chunk": settings.chunk,
        "controller": "passive" if controller is None else repr(controller),
        "reference": "none" if reference is None else reference.kind,
        "scenario": scenario,
        "disturbances": [repr(d) for d in disturbances],
        "faults": [repr(f) for f in faults],
        "plant": repr(plant),
        "model_hash": model.hash,
        "robot": model.robot.name,
        "robot_spec": model.robot.to_dict(),
        "build": out.pop("build_time") + build,
        "run": out.pop("run_time"),
        "wall": wall,
        "rhs_evaluations": out.pop("rhs_evaluations"),
        "compiled": compiled,
        "loop": cl_key,
        "reference_updates": out.pop("reference_updates", 0),
    }


class _Book:
    """The loop's bookkeeping of samples and impacts, the same for every integrator.

    The samples are copied into arrays preallocated for the run's duration
    (grown by doubling when a run has more samples): a segment's blocks may
    be views of the integrator's output buffers, valid until its next call.
    """

    def __init__(
        self,
        ctx: integrators.RunContext,
        capacity: int = 1024,
        rows: tuple[np.ndarray, np.ndarray] | None = None,
        buffers: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> None:
        self.ctx = ctx
        #: The rows of the states and diagnostics kept (None: all).
        self.rows = rows
        n_X, n_d = (ctx.cl.n_X, ctx.n_d) if rows is None else (rows[0].size, rows[1].size)
        cap = max(16, int(capacity))
        if buffers is not None and buffers[1].shape[0] == n_X and buffers[2].shape[0] == n_d:
            self.t, self.X, self.D = buffers
        else:
            # Column-major, as the compiled functions write their blocks: a
            # block is one contiguous copy.
            self.t = np.empty(cap)
            self.X = np.empty((n_X, cap), order="F")
            self.D = np.empty((n_d, cap), order="F")
        self.n = 0
        self.events: list[ImpactRecord] = []
        self.last_impact = 0.0

    def _reserve(self, m: int) -> None:
        cap = self.t.size
        if self.n + m <= cap:
            return
        new = max(2 * cap, self.n + m)
        n = self.n
        t = np.empty(new)
        X = np.empty((self.X.shape[0], new), order="F")
        D = np.empty((self.D.shape[0], new), order="F")
        t[:n], X[:, :n], D[:, :n] = self.t[:n], self.X[:, :n], self.D[:, :n]
        self.t, self.X, self.D = t, X, D

    def _block(self, t: np.ndarray, Xs: list[np.ndarray], D: np.ndarray) -> None:
        m = t.size
        self._reserve(m)
        n = self.n
        self.t[n : n + m] = t
        k = n
        rx, rd = (None, None) if self.rows is None else self.rows
        for b in Xs:
            self.X[:, k : k + b.shape[1]] = b if rx is None else b[rx]
            k += b.shape[1]
        if k != n + m or D.shape[1] != m:
            raise AssertionError("a segment's blocks disagree in their numbers of samples")
        self.D[:, n : n + m] = D if rd is None else D[rd]
        self.n = n + m

    def buffers(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The sample arrays, to reuse for another run once nothing refers to them."""
        return self.t, self.X, self.D

    def add(self, seg: integrators.Segment) -> None:
        if len(seg.t) == 1 and len(seg.D) == 1:
            self._block(seg.t[0], seg.X, seg.D[0])
            return
        if seg.t:
            self._block(np.concatenate(seg.t), seg.X, np.hstack(seg.D))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The samples so far: times, states, diagnostics (views)."""
        n = self.n
        return self.t[:n], self.X[:, :n], self.D[:, :n]

    def impact(
        self, X_minus: np.ndarray, t_event: float
    ) -> tuple[np.ndarray, tuple[SimStatus, str] | None]:
        """Apply and record the impact at ``t_event``: the post-impact state and,
        if the run ends here, its status and message."""
        ctx = self.ctx
        o = ctx.cl.offsets
        res = ctx.impact(X_minus, t_event)
        X_plus = res[0].copy()
        self.events.append(
            ImpactRecord(
                t=t_event,
                x_minus=X_minus[o["x"]].copy(),
                x_plus=X_plus[o["x"]].copy(),
                z_plus=X_plus[o["z"]].copy(),
                impulse=res[1].copy(),
                step_length=float(res[4][0]),
                duration=t_event - self.last_impact,
                energy_lost=float(res[2][0]) - float(res[3][0]),
            )
        )
        # The pre-impact state is a sample too, with its own diagnostics.
        self._block(
            np.array([t_event]), [X_minus[:, None]], ctx.diagnostics_at(X_minus, t_event)[:, None]
        )
        since = t_event - self.last_impact
        if since < ctx.fall.min_step_duration:
            return X_plus, (
                "fell",
                f"fell at t = {t_event:.4f} s: touchdown {since:.4f} s after the previous "
                f"one (the feet shuffle on the spot)",
            )
        self.last_impact = t_event
        if not np.all(np.isfinite(X_plus)):
            return X_plus, (
                "diverged",
                f"the impact at t = {t_event:.4f} s gave non-finite state",
            )
        max_steps = ctx.settings.max_steps
        if max_steps is not None and len(self.events) >= max_steps:
            return X_plus, ("max_steps", f"completed {max_steps} steps at t = {t_event:.4f} s")
        return X_plus, None


class RunLoop:
    """One run's loop, fed the integrator's segments one at a time.

    :func:`_run` feeds it ``integ.advance(loop.X, loop.t)`` until ``done``;
    the batched runner (:mod:`gaitopt.sim.batch`) feeds it segments of chunks
    it computed for many runs at once, through the same integrator's
    :meth:`~gaitopt.sim.integrators.FixedStepRK4.segment`.
    """

    def __init__(
        self,
        cl: ClosedLoop,
        settings: SimSettings,
        fns: dict[str, Any],
        x0: np.ndarray,
        z0: np.ndarray | None,
        t_final: float,
        *,
        metrics_only: bool = False,
        buffers: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        cycle: Cycle | None = None,
        start: int = 0,
    ) -> None:
        self.cl = cl
        self.t_final = t_final
        self.ctx = integrators.RunContext(cl, settings, fns, t_final)
        self.integ = integrators.make(self.ctx)
        #: Keep only what :func:`~gaitopt.sim.metrics.tracking_metrics` reads.
        self.metrics_only = metrics_only
        rows = None
        if metrics_only:
            ds = self.ctx.ds
            keep = [ds["u"], ds["y_true"]] + ([ds["signal_y"]] if "signal_y" in ds else [])
            rows = (
                np.arange(cl.offsets["x"].start, cl.offsets["x"].stop),
                np.concatenate([np.arange(sl.start, sl.stop) for sl in keep]),
            )
        # Room for a sample per step and a pre-impact sample per step of the gait.
        self.book = _Book(
            self.ctx, min(int(1.05 * t_final / settings.h) + 64, 1 << 20), rows, buffers
        )
        self.X = cl.initial_state(x0, z0)
        self.t = 0.0
        self.status: SimStatus = "completed"
        self.message = f"reached t_final = {t_final} s"
        self.n_rhs = 0
        #: How many times the reference changed its numbers (at impacts).
        self.updates = 0
        self.done = not self.t < t_final - self.integ.t_margin
        #: The hybrid gait's modes (None: no domain records), the current mode, the
        #: anchor's world position now and at the step's start, the visits, and the
        #: first sample of each mode's stretch of samples.
        self.cycle = cycle
        self.mode = 0
        self.anchor = np.zeros(2)
        self.step_anchor = np.zeros(2)
        self.visits: list[DomainRecord] = []
        self.mode_starts: list[tuple[int, int]] = [(0, 0)]
        self._instant: list[float] = []
        #: The most an impact's normal impulse may pull, N s (:func:`impulse_tol`).
        self.impulse_tol = impulse_tol(cl.model)
        if cycle is not None:
            if self.ctx.cycle is not None:
                # The run's numbers (friction, least normal forces) with the loop's modes.
                self.ctx.cycle = cycle
            self.mode = start
            self.mode_starts = [(0, start)]
            if start:
                self.ctx.set_mode(start)
            self.ctx.friction = cycle.modes[start].friction
            self.visits.append(
                DomainRecord(start, 0.0, np.zeros(2), np.zeros(2 * len(cycle.watched)))
            )
            slope = float(cl.model.p_nominal[cl.model.param_names.index("slope")])
            self.t_ground = np.array([np.cos(slope), -np.sin(slope)])

    def feed(self, seg: integrators.Segment) -> None:
        """Record a segment from the current state and move on (or end the run)."""
        self.book.add(seg)
        self.n_rhs += seg.n_rhs
        if seg.end == "fell" or seg.end == "diverged" or seg.end == "slipped":
            self.status, self.message = seg.end, seg.message
            self.done = True
            return
        if seg.end == "switch":
            self._switch(seg)
            return
        if seg.end == "impact":
            X_plus, ended = self.book.impact(seg.X_end, seg.t_end)
            if self.cycle is not None:
                self._point_visit(seg.t_end)
            if ended is not None:
                self.status, self.message = ended
                self.done = True
                return
            self.X, self.t = X_plus, seg.t_end
            ref = self.cl.reference
            if ref is not None and ref.switching:
                # New numbers for the step that begins: inputs, not a new loop.
                x = X_plus[self.cl.offsets["x"]].copy()
                new = ref.at_impact(len(self.book.events), seg.t_end, x)
                if new is not None:
                    self.ctx.set_reference_data(new, self.book.n)
                    self.integ.rebind()
                    self.updates += 1
        else:
            self.X, self.t = seg.X_end, seg.t_end
        self.done = not self.t < self.t_final - self.integ.t_margin

    def _point_visit(self, t: float) -> None:
        """Record the point-foot gait's domain visit that the touchdown at ``t`` ended
        (from the impact the book has just recorded)."""
        book = self.book
        ev = book.events[-1]
        v = self.visits[-1]
        v.duration = t - v.t
        if book.rows is None:
            # The pre-impact sample, with its own diagnostics, is the book's last.
            ds = self.ctx.ds
            D = book.D[:, book.n - 1]
            v.force = np.array([D[ds["tangential_force"]][0], D[ds["normal_force"]][0], 0.0, 0.0])
        sw = self.cycle.planned[0][0]  # type: ignore[union-attr]
        v.exit = f"touchdown {sw.contact}"
        self.anchor = self.anchor + ev.step_length * self.t_ground
        impulse = np.asarray(ev.impulse, float).ravel()
        self.visits.append(DomainRecord(0, t, self.anchor.copy(), np.r_[0.0, 0.0, impulse]))

    def _tilted_strike(
        self, X_minus: np.ndarray, t: float, sw: Switch, res: list[np.ndarray], D: np.ndarray
    ) -> tuple[Switch, list[np.ndarray]]:
        """The impact of a sole that strikes tilted, made consistent.

        ``sw`` (with its reset ``res``; ``D`` the pre-impact diagnostics) is an
        impact into one contact of a sole, the others more than ``STRIKE_TOL``
        up (:meth:`~gaitopt.sim.integrators.FixedStepRK4._strike`). When that
        impact needs a pulling ground (the contact would not stay down and the
        gait has no other domain for it), while the sole's other contacts are
        within :data:`SOLE_STRIKE_TOL` of the ground and coming down, and the
        planned strike of the whole sole is physical at this state, the strike
        is the whole sole's (the planned switch and its reset); else ``(sw,
        res)`` unchanged (the run then ends on the unphysical impact)."""
        ctx, cycle = self.ctx, self.cycle
        assert cycle is not None
        here = cycle.modes[self.mode].contacts

        def physical(s: Switch, r: list[np.ndarray]) -> bool:
            imp, v = np.asarray(r[1], float).ravel(), np.asarray(r[5], float)
            return _unphysical_impact(here, _struck(cycle, s), imp, v, self.impulse_tol) is None

        if sw.kind != "touchdown" or sw.reset != "impact" or sw.planned or physical(sw, res):
            return sw, res
        whole = [
            s for s in cycle.planned[self.mode] if (s.kind, s.contact) == (sw.kind, sw.contact)
        ]
        if not whole:
            return sw, res
        h, rate = D[ctx.ds["contact_height"]], D[ctx.ds["contact_height_rate"]]
        for c in cycle.new_contacts(self.mode, whole[0]):
            i = cycle.watched.index(c)
            if not (h[i] <= SOLE_STRIKE_TOL and rate[i] < 0):
                return sw, res
        out = ctx.switch(X_minus, t, self.mode, whole[0])
        if physical(whole[0], out):
            return whole[0], out
        return sw, ctx.switch(X_minus, t, self.mode, sw)

    def _switch(self, seg: integrators.Segment) -> None:
        """Apply a hybrid gait's switch: the reset, the records, the next mode."""
        ctx, book, cycle = self.ctx, self.book, self.cycle
        assert cycle is not None and seg.switch is not None
        sw: Switch = seg.switch
        X_minus, t = seg.X_end, seg.t_end
        ds = ctx.ds
        D_minus = ctx.diagnostics_at(X_minus, t)
        res = ctx.switch(X_minus, t, self.mode, sw)
        sw, res = self._tilted_strike(X_minus, t, sw, res, D_minus)
        X_plus = res[0].copy()
        impulse = np.asarray(res[1], float).ravel().copy()
        kin_minus, kin_plus = float(res[2][0]), float(res[3][0])
        shift = np.asarray(res[4], float).ravel().copy()
        # The pre-switch state is a sample too, with its own diagnostics.
        book._block(np.array([t]), [X_minus[:, None]], D_minus[:, None])
        v = self.visits[-1]
        v.duration = t - v.t
        v.force = D_minus[ds["contact_force"]].copy()
        v.exit = f"{sw.kind} {sw.contact}"
        v.planned = sw.planned
        target = cycle.modes[sw.target]
        names = _struck(cycle, sw)
        imp = np.zeros(2 * len(cycle.watched))
        for i, c in enumerate(names):
            j = cycle.watched.index(c)
            imp[2 * j : 2 * j + 2] = impulse[2 * i : 2 * i + 2]
        self.anchor = self.anchor + shift
        ended: tuple[SimStatus, str] | None = None
        if not np.all(np.isfinite(X_plus)):
            ended = (
                "diverged",
                f"the {sw.kind} of {sw.contact} at t = {t:.4f} s gave non-finite state",
            )
        else:
            unphysical = _unphysical_impact(
                cycle.modes[self.mode].contacts,
                names,
                impulse,
                np.asarray(res[5], float),
                self.impulse_tol,
            )
            if unphysical is not None:
                ended = (
                    "fell",
                    f"fell at t = {t:.4f} s: the {sw.kind} of {sw.contact} {unphysical}",
                )
        # Many switches at one instant: the contacts chatter.
        self._instant = [x for x in self._instant if t - x < 1e-9] + [t]
        if ended is None and len(self._instant) > 8:
            ended = (
                "diverged",
                f"the contact domains chatter at t = {t:.4f} s ({len(self._instant)} switches "
                f"at one instant, the last the {sw.kind} of {sw.contact})",
            )
        if ended is None and sw.relabel:
            o = self.cl.offsets
            since = t - book.last_impact
            book.events.append(
                ImpactRecord(
                    t=t,
                    x_minus=X_minus[o["x"]].copy(),
                    x_plus=X_plus[o["x"]].copy(),
                    z_plus=X_plus[o["z"]].copy(),
                    impulse=impulse.reshape(-1, 2).sum(axis=0),
                    step_length=float(self.t_ground @ (self.anchor - self.step_anchor)),
                    duration=since,
                    energy_lost=kin_minus - kin_plus,
                )
            )
            self.step_anchor = self.anchor.copy()
            if since < ctx.fall.min_step_duration:
                ended = (
                    "fell",
                    f"fell at t = {t:.4f} s: touchdown {since:.4f} s after the previous one "
                    "(the feet shuffle on the spot)",
                )
            else:
                book.last_impact = t
                max_steps = ctx.settings.max_steps
                if max_steps is not None and len(book.events) >= max_steps:
                    ended = ("max_steps", f"completed {max_steps} steps at t = {t:.4f} s")
        released = tuple(
            cycle.mirror[c] if sw.relabel else c
            for c in cycle.modes[self.mode].contacts
            if c not in names
        )
        self.mode = sw.target
        ctx.set_mode(sw.target, X_plus, t, released)
        ctx.friction = target.friction
        self.mode_starts.append((book.n, sw.target))
        self.visits.append(DomainRecord(sw.target, t, self.anchor.copy(), imp))
        if ended is not None:
            self.status, self.message = ended
            self.done = True
            return
        ref = self.cl.reference
        if sw.planned and not sw.relabel and ref is not None:
            # The reference's phase at the domain's start: a reset a little early or
            # late must not leave the reference on the other side of its jump.
            phase = ref.domain_phase(target.name)
            if phase is not None:
                X_plus[self.cl.offsets["tau"].start] = phase
        self.X, self.t = X_plus, t
        if sw.relabel and ref is not None and ref.switching:
            x = X_plus[self.cl.offsets["x"]].copy()
            new = ref.at_impact(len(book.events), t, x)
            if new is not None:
                ctx.set_reference_data(new, book.n)
                self.integ.rebind()
                self.updates += 1
        self.done = not self.t < self.t_final - self.integ.t_margin

    def _domains(self, out: dict[str, Any]) -> None:
        """Add the domain records (and a hybrid gait's signal ``domain``) to ``out``."""
        cycle = self.cycle
        if cycle is None:
            return
        t = out["t"]
        v = self.visits[-1]
        v.duration = (float(t[-1]) if t.size else 0.0) - v.t
        ds = self.ctx.ds
        if v.force is None and t.size:
            D = self.book.arrays()[2]
            if "contact_force" in ds and self.ctx.cycle is not None:
                v.force = D[ds["contact_force"], -1].copy()
            elif self.book.rows is None:
                tf, nf = D[ds["tangential_force"], -1][0], D[ds["normal_force"], -1][0]
                v.force = np.array([tf, nf, 0.0, 0.0])
        out["domains"] = DomainEvents.from_records(
            self.visits, tuple(m.name for m in cycle.modes), cycle.watched
        )
        if self.ctx.cycle is not None and not self.metrics_only:
            dom = np.zeros(t.size)
            anchor = np.zeros((2, t.size))
            starts = [*self.mode_starts, (t.size, -1)]
            for k, ((i0, m), (i1, _)) in enumerate(itertools.pairwise(starts)):
                dom[i0:i1] = m
                anchor[:, i0:i1] = self.visits[k].anchor[:, None]
            out["signals"]["domain"] = dom
            out["signals"]["anchor"] = anchor

    def collect(self, build: float, run: float, delta: bool = True) -> dict[str, Any]:
        """The run's arrays (see :func:`_collect`; ``delta=False``: without the
        signal ``delta``, for metrics that do not use it). With
        ``metrics_only``: only the times, ``x``, ``u``, the events and the
        signals ``y_true`` (and ``signal_y``); ``z`` and ``energy`` empty."""
        if self.metrics_only:
            out = _collect_for_metrics(
                self.cl, self.book, self.status, self.message, build, self.n_rhs, run
            )
        else:
            out = _collect(
                self.cl,
                self.book,
                self.status,
                self.message,
                build,
                self.n_rhs,
                run,
                delta and self.ctx.cycle is None,
            )
        self._domains(out)
        return out


def _run(
    cl: ClosedLoop,
    settings: SimSettings,
    x0: np.ndarray,
    z0: np.ndarray | None,
    t_final: float,
    cycle: Cycle | None = None,
    start: int = 0,
) -> dict[str, Any]:
    """The simulation loop: one for every integrator (``cycle``: a hybrid gait's modes,
    ``start`` the index of the one ``x0`` is in)."""
    t0 = time.perf_counter()
    fns = cl.compiled(settings.chunk)
    build = time.perf_counter() - t0
    loop = RunLoop(cl, settings, fns, x0, z0, t_final, cycle=cycle, start=start)
    while not loop.done:
        loop.feed(loop.integ.advance(loop.X, loop.t))
    out = loop.collect(build, time.perf_counter() - t0)
    out["reference_updates"] = loop.updates
    return out


def _collect(
    cl: ClosedLoop,
    book: _Book,
    status: SimStatus,
    message: str,
    build: float,
    n_rhs: int,
    run: float,
    delta: bool = True,
) -> dict[str, Any]:
    o = cl.offsets
    ds = cl.diag_slices()
    t, X, D = book.arrays()
    signals: dict[str, np.ndarray] = {}
    for name, sl in ds.items():
        if name == "y_true" and delta:
            # The uncertainty, computed on the kept samples (in its place of
            # the signals' order).
            signals["delta"] = book.ctx.delta(t, X, D)
        if name not in ("u", "energy", "point_heights", "upper_angles"):
            signals[name] = D[sl]
    for name in ("normal_force", "tangential_force", "swing_height", "hip_height", "energy"):
        if name in signals:
            signals[name] = signals[name].ravel()
    if "contact_height_start" in signals:
        # A hybrid run's contact heights at each sample's own state (the step's start;
        # the diagnostic ``contact_height`` is at the step's end, for the guards).
        signals["contact_height"] = signals.pop("contact_height_start")
    return {
        "status": status,
        "message": message,
        "t": t,
        "x": X[o["x"]],
        "u": D[ds["u"]],
        "z": X[o["z"]],
        "energy": D[ds["energy"]].ravel(),
        "signals": signals,
        "events": Events.from_records(book.events, cl.nx, cl.nz),
        "build_time": build,
        "rhs_evaluations": n_rhs,
        "run_time": run - build,
    }


def _collect_for_metrics(
    cl: ClosedLoop,
    book: _Book,
    status: SimStatus,
    message: str,
    build: float,
    n_rhs: int,
    run: float,
) -> dict[str, Any]:
    """:func:`_collect` of a book that kept only the metrics' rows (``x``; ``u``,
    ``y_true``, ``signal_y``): the same values, the other arrays empty."""
    t, X, D = book.arrays()
    ds = cl.diag_slices()
    nu = ds["u"].stop - ds["u"].start
    ny = ds["y_true"].stop - ds["y_true"].start
    signals = {"y_true": D[nu : nu + ny]}
    if "signal_y" in ds:
        signals["signal_y"] = D[nu + ny :]
    return {
        "status": status,
        "message": message,
        "t": t,
        "x": X,
        "u": D[:nu],
        "z": np.zeros((cl.nz, 0)),
        "energy": np.zeros(0),
        "signals": signals,
        "events": Events.from_records(book.events, cl.nx, cl.nz),
        "build_time": build,
        "rhs_evaluations": n_rhs,
        "run_time": run - build,
    }
