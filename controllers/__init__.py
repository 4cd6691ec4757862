"""Tracking controllers for gaitopt's biped models.

Control laws are CasADi expressions of the model's state and of their own
states (see :mod:`gaitopt.controllers.base` for the protocol), so that they compile
into the closed-loop simulation.

========================  ====================================================
``PD``                    joint-space PD on the actuated outputs, with
                          feedforward
``ComputedTorque``        input-output linearisation with the decoupling
                          matrix
``SlidingMode``           the paper's eq. 9: sliding mode with a boundary layer
``AdaptiveSlidingMode``   eqs. 23-24: an adaptive uncertainty bound (dead zone,
                          sigma-modification, projection)
``RecurrentRBF``          eqs. 14-18 and 24: the recurrent receptive-field
                          network, as ``AdaptiveSlidingMode(compensator=...)``
``joint_space``           the joint-space outputs ``y = S (q - q_d)`` of a
                          fully actuated contact domain (the flat foot)
========================  ====================================================
"""

from .adaptive_smc import AdaptiveSlidingMode
from .base import ControlContext, ControlLaw, Controller, ReferenceOutputs
from .computed_torque import ComputedTorque
from .joint_space import JointSpace, joint_space
from .pd import PD
from .rnn import RecurrentRBF
from .smc import SlidingMode

__all__ = [
    "PD",
    "AdaptiveSlidingMode",
    "ComputedTorque",
    "ControlContext",
    "ControlLaw",
    "Controller",
    "JointSpace",
    "RecurrentRBF",
    "ReferenceOutputs",
    "SlidingMode",
    "joint_space",
    "paper_controllers",
]


def paper_controllers(sample_time: float | None = None) -> dict[str, Controller]:
    """The controllers of the paper's comparison, with their default settings.

    ``sample_time`` (s) makes them digital controllers with a zero-order hold
    (the network's recurrent delay is then one sample); ``None`` keeps them
    continuous. The adaptive laws' ``bound_max`` is the default (90 rad/s^2)
    or, for sample times above 1 ms, 90 % of the sampled loop's stability
    limit ``2 phi / sample_time`` (see :mod:`controllers.smc`). The network
    is fitted to the reference when a closed loop is built.
    """
    delay = 1e-3 if sample_time is None else sample_time
    phi = 0.05
    bound_max = 90.0 if sample_time is None else min(90.0, 0.9 * 2.0 * phi / sample_time)
    return {
        "pd": PD(sample_time=sample_time),
        "computed-torque": ComputedTorque(sample_time=sample_time),
        "smc": SlidingMode(phi=phi, sample_time=sample_time),
        "adaptive-smc": AdaptiveSlidingMode(phi=phi, bound_max=bound_max, sample_time=sample_time),
        "adaptive-smc+rnn": AdaptiveSlidingMode(
            phi=phi,
            bound_max=bound_max,
            compensator=RecurrentRBF(delay=delay),
            sample_time=sample_time,
        ),
    }


#: Controllers the command line knows by name (besides ``passive``).
CLI_CONTROLLERS = {
    name: (lambda name=name: paper_controllers()[name]) for name in paper_controllers()
}
#: Extra controllers measured by benchmarks/bench_sim.py.
BENCH_CONTROLLERS = [
    lambda: AdaptiveSlidingMode(compensator=RecurrentRBF()),
    lambda: AdaptiveSlidingMode(compensator=RecurrentRBF(), sample_time=1e-3),
]
