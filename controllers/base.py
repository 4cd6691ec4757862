"""The controller protocol: control laws as CasADi expressions.

A controller is plain configuration plus a *symbolic* law. The simulator
builds one closed-loop CasADi function from the plant, the reference, the
disturbances and the controller's law, generates C for it and runs it; the
controller never sees the simulator (and the same law can be evaluated
anywhere a CasADi expression can).

A law receives a :class:`ControlContext` and returns a :class:`ControlLaw`:

``ctx.model``
    the *nominal* :class:`~gaitopt.model.BipedModel` (the controller's model
    of the robot; under a fault the plant differs);
``ctx.p_model``
    the controller's model parameters (SX, ``model.param_names``); the
    helpers ``ctx.M()``, ``ctx.h()`` (``C dq + G``), ``ctx.acceleration()``
    and ``ctx.solve_spd(A, b)`` evaluate the model with them, so that a law
    and the plant share their common subexpressions in the compiled loop;
``ctx.domain``
    the contact domain the robot is in (a
    :class:`~gaitopt.model.contact.ContactDomain`), or ``None`` for the
    single-support model pinned at ``robot.feet[0]`` (the point foot). With a
    domain, ``ctx.M()`` and ``ctx.h()`` are the domain's, about its anchor,
    and ``ctx.acceleration()`` holds the domain's contacts on the ground
    (the contact forces solved for); without one they are the model's own
    expressions;
``ctx.x``, ``ctx.q``, ``ctx.dq``
    the measured state (SX);
``ctx.z``
    the controller's own states (SX, ``controller.state_size(model)`` of them);
``ctx.t``
    time since the start of the run, s;
``ctx.ref``
    the reference outputs (:class:`ReferenceOutputs`): the tracking error
    ``y = h(q, tau)`` of the actuated outputs, its rate, and the terms of its
    second derivative ``d2y/dt2 = J ddq + bias``, plus a feedforward torque;
``ctx.params``
    SX symbols of the controller's numeric parameters
    (``controller.parameters``), so that one compiled closed loop serves
    every gain value.

The law returns the joint torques ``u`` and the time derivative ``dz`` of the
controller states. Sampled controllers (``sample_time`` set) are evaluated
once per sample and their torques held (zero-order hold); their states are
updated by a forward-Euler step over the sample, ``z+ = z + T_s dz``, which
makes ``dz = (v - z) / T_s`` an exact one-sample delay ``z+ = v``.

Before the numbers of a run are packed, the closed loop calls
:meth:`Controller.bind` with the model and the reference and uses the
controller it returns: a controller whose numbers depend on the reference
(the recurrent network's normalisation and centres, fitted to the gait)
returns a fitted copy; the default returns the controller itself. The
returned controller must have the same :meth:`Controller.structure` and
state size for every gait of the same model (only numbers change).

At an impact the simulator relabels the legs, resets the reference phase
(the next step starts), and calls :meth:`Controller.reset` on the states
(adaptive estimates continue by default).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from gaitopt._util.validate import number, positive_array, show

if TYPE_CHECKING:
    from gaitopt.model.contact import ContactDomain

__all__ = [
    "ControlContext",
    "ControlLaw",
    "Controller",
    "ReferenceOutputs",
    "check_positive",
    "check_scalar",
]


@dataclass
class ReferenceOutputs:
    """The actuated outputs' tracking error and its derivatives (SX).

    ``y = h(q, tau)`` (``nu`` outputs: actuated joint angles minus their
    reference), ``dy = dh/dt``, and ``d2y/dt2 = J(q) ddq + bias(q, dq, tau)``.
    ``u_ff`` is a feedforward torque (the gait's torques, time-based
    references) or zeros.
    """

    y: ca.SX
    dy: ca.SX
    J: ca.SX
    bias: ca.SX
    u_ff: ca.SX


@dataclass
class ControlContext:
    """Symbolic inputs of a control law (see the module docstring)."""

    model: Any
    x: ca.SX
    z: ca.SX
    t: ca.SX
    ref: ReferenceOutputs
    params: Mapping[str, ca.SX]
    p_model: ca.SX | None = None
    domain: ContactDomain | None = None

    def __post_init__(self) -> None:
        if self.domain is None:
            return
        from gaitopt.model.contact import ContactDomain

        if not isinstance(self.domain, ContactDomain):
            raise ValueError(
                f"domain: expected a ContactDomain (model.domain(contacts)) or None, "
                f"got {show(self.domain)}"
            )
        if self.domain.nq != self.model.nq:
            raise ValueError(
                f"domain: {self.domain.contacts} has {self.domain.nq} coordinates, the model "
                f"{self.model.nq}"
            )

    @property
    def q(self) -> ca.SX:
        return self.x[: self.model.nq]

    @property
    def dq(self) -> ca.SX:
        return self.x[self.model.nq :]

    def _p(self) -> ca.SX:
        return ca.SX(ca.DM(self.model.p_nominal)) if self.p_model is None else self.p_model

    def _functions(self) -> Any:
        """The parametric functions of the domain, or of the model without one."""
        return self.model.parametric if self.domain is None else self.domain.parametric

    def M(self) -> ca.SX:
        """The inertia matrix of the controller's model at ``q`` (the domain's, about
        its anchor, when :attr:`domain` is set)."""
        return self._functions()["M"](self.q, self._p())

    def h(self) -> ca.SX:
        """``C(q, dq) dq + G(q)`` of the controller's model (the domain's, about its
        anchor, when :attr:`domain` is set)."""
        P = self._functions()
        return P["C"](self.q, self.dq, self._p()) @ self.dq + P["G"](self.q, self._p())

    def acceleration(self) -> tuple[ca.SX, ca.SX]:
        """``(A, b)`` with ``ddq = A u + b`` under the controller's model.

        Without a domain, ``A = M^-1 B`` and ``b = M^-1 (-C dq - G)``: the
        single-support dynamics (:attr:`BipedModel.forward_dynamics
        <gaitopt.BipedModel.forward_dynamics>`), from one symbolic LDL^T
        factorisation of ``M``. With a domain whose constraints have rows
        ``J_c`` (``dJc_dq`` their ``dJ_c/dt dq``), the accelerations that keep
        its contacts on the ground: the KKT system

            M ddq = B u - C dq - G + J_c^T lam,   J_c ddq + dJc_dq = 0

        solved symbolically, ``ddq = X0 + X lam`` with ``[X0, X] = M^-1 [B u -
        C dq - G, J_c^T]`` and ``lam = (J_c X)^-1 (-dJc_dq - J_c X0)``, the
        expressions of the domain's ``dynamics``, split into their parts in
        ``u`` and without.

        Returns
        -------
        A : SX, (nq, nu)
            rad/s^2 per N m.
        b : SX, (nq,)
            rad/s^2.
        """
        B = ca.DM(self.model.B)
        nu = self.model.nu
        if self.domain is None or self.domain.n_rows == 0:
            sol = self.solve_spd(self.M(), ca.horzcat(B, -self.h()))
            return sol[:, :nu], sol[:, nu]
        P = self.domain.parametric
        n_rows = self.domain.n_rows
        p = self._p()
        Jc = P["J_c"](self.q, p)
        dJ = P["dJc_dq"](self.q, self.dq, p)
        W = self.solve_spd(self.M(), ca.horzcat(B, -self.h(), Jc.T))
        X0, X = W[:, : nu + 1], W[:, nu + 1 :]
        rhs = -(Jc @ X0) - ca.horzcat(ca.SX.zeros(n_rows, nu), dJ)
        sol = X0 + X @ self.solve_spd(Jc @ X, rhs)
        return sol[:, :nu], sol[:, nu]

    @staticmethod
    def solve_spd(A: ca.SX, b: ca.SX) -> ca.SX:
        """``A^-1 b`` for a symmetric positive definite ``A`` (symbolic LDL^T)."""
        D, LT, perm = ca.ldl(A, False)
        return ca.ldl_solve(b, D, LT, perm)


@dataclass
class ControlLaw:
    """What a law returns: torques, state derivatives, and named signals to log."""

    u: ca.SX
    dz: ca.SX | None = None
    signals: dict[str, ca.SX] = field(default_factory=dict)


def check_positive(
    name: str, value: Any, *, allow_zero: bool = False, shape: tuple[int, ...] | None = None
) -> np.ndarray:
    """Validate a gain (scalar or array): finite and positive (or >= 0).

    The public name of :func:`gaitopt._util.validate.positive_array` for
    controller authors; raises ``ValueError`` naming ``name``.
    """
    return positive_array(name, value, allow_zero=allow_zero, shape=shape)


def check_scalar(name: str, value: Any, *, allow_zero: bool = False) -> float:
    """Validate a scalar setting (a sample time, a limit): one finite number > 0 (or >= 0).

    A bool, a string or an array is refused; raises ``ValueError`` naming ``name``.
    """
    return number(name, value, lo=0.0, lo_open=not allow_zero)


class Controller(ABC):
    """Base class of controllers (see the module docstring).

    Subclasses set :attr:`name`, :attr:`parameters` (name to numeric value,
    scalars or arrays) and implement :meth:`law`; controllers with states
    override :meth:`state_size`, :meth:`initial_state` and possibly
    :meth:`reset`.
    """

    #: Short identifier (used in tables and file names).
    name: str = "controller"
    #: Sample period, s; ``None`` for a continuous-time law.
    sample_time: float | None = None

    @property
    def parameters(self) -> dict[str, np.ndarray]:
        """Numeric parameters passed to the compiled loop (name to array)."""
        return {}

    def state_size(self, model: Any) -> int:
        """Number of controller states for ``model``."""
        return 0

    def initial_state(self, model: Any) -> np.ndarray:
        """Controller states at the start of a run."""
        return np.zeros(self.state_size(model))

    def bind(self, model: Any, reference: Any) -> Controller:
        """The controller to run with ``model`` and ``reference`` (a
        :class:`~gaitopt.sim.reference.Reference`, or ``None``).

        Called by the closed loop before the parameters are packed (see the
        module docstring). Default: ``self``. Must not modify ``self``.
        """
        return self

    def reset(self, z: ca.SX, model: Any) -> ca.SX:
        """Controller states just after an impact (default: unchanged)."""
        return z

    @abstractmethod
    def law(self, ctx: ControlContext) -> ControlLaw:
        """The symbolic control law."""

    def structure(self) -> str:
        """What the law's code depends on besides its parameter values."""
        return f"{type(self).__module__}.{type(self).__qualname__}:{self.sample_time}"

    def __repr__(self) -> str:
        params = ", ".join(
            f"{k}={np.array2string(np.asarray(v), precision=4)}" for k, v in self.parameters.items()
        )
        return f"{type(self).__name__}({params})"
