"""Disturbances and faults for closed-loop simulation (plain, validated data).

Disturbances add generalised forces to the plant's equations of motion:

:class:`JointTorque`
    torques on actuated joints, ``tau_d(t) = amplitude * exp(-decay * t)``
    (``t`` is the time since the start of the run, as in the paper's
    ``exp(-0.1 t)``) while ``start <= t < stop``; they enter like the motor
    torques, ``B (u + tau_d)``.
:class:`PushForce`
    a Cartesian force ``(Fx, Fy)`` (N, world frame) at a named point of the
    model for ``start <= t < start + duration``; it enters as ``J_p(q)^T F``,
    ``J_p`` the point's Jacobian relative to the pinned contact (the point foot
    ``feet[0]``, or the anchor of the current contact domain, see below).

Every disturbance follows one protocol, :class:`Disturbance`: it checks
itself against a model, packs its numbers into a flat list (inputs of the
compiled loop), builds its symbolic generalised force from those numbers,
and names its breakpoints (times where it switches, for the adaptive
integrator) and its structure (what the generated code depends on). A new
kind of disturbance is one class written against that protocol; the closed
loop and the simulator need no change.

A run of a hybrid gait of several contact domains pins another point in each
domain (the domain's anchor, e.g. a heel or a toe): a point's velocity is then
``(J_P - J_A) dq``, ``A`` the anchor, not ``J_P dq``. A disturbance acts there
if it also follows :class:`PointForces`: it names its Cartesian forces by
point (:meth:`PointForces.point_forces`), and in each domain the closed loop
applies ``sum_P (J_P - J_A)^T F_P`` plus the torques ``tau_d`` of its
:meth:`~Disturbance.generalized_force` (whose ``Q`` is the point-foot model's
and is not used there), and takes ``sum_P F_P`` off the anchor's contact
force. Both kinds here do (:class:`JointTorque` names no point force); a
disturbance that does not is refused on such a run, naming why
(:func:`unsupported_on_domains`, the one rule of the closed loop and of the
experiments).

Faults change the plant while the controller keeps its nominal model:

:class:`ParameterFault`
    from ``start`` on, a robot parameter (``model.param_names``, e.g.
    ``"stance_thigh.mass"``) becomes ``scale * nominal + offset``. The named
    link is the one in that role when the fault begins; the fault then
    follows that physical link through the leg relabellings at impacts.

Every number is an input of the compiled closed loop, so changing an
amplitude, a time or a scale does not recompile.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import casadi as ca
import numpy as np

from .._util.validate import WrongType, is_number, number, sequence, show

__all__ = [
    "Disturbance",
    "JointTorque",
    "ParameterFault",
    "PointForces",
    "PushForce",
    "unsupported_on_domains",
]


@runtime_checkable
class Disturbance(Protocol):
    """What the closed loop needs of a disturbance.

    The numbers (times, amplitudes, forces) are packed by :meth:`pack` into
    the compiled loop's ``dist`` input; :meth:`generalized_force` receives
    them back as a symbolic vector, so that one compiled loop serves every
    value. Everything the symbolic expression depends on besides those
    numbers goes into :meth:`structure`.
    """

    def check(self, model: Any) -> None:
        """Raise :class:`ValueError` if the disturbance does not fit ``model``."""
        ...

    def size(self, model: Any) -> int:
        """Length of :meth:`pack` for ``model``."""
        ...

    def pack(self, model: Any) -> list[float]:
        """The disturbance's numbers, inputs of the compiled loop (``size(model)`` of them)."""
        ...

    def generalized_force(
        self, model: Any, q: ca.SX, t: ca.SX, p_plant: ca.SX, data: ca.SX
    ) -> tuple[ca.SX, ca.SX]:
        """Symbolic ``(Q, tau_d)`` at configuration ``q`` and time ``t``.

        Parameters
        ----------
        model : BipedModel
        q : SX (nq,)
            Configuration.
        t : SX
            Time since the start of the run, s.
        p_plant : SX
            The plant's parameters (in the current leg labelling).
        data : SX (size(model),)
            The numbers of :meth:`pack`, as symbols.

        Returns
        -------
        Q : SX (nq,)
            Generalised force not through the actuated inputs (N or N m).
        tau_d : SX (nu,)
            Torque added to the motor torques; it enters as ``B tau_d``.
        """
        ...

    def breakpoints(self) -> tuple[float, ...]:
        """Times (s) where the disturbance switches (may include ``inf``)."""
        ...

    def structure(self) -> str:
        """What the generated code depends on besides the packed numbers."""
        ...


@runtime_checkable
class PointForces(Protocol):
    """What a disturbance needs besides :class:`Disturbance` to act in a contact domain.

    Its generalised force must be ``B tau_d + sum_P J_P(q)^T F_P``: the joint
    torques of :meth:`Disturbance.generalized_force` and the Cartesian forces
    :meth:`point_forces` names. In a domain of a hybrid gait the closed loop
    takes each ``J_P`` relative to the domain's anchor (see the module
    docstring).
    """

    def point_forces(self, model: Any, t: ca.SX, data: ca.SX) -> tuple[tuple[str, ca.SX], ...]:
        """The forces at named points at time ``t``: ``(point, F)`` pairs.

        Parameters
        ----------
        model : BipedModel
        t : SX
            Time since the start of the run, s.
        data : SX (size(model),)
            The numbers of :meth:`Disturbance.pack`, as symbols.

        Returns
        -------
        tuple of (str, SX (2,))
            A point of ``model.point_names`` and its force ``(Fx, Fy)``, N, world
            frame (zero while the disturbance is off); empty for none.
        """
        ...


@dataclass(frozen=True)
class JointTorque:
    """Torques on actuated joints (see the module docstring).

    Parameters
    ----------
    start, stop : float
        Active for ``start <= t < stop``, s (``stop`` may be ``inf``).
    amplitude : float or sequence
        N m, one for all or one per entry of ``joints``.
    decay : float
        Exponential rate, 1/s (>= 0); 0 gives a constant torque.
    joints : sequence of str, optional
        Joint names (``model.input_names``); ``None`` for every actuated joint.
    """

    start: float = 0.0
    stop: float = math.inf
    amplitude: float | tuple[float, ...] = 1.0
    decay: float = 0.0
    joints: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "start", number("JointTorque.start", self.start, lo=0.0))
        s(self, "stop", number("JointTorque.stop", self.stop, allow_inf=True))
        if self.stop <= self.start:
            raise ValueError(f"JointTorque.stop: must be > start = {self.start}, got {self.stop}")
        s(self, "decay", number("JointTorque.decay", self.decay, lo=0.0))
        if is_number(self.amplitude):
            s(self, "amplitude", number("JointTorque.amplitude", self.amplitude))
        else:
            amps = sequence(
                "JointTorque.amplitude",
                self.amplitude,
                what="a number or a list or tuple of numbers (one per joint), N m",
            )
            if not amps:
                raise ValueError("JointTorque.amplitude: must be a number or a non-empty list")
            vals = tuple(number(f"JointTorque.amplitude[{i}]", a) for i, a in enumerate(amps))
            s(self, "amplitude", vals[0] if len(vals) == 1 else vals)
        if self.joints is not None:
            joints = sequence(
                "JointTorque.joints", self.joints, what="a list or tuple of joint names"
            )
            if not joints:
                raise ValueError(
                    "JointTorque.joints: must name at least one joint (or be None for every "
                    "actuated joint), got []"
                )
            for i, j in enumerate(joints):
                if not isinstance(j, str):
                    raise WrongType(f"JointTorque.joints[{i}]: must be a joint name, got {show(j)}")
            n_amp = 1 if isinstance(self.amplitude, float) else len(self.amplitude)
            if n_amp not in (1, len(joints)):
                raise ValueError(
                    f"JointTorque.amplitude: one number or one per joint ({len(joints)}), "
                    f"got {n_amp}"
                )
            s(self, "joints", tuple(joints))

    def torques(self, model: Any) -> np.ndarray:
        """Amplitude per actuated joint (zeros on joints not named)."""
        names = list(model.input_names)
        amp = np.zeros(len(names))
        joints = names if self.joints is None else list(self.joints)
        for j in joints:
            if j not in names:
                raise ValueError(
                    f"JointTorque.joints: unknown actuated joint {j!r}; known: {names}"
                )
        amp_in = np.atleast_1d(np.asarray(self.amplitude, float))
        if amp_in.size not in (1, len(joints)):
            raise ValueError(
                f"JointTorque.amplitude: one number or one per joint ({len(joints)}: "
                f"{', '.join(joints)}), got {amp_in.size}"
            )
        values = np.broadcast_to(amp_in, (len(joints),))
        for j, v in zip(joints, values):
            amp[names.index(j)] = v
        return amp

    def value(self, model: Any, t: float) -> np.ndarray:
        """The joint torques at time ``t`` (numbers)."""
        on = self.start <= t < self.stop
        return self.torques(model) * math.exp(-self.decay * t) * on

    # ------------------------------------------------------------ protocol
    def check(self, model: Any) -> None:
        self.torques(model)

    def size(self, model: Any) -> int:
        return 3 + int(model.nu)

    def pack(self, model: Any) -> list[float]:
        # An infinite stop would be an infinite input of the generated code.
        return [self.start, min(self.stop, 1e300), self.decay, *self.torques(model)]

    def generalized_force(
        self, model: Any, q: ca.SX, t: ca.SX, p_plant: ca.SX, data: ca.SX
    ) -> tuple[ca.SX, ca.SX]:
        nu = model.nu
        start, stop, decay = data[0], data[1], data[2]
        amp = data[3 : 3 + nu]
        on = ca.logic_and(t >= start, t < stop)
        tau_d = ca.if_else(on, amp * ca.exp(-decay * t), ca.SX.zeros(nu))
        return ca.SX.zeros(model.nq), tau_d

    def point_forces(self, model: Any, t: ca.SX, data: ca.SX) -> tuple[tuple[str, ca.SX], ...]:
        return ()

    def breakpoints(self) -> tuple[float, ...]:
        return (self.start, self.stop)

    def structure(self) -> str:
        return "JointTorque:"


@dataclass(frozen=True)
class PushForce:
    """A force on a named point for a while (see the module docstring).

    Parameters
    ----------
    point : str
        A point of ``model.point_names`` (for example ``"hip"``).
    force : (float, float)
        ``(Fx, Fy)``, N, world frame (``x`` forward, ``y`` up).
    start, duration : float
        Active for ``start <= t < start + duration``, s.
    """

    point: str = "hip"
    force: tuple[float, float] = (50.0, 0.0)
    start: float = 0.0
    duration: float = 0.1

    def __post_init__(self) -> None:
        s = object.__setattr__
        fx, fy = sequence("PushForce.force", self.force, length=2, what="a pair (Fx, Fy) in N")
        s(self, "force", (number("PushForce.force[0]", fx), number("PushForce.force[1]", fy)))
        s(self, "start", number("PushForce.start", self.start, lo=0.0))
        s(self, "duration", number("PushForce.duration", self.duration, lo=0.0))
        if self.duration <= 0:
            raise ValueError(f"PushForce.duration: must be > 0 s, got {self.duration}")
        if not isinstance(self.point, str):
            raise WrongType(f"PushForce.point: must be a point name, got {show(self.point)}")

    # ------------------------------------------------------------ protocol
    def check(self, model: Any) -> None:
        if self.point not in model.point_names:
            raise ValueError(
                f"PushForce.point: unknown point {self.point!r}; known: {list(model.point_names)}"
            )

    def size(self, model: Any) -> int:
        return 4

    def pack(self, model: Any) -> list[float]:
        return [self.start, self.start + self.duration, *self.force]

    def generalized_force(
        self, model: Any, q: ca.SX, t: ca.SX, p_plant: ca.SX, data: ca.SX
    ) -> tuple[ca.SX, ca.SX]:
        nq = model.nq
        start, stop, fx, fy = data[0], data[1], data[2], data[3]
        on = ca.logic_and(t >= start, t < stop)
        J = model.parametric["point_jacobians"](q=q, p=p_plant)[self.point]
        Q = ca.if_else(on, J.T @ ca.vertcat(fx, fy), ca.SX.zeros(nq))
        return Q, ca.SX.zeros(model.nu)

    def point_forces(self, model: Any, t: ca.SX, data: ca.SX) -> tuple[tuple[str, ca.SX], ...]:
        on = ca.logic_and(t >= data[0], t < data[1])
        return ((self.point, ca.if_else(on, ca.vertcat(data[2], data[3]), ca.SX.zeros(2))),)

    def breakpoints(self) -> tuple[float, ...]:
        return (self.start, self.start + self.duration)

    def structure(self) -> str:
        return f"PushForce:{self.point}"


@dataclass(frozen=True)
class ParameterFault:
    """A plant parameter change from a given time (see the module docstring).

    Faults have their own small protocol, used by the closed loop:
    :meth:`check`, :meth:`index` (which parameter), :meth:`pack` (``start,
    scale, offset``, inputs of the compiled loop), :meth:`breakpoints` and
    :meth:`structure`.

    Parameters
    ----------
    param : str
        A name of ``model.param_names`` (``"<link>.mass"``, ``"<link>.inertia"``,
        ``"<link>.com"``, ``"<point mass>.mass"``, ...).
    scale, offset : float
        The parameter becomes ``scale * nominal + offset``.
    start : float
        Time of the fault, s.
    """

    param: str = "stance_thigh.mass"
    scale: float = 1.3
    offset: float = 0.0
    start: float = 0.0

    def __post_init__(self) -> None:
        s = object.__setattr__
        if not isinstance(self.param, str):
            raise WrongType(
                f"ParameterFault.param: must be a parameter name (model.param_names), "
                f"got {show(self.param)}"
            )
        s(self, "scale", number("ParameterFault.scale", self.scale))
        s(self, "offset", number("ParameterFault.offset", self.offset))
        s(self, "start", number("ParameterFault.start", self.start, lo=0.0))

    def index(self, model: Any) -> int:
        """Position of the faulted parameter in ``model.param_names``."""
        if self.param not in model.param_names:
            raise ValueError(
                f"ParameterFault.param: unknown parameter {self.param!r}; known: "
                f"{list(model.param_names)}"
            )
        return model.param_names.index(self.param)

    def check(self, model: Any) -> None:
        """Raise :class:`ValueError` if the fault does not fit ``model``."""
        i = self.index(model)
        value = self.scale * model.p_nominal[i] + self.offset
        name = self.param
        if name.endswith((".mass", ".inertia")) and value < 0:
            raise ValueError(f"ParameterFault: {name} would become negative ({value})")
        if name.endswith(".length") and value <= 0:
            raise ValueError(f"ParameterFault: {name} would become non-positive ({value})")

    #: Length of :meth:`pack`.
    SIZE = 3

    def pack(self) -> list[float]:
        """``[start, scale, offset]``, inputs of the compiled loop."""
        return [self.start, self.scale, self.offset]

    def breakpoints(self) -> tuple[float, ...]:
        return (self.start,)

    def structure(self) -> str:
        return self.param


def unsupported_on_domains(d: object) -> str:
    """Why the disturbance ``d`` cannot act in a run of a hybrid gait of several
    domains ("" when it can).

    It can when it follows :class:`PointForces` (as :class:`JointTorque` and
    :class:`PushForce` do): its forces at points then act through the points'
    Jacobians about each domain's anchor. Another one's generalised force is
    the point-foot model's only (taken about ``feet[0]``, which moves in the
    domains of other anchors).
    """
    if isinstance(d, PointForces):
        return ""
    return (
        f"{type(d).__name__} is not supported with a hybrid gait of several domains: its "
        "generalised force is taken about the point foot feet[0]; a disturbance acts in a "
        "contact domain when it names its forces by point_forces(model, t, data) "
        "(the PointForces protocol, as JointTorque and PushForce do)"
    )
