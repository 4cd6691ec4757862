"""A fair evaluation of tracking controllers: one tuning protocol for all, held-out tests.

A comparison of controllers is only as fair as the effort spent on each.
This module gives every controller the same procedure:

1. **The same plant.** Every run uses the same robot, gait, 1 kHz sampling
   with a zero-order hold, and the same actuator torque limit in the plant
   (:class:`~gaitopt.sim.plant.Plant`; the five-link gait's 150 N m), for
   every controller, PD included.
2. **The same objective**, :class:`Objective`: over the *training* cases,
   the mean of the RMS tracking error over the whole run (in units of
   ``error_scale``), plus small penalties on the RMS torque and on
   chattering (the torques' total variation per second); a fall costs
   ``fall_penalty`` plus the fraction of the required steps it did not walk.
3. **The same budget**, :class:`Protocol.budget` objective evaluations per
   controller, whatever the number of its gains: the first
   ``sobol_fraction`` of them are a scrambled Sobol sample of the gains' box
   (SciPy's :class:`scipy.stats.qmc.Sobol`, in log coordinates), the rest a
   Nelder-Mead search (:func:`scipy.optimize.minimize`) from the best sample.
   The procedure is deterministic for a given ``seed``.
4. **Boxes sized by physics, not by hand.** The sliding-mode controllers'
   in-layer gain (``rho / Phi``, ``I_max / Phi``) is kept below the sampled
   loop's stability limit ``2 / T_s`` by construction; the plain SMC's
   switching gain ``rho`` is sized from the *measured* uncertainty bound
   (:func:`uncertainty_bound`: the largest ``|delta_i|`` of each output over
   the training runs under computed torque), ``rho_i = c max|delta_i|`` with
   ``c`` tuned in ``[1, 4]``, as eq. 13 of the paper requires.
5. **Held-out tests.** :func:`held_out_cases` are scenarios the tuning never
   saw: other amplitudes and signs of the disturbance, other onset times (other
   phases of the step), other fault sizes and links, model mismatch in
   lengths and centres of mass, pushes of other sizes, directions and points,
   and sensor noise with delay.

The paper's own settings stay available as the configuration ``"as
published"`` (:func:`as_published`), next to the tuned one
(:meth:`Tuning.controllers`), so that both stories can be told. A
:class:`Tuning` is saved as JSON (:meth:`Tuning.save`, :func:`load_tuning`)
and reused; ``gaitopt experiment tune`` re-tunes in one command.

>>> from gaitopt.apps import evaluation
>>> tuning = evaluation.tune(model, gait)                  # doctest: +SKIP
>>> tuning.save("tuning.json")                             # doctest: +SKIP
>>> tuned = tuning.controllers()                           # doctest: +SKIP
"""

from __future__ import annotations

import copy
import functools
import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .._util.atomic import write_text
from .._util.progress import Progress, line_sink
from .._util.tables import format_table
from .._util.validate import integer, number
from ..controllers import (
    PD,
    AdaptiveSlidingMode,
    ComputedTorque,
    Controller,
    RecurrentRBF,
    SlidingMode,
)
from ..problems.scenarios import Scenario
from ..sim.disturbances import JointTorque, ParameterFault, PushForce, unsupported_on_domains
from ..sim.simulation import gait_hybrid

__all__ = [
    "FAMILIES",
    "PROTOCOL_VERSION",
    "SHIPPED",
    "Case",
    "Family",
    "Gain",
    "Objective",
    "Protocol",
    "Tuning",
    "TuningResult",
    "ablation_controllers",
    "as_published",
    "default_tuning",
    "experiment_reference",
    "held_out_cases",
    "learning_report",
    "load_tuning",
    "replace_compensator",
    "run_cases",
    "runnable",
    "training_cases",
    "tune",
    "tuning_mismatch",
    "uncertainty_bound",
    "unsupported",
]

#: Version of the tuning file's schema (``format = "gaitopt.tuning"``).
PROTOCOL_VERSION = 1


# ----------------------------------------------------------------- cases
@dataclass(frozen=True)
class Case:
    """One test condition: a named scenario with its event time.

    Parameters
    ----------
    name : str
        Short identifier (used in tables).
    scenario : Scenario
        The disturbances, faults and plant options of the run.
    group : str
        What the case varies (``"disturbance"``, ``"fault"``, ``"push"``,
        ``"mismatch"``, ``"sensing"``).
    """

    name: str
    scenario: Scenario
    group: str = ""

    @property
    def event_time(self) -> float:
        """When the case's first disturbance or fault begins, s (``inf``: none)."""
        return self.scenario.event_time


def _torque(name: str, start: float, amplitude: float, decay: float = 0.1) -> Case:
    d = JointTorque(start=start, amplitude=amplitude, decay=decay)
    desc = f"tau_d = {amplitude} exp(-{decay} t) N m on every joint from t = {start} s"
    return Case(name, Scenario(name, desc, disturbances=(d,)), "disturbance")


def _fault(name: str, start: float, param: str, scale: float, group: str = "fault") -> Case:
    f = ParameterFault(param=param, scale=scale, start=start)
    desc = f"{param} x {scale} from t = {start} s (the controller keeps the nominal model)"
    return Case(name, Scenario(name, desc, faults=(f,)), group)


def _push(name: str, start: float, force: tuple[float, float], point: str = "hip") -> Case:
    d = PushForce(point=point, force=force, start=start, duration=0.1)
    desc = f"{force} N at the {point} for 0.1 s from t = {start} s"
    return Case(name, Scenario(name, desc, disturbances=(d,)), "push")


def training_cases(event_time: float = 2.0) -> tuple[Case, ...]:
    """The tuning's cases: the paper's three scenarios (A, B +30 %, C) at ``event_time``."""
    t = number("event_time", event_time, lo=0.0, lo_open=True)
    return (
        _torque("A", t, 1.0),
        _fault("B+30%", t, "stance_thigh.mass", 1.3),
        _push("C", t, (50.0, 0.0)),
    )


def held_out_cases(event_time: float = 2.5) -> tuple[Case, ...]:
    """Cases the tuning never sees (see the module docstring).

    The onset times are ``event_time`` and two others that fall at other
    phases of the step (``event_time - 0.37`` and ``event_time + 0.61`` s).
    """
    t = number("event_time", event_time, lo=0.4, lo_open=True)
    t_early, t_late = t - 0.37, t + 0.61
    cases = [
        _torque("dist x2", t, 2.0),
        _torque("dist x3 early", t_early, 3.0),
        _torque("dist x-2 late", t_late, -2.0),
        _fault("torso +50%", t, "torso.mass", 1.5),
        _fault("shin +40% early", t_early, "stance_shin.mass", 1.4),
        _fault("thigh +60% late", t_late, "stance_thigh.mass", 1.6),
        _fault("thigh -20%", t, "stance_thigh.mass", 0.8),
        # The model is wrong from the start: a length that changed mid-step
        # would move the robot's points at once.
        _fault("shin length +2%", 0.0, "stance_shin.length", 1.02, "mismatch"),
        _fault("torso CoM +30%", 0.0, "torso.com", 1.3, "mismatch"),
        _push("push 80 N early", t_early, (80.0, 0.0)),
        _push("push -60 N", t, (-60.0, 0.0)),
        _push("torso push 40 N late", t_late, (40.0, 0.0), "torso_end"),
    ]
    from ..sim.plant import Plant

    d = JointTorque(start=t, amplitude=1.0, decay=0.1)
    for name, desc, plant in (
        (
            "noise x5 + dist",
            "sensor noise 1e-3 rad, 1e-2 rad/s (5 times the tuning's)",
            Plant(noise_q=1e-3, noise_dq=1e-2, seed=7),
        ),
        (
            "delay 1 sample + dist",
            "the tuning's sensor noise and a one-sample measurement delay",
            Plant(noise_q=2e-4, noise_dq=2e-3, seed=7, delay=1),
        ),
    ):
        sc = Scenario(
            name,
            f"{desc}; the paper's disturbance from t = {t} s",
            disturbances=(d,),
            plant=plant,
        )
        cases.append(Case(name, sc, "sensing"))
    return tuple(cases)


# ------------------------------------------------------------ objective
@dataclass(frozen=True)
class Objective:
    """The tuning's cost of one run (lower is better; see the module docstring).

    Parameters
    ----------
    error_scale : float
        The RMS error that costs 1, rad (> 0, default 0.01).
    torque_weight : float
        Weight of the RMS torque divided by the torque limit (>= 0, default 0.1).
    chatter_weight : float
        Weight of the torques' total variation per second divided by
        ``chatter_scale`` (>= 0, default 0.1).
    chatter_scale : float
        N m/s (> 0, default 1e4).
    fall_penalty : float
        Cost of a fall, added to the fraction of the required steps missed
        (> 0, default 100).
    """

    error_scale: float = 0.01
    torque_weight: float = 0.1
    chatter_weight: float = 0.1
    chatter_scale: float = 1e4
    fall_penalty: float = 100.0

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(
            self,
            "error_scale",
            number("Objective.error_scale", self.error_scale, lo=0.0, lo_open=True),
        )
        s(self, "torque_weight", number("Objective.torque_weight", self.torque_weight, lo=0.0))
        s(self, "chatter_weight", number("Objective.chatter_weight", self.chatter_weight, lo=0.0))
        s(
            self,
            "chatter_scale",
            number("Objective.chatter_scale", self.chatter_scale, lo=0.0, lo_open=True),
        )
        s(
            self,
            "fall_penalty",
            number("Objective.fall_penalty", self.fall_penalty, lo=0.0, lo_open=True),
        )

    def cost(self, row: Mapping[str, Any], steps: int, torque_limit: float) -> float:
        """The cost of one run from its metrics row (see :func:`run_cases`)."""
        if not row["walked"]:
            return self.fall_penalty + 1.0 - min(row["steps"], steps) / steps
        err = row["rms_error"] / self.error_scale
        u = self.torque_weight * row["rms_torque"] / torque_limit
        c = self.chatter_weight * row["chattering"] / self.chatter_scale
        return float(err + u + c)


# ------------------------------------------------------------- families
@dataclass(frozen=True)
class Gain:
    """One tuned quantity: a name and a box, searched in log coordinates."""

    name: str
    low: float
    high: float

    def __post_init__(self) -> None:
        lo = number(f"Gain({self.name}).low", self.low, lo=0.0, lo_open=True)
        hi = number(f"Gain({self.name}).high", self.high, lo=0.0, lo_open=True)
        if not lo < hi:
            raise ValueError(f"Gain({self.name}): need low < high, got {lo}, {hi}")

    def value(self, unit: float) -> float:
        """The gain at ``unit`` in [0, 1] of the log box."""
        u = min(max(float(unit), 0.0), 1.0)
        return float(math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low))))

    def unit(self, value: float) -> float:
        """Inverse of :meth:`value`."""
        return (math.log(value) - math.log(self.low)) / (math.log(self.high) - math.log(self.low))


@dataclass(frozen=True)
class Context:
    """What a family's builder knows: the sample time and the measured bound."""

    sample_time: float
    bound: tuple[float, ...]

    @property
    def layer_gain_max(self) -> float:
        """The largest in-layer gain the tuning allows: 0.9 x ``2 / T_s``, 1/s."""
        return 0.9 * 2.0 / self.sample_time


@dataclass(frozen=True)
class Family:
    """A controller family: its tuned gains and how a gain set becomes a controller."""

    name: str
    gains: tuple[Gain, ...]
    build: Callable[[Mapping[str, float], Context], Controller]
    description: str = ""


def _pd(g: Mapping[str, float], c: Context) -> Controller:
    return PD(kp=g["kp"], kd=g["kd"], sample_time=c.sample_time)


def _ct(g: Mapping[str, float], c: Context) -> Controller:
    kp = g["kp"]
    return ComputedTorque(kp=kp, kd=2.0 * g["zeta"] * math.sqrt(kp), sample_time=c.sample_time)


def _smc(g: Mapping[str, float], c: Context) -> Controller:
    rho = g["c"] * np.asarray(c.bound, float)
    phi = float(rho.max()) / (g["layer_gain"] * c.layer_gain_max)
    return SlidingMode(alpha=g["alpha"], rho=rho, phi=phi, sample_time=c.sample_time)


def _asmc(g: Mapping[str, float], c: Context, rnn: bool = False) -> Controller:
    phi = g["phi"]
    comp = None
    if rnn:
        comp = RecurrentRBF(k_w=g["k_w"], delay=c.sample_time)
    bound_max = g["layer_gain"] * c.layer_gain_max * phi
    return AdaptiveSlidingMode(
        alpha=g["alpha"],
        phi=phi,
        k_bound=g["k_bound"],
        bound0=min(1.0, 0.5 * bound_max),
        bound_max=bound_max,
        compensator=comp,
        sample_time=c.sample_time,
    )


#: The adaptive sliding-mode laws' tuned gains.
_ASMC_GAINS = (
    Gain("alpha", 5.0, 300.0),
    Gain("phi", 0.01, 0.3),
    Gain("k_bound", 10.0, 1e5),
    Gain("layer_gain", 0.02, 1.0),
)

#: The controller families and their tuned gains (boxes in log coordinates).
FAMILIES: dict[str, Family] = {
    "pd": Family(
        "pd",
        (Gain("kp", 10.0, 3e4), Gain("kd", 1.0, 1000.0)),
        _pd,
        "joint-space PD with the gait's feedforward torque",
    ),
    "computed-torque": Family(
        "computed-torque",
        (Gain("kp", 25.0, 2.5e5), Gain("zeta", 0.3, 3.0)),
        _ct,
        "output linearisation, kd = 2 zeta sqrt(kp)",
    ),
    "smc": Family(
        "smc",
        (Gain("alpha", 5.0, 300.0), Gain("c", 1.0, 4.0), Gain("layer_gain", 0.02, 1.0)),
        _smc,
        "rho_i = c max|delta_i| (measured), Phi = max(rho) / (layer_gain 0.9 2/T_s)",
    ),
    "adaptive-smc": Family(
        "adaptive-smc",
        _ASMC_GAINS,
        _asmc,
        "I_max = layer_gain 0.9 (2/T_s) Phi",
    ),
    "adaptive-smc+rnn": Family(
        "adaptive-smc+rnn",
        (*_ASMC_GAINS, Gain("k_w", 100.0, 1e5)),
        lambda g, c: _asmc(g, c, rnn=True),
        "as adaptive-smc, and the network's weight gain k_w",
    ),
}


def as_published(sample_time: float | None = 1e-3) -> dict[str, Controller]:
    """The paper's own settings, where it gives them, and the defaults elsewhere.

    The paper sets the error bound to 1 and the boundary layer to 0.01
    (``rho = 1``, ``Phi = 0.01``; the adaptive bound starts at 1); it gives no
    adaptive bound's ceiling, so ``I_max`` is the largest the sampled loop
    allows (0.9 x ``2 Phi / T_s``). PD and computed torque are not in the
    paper: their defaults are used.
    """
    ts = 1e-3 if sample_time is None else sample_time
    i_max = 0.9 * 2.0 * 0.01 / ts
    delay = ts
    return {
        "pd": PD(sample_time=sample_time),
        "computed-torque": ComputedTorque(sample_time=sample_time),
        "smc": SlidingMode(rho=1.0, phi=0.01, sample_time=sample_time),
        "adaptive-smc": AdaptiveSlidingMode(
            phi=0.01, bound0=1.0, bound_max=i_max, sample_time=sample_time
        ),
        "adaptive-smc+rnn": AdaptiveSlidingMode(
            phi=0.01,
            bound0=1.0,
            bound_max=i_max,
            compensator=RecurrentRBF(delay=delay),
            sample_time=sample_time,
        ),
    }


# ------------------------------------------------------------- protocol
@dataclass(frozen=True)
class Protocol:
    """The tuning protocol's settings (the same for every controller).

    Parameters
    ----------
    budget : int
        Objective evaluations per controller (>= 4, default 40); each runs
        every training case.
    sobol_fraction : float
        Share of the budget spent on the Sobol sample (in (0, 1], default 0.5).
    seed : int
        Seed of the scrambled Sobol sample (>= 0).
    steps : int
        Steps each training run must walk (>= 1, default 12).
    event_time : float
        Onset of the training cases' events, s (default 2.0).
    sample_time : float
        The controllers' sample period, s (default 1e-3).
    torque_limit : float
        The plant's actuator limit, N m (> 0, default 150: the five-link
        gait's bound).
    noise_q, noise_dq : float
        Standard deviations of the sensors' white noise in the training runs,
        rad and rad/s (>= 0; defaults 2e-4 and 2e-3: a 15-bit encoder's
        resolution, and a filtered velocity). Without any noise the objective
        rewards ever higher gains, which no real robot could use.
    objective : Objective
    """

    budget: int = 40
    sobol_fraction: float = 0.5
    seed: int = 0
    steps: int = 12
    event_time: float = 2.0
    sample_time: float = 1e-3
    torque_limit: float = 150.0
    noise_q: float = 2e-4
    noise_dq: float = 2e-3
    objective: Objective = field(default_factory=Objective)

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "budget", integer("Protocol.budget", self.budget, lo=4))
        s(
            self,
            "sobol_fraction",
            number("Protocol.sobol_fraction", self.sobol_fraction, lo=0.0, hi=1.0, lo_open=True),
        )
        s(self, "seed", integer("Protocol.seed", self.seed, lo=0))
        s(self, "steps", integer("Protocol.steps", self.steps, lo=1))
        s(self, "event_time", number("Protocol.event_time", self.event_time, lo=0.0, lo_open=True))
        s(
            self,
            "sample_time",
            number("Protocol.sample_time", self.sample_time, lo=0.0, lo_open=True),
        )
        s(
            self,
            "torque_limit",
            number("Protocol.torque_limit", self.torque_limit, lo=0.0, lo_open=True),
        )
        s(self, "noise_q", number("Protocol.noise_q", self.noise_q, lo=0.0))
        s(self, "noise_dq", number("Protocol.noise_dq", self.noise_dq, lo=0.0))
        if not isinstance(self.objective, Objective):
            raise TypeError(
                f"Protocol.objective: expected an Objective, got {type(self.objective).__name__}"
            )

    def plant(self, held_out: bool = True) -> Any:
        """The plant of the runs: the torque limit and the sensors' noise.

        The training runs and the held-out runs draw their noise from
        different seeds (``seed + 1`` and ``seed + 1001``).
        """
        from ..sim.plant import Plant

        return Plant(
            torque_limit=self.torque_limit,
            noise_q=self.noise_q,
            noise_dq=self.noise_dq,
            seed=self.seed + (1001 if held_out else 1),
        )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Protocol:
        d = dict(d)
        obj = d.pop("objective", {})
        if not isinstance(obj, Mapping):
            raise ValueError("protocol.objective: expected a table")
        return cls(**d, objective=Objective(**obj))


# ---------------------------------------------------------------- runs
def _t_final(case: Case, steps: int, gait: Any) -> float:
    start = case.event_time if math.isfinite(case.event_time) else 0.0
    return start + 3.0 * steps * max(float(gait.duration), 0.1)


def run_cases(
    model: Any,
    gait: Any,
    items: Sequence[tuple[Controller, Case]],
    *,
    steps: int,
    plant: Any = None,
    h: float = 1e-3,
    keep: bool = False,
    progress: Progress = False,
) -> list[dict[str, Any]]:
    """Run ``(controller, case)`` pairs and return one metrics row per pair.

    Each run ends after ``steps`` steps or a fall. A row holds the metrics of
    :func:`gaitopt.sim.metrics.tracking_metrics` (from the case's event),
    ``rms_error`` (the RMS of ``||y||`` over the whole run), ``status`` and
    ``message``, and the run itself under ``"run"`` when ``keep``. The runs
    go through the batched runner :func:`~gaitopt.sim.batch.rollouts` (each
    equal to a :func:`~gaitopt.simulate` call), whose ``progress`` lines (runs
    done) go where ``progress`` says (:mod:`gaitopt._util.progress`). A case's own
    plant options (sensing) replace ``plant``'s, whose torque limit they keep.

    A gait of several contact domains (``gait.domains``: seven_link's flat
    foot) walks them, so its runs go one by one through
    :func:`~gaitopt.simulate` (the batched runner has no contact domains),
    tracking :func:`experiment_reference`: the joint-space outputs in a fully
    actuated domain.
    """
    from ..sim.batch import Rollout, rollouts
    from ..sim.settings import SimSettings

    if gait_hybrid(gait) is not None:
        return _run_serial(
            model, gait, items, steps=steps, plant=plant, h=h, keep=keep, say=progress
        )
    runs = []
    for k, (controller, case) in enumerate(items):
        sc = case.scenario
        p = _combine(plant, getattr(sc, "plant", None))
        runs.append(
            Rollout(
                controller,
                t_final=_t_final(case, steps, gait),
                disturbances=tuple(sc.disturbances),
                faults=tuple(sc.faults),
                max_steps=steps,
                label={"index": k, "event_time": case.event_time, "required": steps},
                plant=p,
            )
        )
    res = rollouts(
        model,
        gait,
        runs,
        settings=SimSettings(h=h),
        metrics=functools.partial(_case_metrics, model=model),
        keep=keep,
        progress=progress,
    )
    drop = ("index", "event_time", "required")
    rows = [{k: v for k, v in r.items() if k not in drop} for r in res.rows]
    if keep:
        for row, run in zip(rows, res.results or ()):
            row["run"] = run
    return rows


def _case_metrics(run: Any, model: Any) -> dict[str, Any]:
    """The metrics of a run of :func:`run_cases` (its label holds the case's event)."""
    label = run.info["label"]
    return _run_metrics(run, model, label["event_time"], label["required"])


def _run_metrics(run: Any, model: Any, event_time: float, required: int) -> dict[str, Any]:
    """:func:`~gaitopt.sim.metrics.tracking_metrics` from ``event_time``, and ``rms_error``."""
    from ..sim.metrics import tracking_metrics

    m = tracking_metrics(run, model, event_time=event_time, steps_required=required)
    m["rms_error"] = _rms_all(run)
    return m


def experiment_reference(model: Any, gait: Any) -> Any:
    """What the experiments' controllers track on ``gait``.

    A gait of several contact domains: its time reference with joint-space
    outputs (``TimeReference(model, gait, outputs="joint")``), so that in a
    fully actuated domain (a flat foot) the laws are the joint-space ones,
    ``u = g^-1 [...]`` with ``y = S (q - q_d)`` (:mod:`gaitopt.controllers.joint_space`);
    a point-foot gait: the gait itself (its default reference).
    """
    if gait_hybrid(gait) is None:
        return gait
    from ..sim.reference import TimeReference

    return TimeReference(model, gait, outputs="joint")


def unsupported(gait: Any, scenario: Scenario) -> str:
    """Why ``scenario`` cannot run on ``gait`` ("" when it can).

    The simulation of a gait of several contact domains takes the disturbances
    that name their forces at points
    (:class:`~gaitopt.sim.disturbances.PointForces`: joint torques and pushes,
    whose points' Jacobians it takes about each domain's anchor); another one
    is not run, with the reason of
    :func:`~gaitopt.sim.disturbances.unsupported_on_domains`.
    """
    if gait_hybrid(gait) is None:
        return ""
    for d in scenario.disturbances:
        why = unsupported_on_domains(d)
        if why:
            return f"{scenario.name}: not run, {why}"
    return ""


def runnable(gait: Any, cases: Sequence[Case]) -> tuple[tuple[Case, ...], dict[str, str]]:
    """The cases that run on ``gait``, and why each other one does not (:func:`unsupported`)."""
    keep, skipped = [], {}
    for case in cases:
        why = unsupported(gait, case.scenario)
        if why:
            skipped[case.name] = why
        else:
            keep.append(case)
    return tuple(keep), skipped


def _run_serial(
    model: Any,
    gait: Any,
    items: Sequence[tuple[Controller, Case]],
    *,
    steps: int,
    plant: Any,
    h: float,
    keep: bool,
    say: Progress,
) -> list[dict[str, Any]]:
    """:func:`run_cases` one :func:`~gaitopt.simulate` call at a time (a gait of domains)."""
    from ..sim.simulation import simulate

    sink = line_sink(say)
    reference = experiment_reference(model, gait)
    rows = []
    every = max(1, len(items) // 20)
    t0 = time.perf_counter()
    for k, (controller, case) in enumerate(items):
        sc = case.scenario
        run = simulate(
            model,
            controller,
            reference,
            t_final=_t_final(case, steps, gait),
            h=h,
            max_steps=steps,
            disturbances=tuple(sc.disturbances),
            faults=tuple(sc.faults),
            plant=_combine(plant, getattr(sc, "plant", None)),
        )
        row: dict[str, Any] = {"status": run.status, "message": run.message}
        row.update(_run_metrics(run, model, case.event_time, steps))
        if keep:
            row["run"] = run
        rows.append(row)
        if sink is not None and ((k + 1) % every == 0 or k + 1 == len(items)):
            wall = time.perf_counter() - t0
            sink(f"runs: {k + 1}/{len(items)} runs, {(k + 1) / wall:.2f} runs/s")
    return rows


def _combine(base: Any, extra: Any) -> Any:
    if extra is None:
        return base
    if base is None:
        return extra
    return replace(extra, torque_limit=base.torque_limit)


def _rms_all(run: Any) -> float:
    """The RMS of ``||y||`` (at the true state) over the whole run."""
    from ..sim.metrics import time_rms, tracking_error

    y = tracking_error(run)
    if y is None:
        return math.nan
    return time_rms(run.t, np.linalg.norm(y, axis=0), np.asarray(run.events["t"], float))


def uncertainty_bound(
    model: Any, gait: Any, protocol: Protocol | None = None, cases: Sequence[Case] | None = None
) -> np.ndarray:
    """The measured uncertainty bound of each output, rad/s^2.

    The largest ``|delta_i(t)|`` (the true uncertainty of the outputs'
    acceleration that the loop records) over the training runs under the
    default computed-torque controller, after each case's event (over the
    whole run when it fell before the event). Eq. 13 of the paper needs ``rho
    >= ||delta||`` for the sliding condition.
    """
    protocol = Protocol() if protocol is None else protocol
    cases = training_cases(protocol.event_time) if cases is None else tuple(cases)
    cases, skipped = runnable(gait, cases)
    if not cases:
        raise ValueError(
            f"cases: none of the cases runs on this gait ({'; '.join(skipped.values())})"
        )
    ct = ComputedTorque(sample_time=protocol.sample_time)
    rows = run_cases(
        model,
        gait,
        [(ct, c) for c in cases],
        steps=protocol.steps,
        plant=protocol.plant(held_out=False),
        keep=True,
    )
    peak = np.zeros(model.nu)
    for row, case in zip(rows, cases):
        run = row["run"]
        after = run.t >= case.event_time
        if not after.any():
            # The run fell before the event: its whole run is all there is to measure.
            after = np.ones(run.t.size, bool)
        d = np.abs(np.atleast_2d(run.signals["delta"])[:, after])
        if d.size:
            peak = np.maximum(peak, d.max(axis=1))
    return peak


# --------------------------------------------------------------- tuning
@dataclass
class TuningResult:
    """The outcome of tuning one controller family.

    Attributes
    ----------
    family : str
    status : str
        ``"tuned"`` (the best gain set walks every training case) or
        ``"no_walking_gains"`` (none of the budget's gain sets did).
    message : str
    gains : dict
        The best gain set.
    cost : float
        Its objective.
    evaluations : int
        Objective evaluations spent (the protocol's budget).
    history : list of (dict, float)
        Every evaluated gain set and its cost, in order.
    training : list of dict
        The best gain set's metrics on each training case.
    """

    family: str
    status: str
    message: str
    gains: dict[str, float]
    cost: float
    evaluations: int
    history: list[tuple[dict[str, float], float]] = field(default_factory=list)
    training: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class Tuning:
    """The tuned gains of every family, with the protocol and the measured bound."""

    results: dict[str, TuningResult]
    protocol: Protocol
    bound: tuple[float, ...]
    model_hash: str
    gait: dict[str, float]
    wall: float = 0.0

    def context(self) -> Context:
        return Context(self.protocol.sample_time, self.bound)

    def controllers(self, sample_time: float | None = None) -> dict[str, Controller]:
        """The tuned controllers, by family name.

        They run at the protocol's sample time; another ``sample_time`` (s)
        is refused, since the gains (and the in-layer gains' limit ``2 /
        T_s``) were tuned for that one.
        """
        if sample_time is not None and sample_time != self.protocol.sample_time:
            raise ValueError(
                f"sample_time: the gains were tuned at {self.protocol.sample_time} s, got "
                f"{sample_time}; re-tune at that sample time (gaitopt experiment tune)"
            )
        ctx = self.context()
        return {n: FAMILIES[n].build(r.gains, ctx) for n, r in self.results.items()}

    def table(self) -> str:
        """The tuned gains and costs as a table."""
        rows = []
        for name, r in self.results.items():
            gains = ", ".join(f"{k} = {v:.4g}" for k, v in r.gains.items())
            walked = sum(bool(t["walked"]) for t in r.training)
            rows.append([name, r.status, gains, r.cost, f"{walked}/{len(r.training)}"])
        return format_table(
            ["controller", "status", "gains", "cost", "training walked"],
            rows,
            [None, None, None, ".4g", None],
            title=(
                f"Tuned gains ({self.protocol.budget} evaluations each, measured bound "
                f"max|delta| = {', '.join(f'{b:.1f}' for b in self.bound)} rad/s^2)"
            ),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": "gaitopt.tuning",
            "version": PROTOCOL_VERSION,
            "protocol": self.protocol.to_dict(),
            "bound": list(self.bound),
            "model_hash": self.model_hash,
            "gait": dict(self.gait),
            "wall": self.wall,
            "results": {
                n: {
                    "status": r.status,
                    "message": r.message,
                    "gains": r.gains,
                    "cost": r.cost,
                    "evaluations": r.evaluations,
                    "history": [[g, c] for g, c in r.history],
                    "training": [
                        {k: v for k, v in t.items() if k != "run" and _jsonable(v)}
                        for t in r.training
                    ],
                }
                for n, r in self.results.items()
            },
        }

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the tuning as JSON (atomically; schema ``gaitopt.tuning`` version 1)."""
        path = Path(path)
        write_text(path, json.dumps(_finite(self.to_dict()), indent=1, sort_keys=True) + "\n")
        return path


def _jsonable(v: Any) -> bool:
    return isinstance(v, (bool, int, float, str)) or v is None


def _finite(obj: Any) -> Any:
    """JSON has no inf or NaN: write them as strings."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    if isinstance(obj, (np.floating, np.integer)):
        return _finite(obj.item())
    return obj


def _number(where: str, v: Any) -> float:
    if isinstance(v, str) and v in ("inf", "-inf", "nan"):
        return float(v)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{where}: expected a number, got {v!r}")
    return float(v)


def load_tuning(path: str | os.PathLike[str]) -> Tuning:
    """Read a tuning written by :meth:`Tuning.save` (plain JSON; validated)."""
    path = Path(path)
    if path.exists() and not path.is_file():
        raise ValueError(f"{path}: is not a regular file, expected a tuning (JSON) file")
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read the tuning file: {exc}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON ({exc})") from None
    except RecursionError:
        raise ValueError(f"{path}: not JSON (nested too deeply)") from None
    if not isinstance(d, dict) or d.get("format") != "gaitopt.tuning":
        raise ValueError(f"{path}: not a gaitopt.tuning file")
    if d.get("version") != PROTOCOL_VERSION:
        raise ValueError(
            f"{path}: version {d.get('version')!r}; this gaitopt reads version {PROTOCOL_VERSION}"
        )
    try:
        protocol = Protocol.from_dict(d["protocol"])
        bound = tuple(_number(f"{path}: bound", b) for b in d["bound"])
        results = {}
        for name, r in d["results"].items():
            if name not in FAMILIES:
                raise ValueError(f"{path}: results: unknown controller family {name!r}")
            fam = FAMILIES[name]
            gains = {
                k: _number(f"{path}: results.{name}.gains.{k}", v) for k, v in r["gains"].items()
            }
            if set(gains) != {g.name for g in fam.gains}:
                raise ValueError(
                    f"{path}: results.{name}.gains: expected {[g.name for g in fam.gains]}, "
                    f"got {sorted(gains)}"
                )
            if r["status"] not in ("tuned", "no_walking_gains"):
                raise ValueError(
                    f"{path}: results.{name}.status: must be 'tuned' or 'no_walking_gains', "
                    f"got {r['status']!r}"
                )
            if not isinstance(r["message"], str):
                raise ValueError(f"{path}: results.{name}.message: must be a string")
            evaluations = r["evaluations"]
            if isinstance(evaluations, bool) or not isinstance(evaluations, int) or evaluations < 0:
                raise ValueError(
                    f"{path}: results.{name}.evaluations: must be an integer >= 0, "
                    f"got {evaluations!r}"
                )
            results[name] = TuningResult(
                family=name,
                status=r["status"],
                message=r["message"],
                gains=gains,
                cost=_number(f"{path}: results.{name}.cost", r["cost"]),
                evaluations=evaluations,
                history=[(dict(g), _number(f"{path}: history", c)) for g, c in r["history"]],
                training=list(r.get("training", [])),
            )
        order = [n for n in FAMILIES if n in results]
        return Tuning(
            results={n: results[n] for n in order},
            protocol=protocol,
            bound=bound,
            model_hash=str(d["model_hash"]),
            gait={k: _number(f"{path}: gait.{k}", v) for k, v in d["gait"].items()},
            wall=_number(f"{path}: wall", d.get("wall", 0.0)),
        )
    except (KeyError, TypeError, AttributeError, RecursionError) as exc:
        raise ValueError(f"{path}: malformed tuning file ({type(exc).__name__}: {exc})") from None


#: The tuning shipped with the package: five_link, :func:`paper_gait`, the
#: default :class:`Protocol` (``gaitopt experiment tune --out`` rewrites it).
SHIPPED = Path(__file__).parent / "data" / "five_link_tuning.json"


def tuning_mismatch(tuning: Tuning, model: Any, gait: Any) -> str:
    """Why ``tuning`` was not made for ``model`` and ``gait`` ("" if it was)."""
    if tuning.model_hash != model.hash:
        return f"tuned for model {tuning.model_hash}, not for this model ({model.hash})"
    fp = gait_fingerprint(gait)
    for k, v in fp.items():
        if not math.isclose(tuning.gait.get(k, math.nan), v, rel_tol=1e-6, abs_tol=1e-9):
            return (
                f"tuned for a gait with {k} = {tuning.gait.get(k)}, this gait has {v:.6g}; "
                "re-tune for it (gaitopt experiment tune --gait FILE)"
            )
    return ""


def default_tuning(model: Any, gait: Any, progress: Progress = False) -> Tuning:
    """The shipped tuning when it was made for ``model`` and ``gait``, else a fresh one.

    A fresh tuning runs :func:`tune` with the default protocol (about a
    minute on two cores) and says so through ``progress``.
    """
    say = line_sink(progress)
    if SHIPPED.is_file():
        shipped = load_tuning(SHIPPED)
        problem = tuning_mismatch(shipped, model, gait)
        if not problem:
            return shipped
        if say is not None:
            say(f"the shipped tuning does not fit ({problem}): tuning afresh")
    return tune(model, gait, progress=progress)


def gait_fingerprint(gait: Any) -> dict[str, float]:
    """The gait's step length, duration and speed (what a tuning was made for)."""
    return {k: float(gait.metrics[k]) for k in ("step_length", "duration", "speed")}


def tune(
    model: Any,
    gait: Any,
    families: Sequence[str] | None = None,
    protocol: Protocol | None = None,
    cases: Sequence[Case] | None = None,
    progress: Progress = False,
) -> Tuning:
    """Tune every family by the same protocol (see the module docstring).

    Parameters
    ----------
    model, gait
        The robot and the gait the controllers track.
    families : sequence of str, optional
        Names of :data:`FAMILIES` (default: all).
    protocol : Protocol, optional
    cases : sequence of Case, optional
        The training cases (default :func:`training_cases` at the protocol's
        event time).
    progress : bool or callable
        Progress lines (:mod:`gaitopt._util.progress`).
    """
    say = line_sink(progress)
    protocol = Protocol() if protocol is None else protocol
    if not isinstance(protocol, Protocol):
        raise TypeError(f"protocol: expected a Protocol, got {type(protocol).__name__}")
    names = list(FAMILIES) if families is None else list(families)
    for n in names:
        if n not in FAMILIES:
            raise ValueError(f"families: unknown family {n!r}; known: {', '.join(FAMILIES)}")
    cases = training_cases(protocol.event_time) if cases is None else tuple(cases)
    cases, skipped = runnable(gait, cases)
    if say is not None:
        for why in skipped.values():
            say(f"training case {why}")
    if not cases:
        raise ValueError("cases: none of the training cases runs on this gait")
    t0 = time.perf_counter()
    if say is not None:
        say("measuring the uncertainty bound on the training cases")
    bound = tuple(float(b) for b in uncertainty_bound(model, gait, protocol, cases))
    ctx = Context(protocol.sample_time, bound)
    plant = protocol.plant(held_out=False)
    steps = protocol.steps
    obj = protocol.objective

    def evaluate_all(family: Family, units: list[np.ndarray]) -> list[tuple[float, list]]:
        items = []
        for u in units:
            g = {gain.name: gain.value(x) for gain, x in zip(family.gains, u)}
            c = family.build(g, ctx)
            items += [(c, case) for case in cases]
        rows = run_cases(model, gait, items, steps=steps, plant=plant)
        out = []
        for i in range(len(units)):
            rs = rows[i * len(cases) : (i + 1) * len(cases)]
            cost = float(np.mean([obj.cost(r, steps, protocol.torque_limit) for r in rs]))
            out.append((cost, rs))
        return out

    results = {}
    for name in names:
        results[name] = _tune_family(FAMILIES[name], protocol, evaluate_all, say)
    return Tuning(
        results=results,
        protocol=protocol,
        bound=bound,
        model_hash=model.hash,
        gait=gait_fingerprint(gait),
        wall=time.perf_counter() - t0,
    )


def _tune_family(
    fam: Family,
    protocol: Protocol,
    evaluate_all: Callable[[Family, list[np.ndarray]], list[tuple[float, list]]],
    say: Callable[[str], None] | None,
) -> TuningResult:
    """Sobol sample, then Nelder-Mead from the best, within the protocol's budget."""
    from scipy.optimize import minimize
    from scipy.stats import qmc

    name = fam.name
    d = len(fam.gains)
    # A power of two keeps the Sobol sample balanced.
    n_sobol = 2 ** max(1, int(math.log2(max(2.0, protocol.sobol_fraction * protocol.budget))))
    n_sobol = min(n_sobol, protocol.budget)
    sampler = qmc.Sobol(d, scramble=True, seed=protocol.seed)
    pts = sampler.random(n_sobol)
    history: list[tuple[dict[str, float], float]] = []
    best: tuple[float, np.ndarray, list] = (math.inf, pts[0], [])
    if say is not None:
        say(f"{name}: {n_sobol} Sobol gain sets")
    for u, (cost, rs) in zip(pts, evaluate_all(fam, list(pts))):
        history.append(({g.name: g.value(x) for g, x in zip(fam.gains, u)}, cost))
        if cost < best[0]:
            best = (cost, u, rs)
    left = protocol.budget - n_sobol
    if left > 0:
        if say is not None:
            say(f"{name}: Nelder-Mead, {left} evaluations")
        spent = [0]

        def f(u: np.ndarray) -> float:
            nonlocal best
            if spent[0] >= left:
                return best[0] + 1.0  # the budget is spent: no more runs
            spent[0] += 1
            u = np.clip(u, 0.0, 1.0)
            cost, rs = evaluate_all(fam, [u])[0]
            history.append(({g.name: g.value(x) for g, x in zip(fam.gains, u)}, cost))
            if cost < best[0]:
                best = (cost, u.copy(), rs)
            return cost

        minimize(
            f,
            best[1],
            method="Nelder-Mead",
            options={
                "maxfev": left,
                "initial_simplex": _simplex(best[1], 0.15),
                "xatol": 1e-3,
                "fatol": 1e-4,
            },
        )
    cost, u, rs = best
    gains = {g.name: g.value(x) for g, x in zip(fam.gains, u)}
    walks = bool(rs) and all(r["walked"] for r in rs)
    status = "tuned" if walks else "no_walking_gains"
    msg = (
        f"the best of {len(history)} gain sets walks every training case"
        if walks
        else f"none of {len(history)} gain sets walks every training case"
    )
    if say is not None:
        say(f"{name}: cost {cost:.4g} ({status})")
    return TuningResult(
        family=name,
        status=status,
        message=msg,
        gains=gains,
        cost=cost,
        evaluations=len(history),
        history=history,
        training=[{k: v for k, v in r.items() if k != "run"} for r in rs],
    )


def _simplex(x0: np.ndarray, step: float) -> np.ndarray:
    """A Nelder-Mead start simplex around ``x0`` inside the unit box."""
    d = x0.size
    out = [x0.copy()]
    for i in range(d):
        x = x0.copy()
        x[i] = x[i] + step if x[i] + step <= 1.0 else x[i] - step
        out.append(x)
    return np.array(out)


# --------------------------------------------------------------- ablation
def ablation_controllers(
    model: Any, gait: Any, tuning: Tuning, case: Case | None = None
) -> tuple[dict[str, Controller], dict[str, float]]:
    """The tuned network and what it is compared with, with the matching numbers.

    ``network``
        the tuned adaptive SMC + RNN;
    ``integrator of s``
        the same adaptive SMC with the network replaced by one fixed field
        (``Phi = 1``: error inputs, the widest width, nothing but the
        weights adapting), that is a leaky integrator of ``s``, ``dW/dt =
        k (s - leak W)``, whose gain ``k`` equals the network's effective gain
        ``k_w mean ||Phi||^2`` (since ``d(delta_hat)/dt = Phi' dW/dt = k_w
        ||Phi||^2 s`` when the fields move slowly) and whose leak rate equals
        the network's;
    ``matched computed torque``
        computed torque whose closed-loop poles are the sliding-mode law's
        in-layer ones, ``-alpha`` and ``-K`` with ``K = mean(I_hat) / Phi``:
        ``kp = alpha K``, ``kd = alpha + K``.

    The numbers are measured on one run of the tuned network (``case``,
    default the first held-out fault).
    """
    from ..sim.metrics import tracking_error

    tuned = tuning.controllers()
    net = tuned["adaptive-smc+rnn"]
    comp = net.compensator  # type: ignore[attr-defined]
    if case is None:
        case = next(c for c in held_out_cases() if c.group == "fault")
    p = tuning.protocol
    run = run_cases(model, gait, [(net, case)], steps=p.steps, plant=p.plant(), keep=True)[0]
    sim = run["run"]
    if "signal_phi" not in sim.signals or tracking_error(sim) is None:
        raise ValueError("ablation: the network's run records no fields (signal phi)")
    phi2 = float(np.mean(np.sum(np.asarray(sim.signals["signal_phi"]) ** 2, axis=0)))
    k_eff = comp.k_w * phi2
    leak = comp.leak * comp.k_w / k_eff
    bound = float(np.mean(np.asarray(sim.signals["signal_bound"])))
    layer = float(net.phi)  # type: ignore[attr-defined]
    K = bound / layer
    alpha = float(np.mean(net.alpha))  # type: ignore[attr-defined]
    integrator = RecurrentRBF(
        n_fields=1,
        inputs="error",
        width=comp.sigma_bounds[1],
        adapt_fields=False,
        k_w=k_eff,
        leak=leak,
        w_max=comp.w_max,
        delay=comp.delay,
        sigma_bounds=comp.sigma_bounds,
    )
    fixed = replace_compensator(net, integrator)
    ct = ComputedTorque(kp=alpha * K, kd=alpha + K, sample_time=p.sample_time)
    numbers = {
        "mean_phi_squared": phi2,
        "k_effective": k_eff,
        "leak": leak,
        "mean_bound": bound,
        "layer_gain": K,
        "alpha": alpha,
        "kp": alpha * K,
        "kd": alpha + K,
    }
    return {"network": net, "integrator of s": fixed, "matched computed torque": ct}, numbers


def replace_compensator(controller: Any, compensator: RecurrentRBF | None) -> Controller:
    """A copy of an :class:`AdaptiveSlidingMode` with another compensator."""
    if not isinstance(controller, AdaptiveSlidingMode):
        raise TypeError(f"controller: expected an AdaptiveSlidingMode, got {controller!r}")
    out = copy.copy(controller)
    out.compensator = compensator
    out.name = "adaptive-smc" if compensator is None else "adaptive-smc+rnn"
    return out


def learning_report(
    model: Any,
    gait: Any,
    tuning: Tuning,
    cases: Sequence[Case] | None = None,
    settle: float = 3.0,
) -> list[dict[str, Any]]:
    """What the tuned network learned: ``delta_hat`` against the true ``delta``.

    For each case (default: the held-out faults and mismatches, where the
    uncertainty depends on the state), the correlation and the fraction of
    the variance of ``delta`` explained
    (:func:`gaitopt.sim.metrics.learning_metrics`) from ``settle`` s after
    the event to the end of the run, over all samples and without the first
    50 ms of every step.
    """
    from ..sim.metrics import learning_metrics

    if cases is None:
        cases = [c for c in held_out_cases() if c.group in ("fault", "mismatch")]
    net = tuning.controllers()["adaptive-smc+rnn"]
    p = tuning.protocol
    rows = run_cases(model, gait, [(net, c) for c in cases], steps=20, plant=p.plant(), keep=True)
    out = []
    for case, r in zip(cases, rows):
        sim = r["run"]
        start = max(case.event_time, 0.0) + settle
        if not r["walked"] or sim.t[-1] <= start:
            out.append({"case": case.name, "walked": r["walked"]})
            continue
        a = learning_metrics(sim, after=start)
        b = learning_metrics(sim, after=start, skip_after_impact=0.05)
        out.append(
            {
                "case": case.name,
                "walked": True,
                "correlation": a["correlation_pooled"],
                "explained": a["explained_pooled"],
                "correlation_outside_impacts": b["correlation_pooled"],
                "explained_outside_impacts": b["explained_pooled"],
                "rms_delta": float(np.sqrt(np.mean(np.square(a["rms_delta"])))),
            }
        )
    return out
