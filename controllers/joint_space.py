"""Joint-space outputs of a fully actuated contact domain: ``y = S (q - q_d)``.

In a contact domain whose constraints fix some of the absolute angles (a
flat foot: the heel pinned and the toe on the ground fix the stance foot's
angle), the other angles are the domain's *free coordinates*. :func:`joint_space`
finds them, ``S`` selecting them from ``q``, and checks that the domain is
*fully actuated*: as many torques as free coordinates, and the decoupling
matrix ``g = S A`` (``ddq = A u + b`` the domain's constrained accelerations,
:meth:`ControlContext.acceleration <controllers.base.ControlContext.acceleration>`)
invertible. The free coordinates ``x = S q`` then obey ``d2x/dt2 = f + g u``
with ``f = S b``, and with the outputs ``y = S (q - q_d)`` of
:meth:`JointSpace.outputs` the laws of :mod:`controllers` are the paper's
joint-space laws literally: :class:`~controllers.smc.SlidingMode` is
``u = g^-1 [ -f + x_d'' - alpha dy - rho sat(s / Phi) ]``.

*Why ``g`` is invertible exactly when ``S B`` is.* Let ``F`` select the fixed
coordinates. The constraints depend on them only, so ``J_c = J_F F`` (``J_F``
square, invertible where the constraints are regular: for the flat foot,
``d(toe height)/d(foot angle)``, nonzero unless the sole stands vertical),
and ``S J_c^T = 0``: the free rows of ``M ddq = B u - h + J_c^T lam`` carry
no contact force. The constraint ``J_c ddq = -dJc_dq`` fixes ``F ddq``
whatever ``u``, so the free rows give ``(S M S^T) S ddq = S B u - S h - S M
F^T F ddq``, that is ``g = (S M S^T)^-1 S B``: invertible iff the constant
matrix ``S B`` is, for every ``q``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from .base import ReferenceOutputs

__all__ = ["JointSpace", "free_coordinates", "joint_space"]

#: Configurations at which the columns of ``J_c`` are probed, and the relative size of a zero.
_PROBES = 4
_ZERO = 1e-10


def _resolve(model: Any, domain: Any) -> tuple[Any, str]:
    """``(ContactDomain, label)`` for a ContactDomain, a hybrid Domain or contact names."""
    from gaitopt.model.contact import ContactDomain

    if isinstance(domain, ContactDomain):
        return domain, f"domain {domain.contacts}"
    contacts = getattr(domain, "contacts", None)
    if contacts is not None and hasattr(domain, "name"):
        return model.domain(contacts), f"domain {domain.name!r} {tuple(contacts)}"
    cd = model.domain(domain)
    return cd, f"domain {cd.contacts}"


def free_coordinates(model: Any, domain: Any) -> tuple[int, ...]:
    """The indices of the coordinates of ``q`` that ``domain``'s constraints leave free.

    Parameters
    ----------
    model : BipedModel
    domain : ContactDomain, gaitopt.hybrid.Domain or sequence of contact names

    Returns
    -------
    tuple of int
        The coordinates the constraint values (``constraints(q)``) do not
        depend on (their columns of ``J_c`` vanish, checked at a few random
        configurations), in the order of ``q`` (all of them for a domain
        without rows: a single contact point).

    Raises
    ------
    ValueError
        When the constraints do not fix a set of coordinates (they depend on
        more coordinates than they have rows, e.g. two feet on the ground),
        naming the domain.
    """
    cd, label = _resolve(model, domain)
    # Numerically: the expressions need not cancel symbolically (a toe's height
    # relative to the heel goes up the leg and back down), but they do in value.
    rng = np.random.default_rng(0)
    jac = cd.functions["J_c"]
    cols = np.zeros(model.nq)
    for _ in range(_PROBES):
        J = np.abs(np.asarray(jac(rng.uniform(-np.pi, np.pi, model.nq)), float))
        cols = np.maximum(cols, J.max(axis=0, initial=0.0))
    tol = _ZERO * max(1.0, float(cols.max(initial=0.0)))
    fixed = [i for i in range(model.nq) if cols[i] > tol]
    if len(fixed) != cd.n_rows:
        names = ", ".join(model.coordinate_names[i] for i in fixed)
        raise ValueError(
            f"{label}: its {cd.n_rows} constraint rows ({', '.join(cd.row_names)}) depend on "
            f"{len(fixed)} coordinates ({names}), so they do not fix a set of coordinates; "
            "joint-space outputs need a domain whose constraints fix some angles and leave "
            "the others free (a flat foot)"
        )
    return tuple(i for i in range(model.nq) if i not in fixed)


@dataclass(frozen=True)
class JointSpace:
    """The joint-space outputs of a fully actuated contact domain (see the module docstring).

    Build it with :func:`joint_space`.
    """

    #: The contact domain.
    domain: Any
    #: The free coordinates' indices in ``q``.
    free: tuple[int, ...]
    #: Their names (``model.coordinate_names``).
    names: tuple[str, ...]
    #: The selection ``S`` (``len(free) x nq``): ``x = S q``.
    S: np.ndarray
    #: Number of coordinates.
    nq: int
    #: Number of torques (``= len(free)``).
    nu: int

    def _full(self, name: str, v: Any) -> ca.SX:
        v = ca.vec(ca.SX(v))
        if v.numel() == self.nq:
            return ca.DM(self.S) @ v
        if v.numel() == len(self.free):
            return v
        raise ValueError(
            f"{name}: expected {self.nq} entries (q) or {len(self.free)} (the free coordinates "
            f"{', '.join(self.names)}), got {v.numel()}"
        )

    def outputs(
        self,
        q: Any,
        dq: Any,
        q_d: Any,
        dq_d: Any,
        ddq_d: Any,
        u_ff: Any = None,
    ) -> ReferenceOutputs:
        """The outputs ``y = S (q - q_d)`` and their derivatives.

        Parameters
        ----------
        q, dq : SX or array, (nq,)
            The measured state.
        q_d, dq_d, ddq_d : SX or array
            The desired angles, rates and accelerations: ``nq`` entries (``S``
            selects the free ones) or one per free coordinate.
        u_ff : SX or array, (nu,), optional
            A feedforward torque (zeros by default).

        Returns
        -------
        ReferenceOutputs
            ``y = S q - x_d``, ``dy = S dq - dx_d``, ``J = S``, ``bias =
            -ddx_d`` (so that ``d2y/dt2 = S ddq - ddx_d``), ``u_ff``.
        """
        S = ca.DM(self.S)
        ff = ca.SX.zeros(self.nu) if u_ff is None else ca.vec(ca.SX(u_ff))
        if ff.numel() != self.nu:
            raise ValueError(f"u_ff: expected {self.nu} entries, got {ff.numel()}")
        return ReferenceOutputs(
            y=S @ ca.vec(ca.SX(q)) - self._full("q_d", q_d),
            dy=S @ ca.vec(ca.SX(dq)) - self._full("dq_d", dq_d),
            J=ca.SX(S),
            bias=-self._full("ddq_d", ddq_d),
            u_ff=ff,
        )


def joint_space(model: Any, domain: Any) -> JointSpace:
    """The joint-space outputs of ``domain``, checked to be fully actuated.

    Parameters
    ----------
    model : BipedModel
    domain : ContactDomain, gaitopt.hybrid.Domain or sequence of contact names
        E.g. ``("st_heel", "st_toe")``, the flat stance foot of ``seven_link``.

    Returns
    -------
    JointSpace

    Raises
    ------
    ValueError
        When the domain is not fully actuated: the number of torques differs
        from the number of free coordinates, or ``S B`` is singular (then so
        is ``g = S A`` at every state, see the module docstring); the message
        names the domain, its free coordinates and the inputs. Also the
        errors of :func:`free_coordinates`.
    """
    cd, label = _resolve(model, domain)
    free = free_coordinates(model, cd)
    names = tuple(model.coordinate_names[i] for i in free)
    S = np.eye(model.nq)[list(free)]
    SB = S @ np.asarray(model.B, float)
    inputs = ", ".join(model.input_names) or "none"
    if SB.shape[0] != SB.shape[1]:
        raise ValueError(
            f"{label}: not fully actuated: {len(free)} free coordinates ({', '.join(names)}) "
            f"but {model.nu} torques ({inputs}); the joint-space law needs g = S A square "
            "and invertible"
        )
    if np.linalg.matrix_rank(SB) < model.nu:
        raise ValueError(
            f"{label}: not fully actuated: the torques ({inputs}) do not move the free "
            f"coordinates ({', '.join(names)}) independently (S B is singular, and so is "
            "g = S A)"
        )
    return JointSpace(domain=cd, free=free, names=names, S=S, nq=model.nq, nu=model.nu)
