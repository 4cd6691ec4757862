"""The compass-gait walker (Goswami, Thuilot and Espiau 1996; Garcia et al. 1998).

Two straight legs of length ``a + b`` joined at the hip. Each leg carries a
point mass ``m`` at distance ``a`` from its foot (``b`` from the hip); a point
mass ``m_h`` sits at the hip. Passive by default (walks down a slope);
``actuated=True`` puts a motor at the hip.

Coordinates: ``stance_leg``, ``swing_leg`` (absolute angles from the
vertical, clockwise-positive; see :mod:`gaitopt.model`).

Defaults (Goswami et al. 1996): ``m = 5 kg``, ``m_h = 10 kg``,
``a = b = 0.5 m``, ``g = 9.81 m/s^2``, ``slope = 0.0525 rad`` (3 deg) downhill.
"""

from __future__ import annotations

from gaitopt.model.robot import Contact, Link, PointMass, RobotSpec
from gaitopt.optim.spec import GaitSpec

from ._params import FLAG, GRAVITY, MASS, SLOPE, Param, check_parameters

PARAMETERS: dict[str, object] = {
    "m": 5.0,
    "m_h": 10.0,
    "a": 0.5,
    "b": 0.5,
    "g": 9.81,
    "slope": 0.0525,
    "actuated": False,
}

#: The allowed values of each parameter (checked by :func:`robot`).
RANGES: dict[str, Param] = {
    "m": MASS,
    "m_h": MASS,
    "a": Param(lo=0.0, hi=100.0, unit="m"),
    "b": Param(lo=0.0, hi=100.0, unit="m"),
    "g": GRAVITY,
    "slope": SLOPE,
    "actuated": FLAG,
}


def robot(
    m: float = 5.0,
    m_h: float = 10.0,
    a: float = 0.5,
    b: float = 0.5,
    g: float = 9.81,
    slope: float = 0.0525,
    actuated: bool = False,
) -> RobotSpec:
    """The compass-gait robot description (see the module docstring).

    Raises
    ------
    ValueError
        For a parameter of the wrong type or out of its range (:data:`RANGES`).
    """
    p = check_parameters(
        "compass_gait",
        RANGES,
        {"m": m, "m_h": m_h, "a": a, "b": b, "g": g, "slope": slope, "actuated": actuated},
    )
    m, m_h, a, b, g, slope, actuated = (p[k] for k in RANGES)
    length = a + b
    if not length > 0:
        raise ValueError(f"a, b: the leg length a + b must be > 0 m, got {a} + {b}")
    links = (
        Link("stance_leg", length=length, mass=m, com=b, inertia=0.0),
        Link(
            "swing_leg",
            length=length,
            mass=m,
            com=b,
            inertia=0.0,
            parent="stance_leg",
            offset=0.0,
            actuated=actuated,
            joint="hip_joint",
        ),
    )
    return RobotSpec(
        name="compass_gait",
        links=links,
        feet=(Contact("stance_foot", "stance_leg"), Contact("swing_foot", "swing_leg")),
        point_masses=(PointMass("hip_mass", "stance_leg", 0.0, m_h),),
        g=g,
        slope=slope,
        source="Goswami, Thuilot, Espiau (1996), INRIA RR-2996; Garcia et al. (1998)",
    )


#: Near the stable passive gait of the default robot (post-impact
#: ``(theta_stance, theta_swing, dtheta_stance, dtheta_swing)``), a guess for
#: ``gaitopt.poincare.find_limit_cycle``; with ``g = 9.8`` and a 3 degree slope
#: the cycle is Tedrake's (Underactuated Robotics, "Simple models of walking"):
#: (-0.2187, 0.3234, 1.0918, 0.3772) in gaitopt's signs.
PASSIVE_GAIT_GUESS = (-0.2188, 0.3238, 1.0929, 0.3761)

#: Robot overrides of the default gait problem: hip-actuated, on the preset's
#: own slope (3 degrees downhill).
DEFAULT_GAIT_ROBOT: dict[str, object] = {"actuated": True}

#: The default gait's step length, m: the passive gait's (0.5359 m on the
#: default robot, with a period of 0.7345 s).
PASSIVE_STEP_LENGTH = 0.536


def default_gait(**changes: object) -> GaitSpec:
    """The default gait problem of the hip-actuated compass gait down its 3 degree slope.

    Use it with ``problems.get("compass_gait", **DEFAULT_GAIT_ROBOT)`` (the
    default robot with a hip motor): a step of :data:`PASSIVE_STEP_LENGTH`
    (the passive gait's) with the duration free in [0.3, 1.5] s, ``|u| <= 50``
    N m, legs within +-pi/2 and +-10 rad/s, friction coefficient 0.8, cost
    ``torque_squared_per_distance``, 20 Hermite-Simpson intervals. The
    optimum is the passive gait itself (peak torque below 0.01 N m, 0.735 s
    per step), and it inherits its stability: computed torque and PD walk it
    (Poincare max ``|lambda|`` 0.36 and 0.39).

    Why not flat ground: there the hip must replace the energy each impact
    takes, and the torque-optimal gait of a 0.5 m step (0.3 to 1.5 s) is
    unstable under time-based tracking (max ``|lambda|`` 7.2, it falls after
    5 steps), as is a 0.5 m step on the slope, whose optimum is a faster,
    powered gait (0.54 s, ``|lambda|`` 4.6). The likely reason (not proved
    here): a time-based reference drives the actuated hip angle on a clock
    reset at each impact, and nothing feeds back the unactuated stance leg,
    so the hip's work per step does not depend on the walker's speed and
    nothing brings a slow or fast step back. The passive gait corrects
    itself (the slope's energy balances the impact's loss at one speed), and
    tracking a gait that needs no torque leaves that mechanism intact. The
    usual fix, virtual constraints in a phase variable (HZD), did not
    converge for the compass gait (Bezier degree 3 and 5, both phases).
    ``benchmarks/bench_defaults.py`` prints these numbers.

    The swing foot's clearance is not constrained (``min_clearance=None``):
    a walker without knees cannot lift its foot, and requiring it makes the
    optimiser fling the swing leg up to horizontal; the usual idealisation
    (as in passive-walking studies) lets the foot pass through the ground
    as the legs cross.
    """
    spec = GaitSpec(
        step_length=PASSIVE_STEP_LENGTH,
        duration_bounds=(0.3, 1.5),
        torque_limit=50.0,
        velocity_limit=10.0,
        min_clearance=None,
        mu=0.8,
        cost="torque_squared_per_distance",
        transcription="hermite-simpson",
        intervals=20,
    )
    return spec.replace(**changes) if changes else spec
