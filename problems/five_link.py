"""The paper's five-link walker (its Table 1; the paper is cited in full on the
method page of the docs, docs/method.md).

A torso on two legs (thigh and shin), point feet, hips and knees actuated:
5 DOF, 4 inputs. Coordinates, in order: ``stance_shin, stance_thigh, torso,
swing_thigh, swing_shin`` (absolute angles; see :mod:`gaitopt.model`).

Table 1 of the paper gives: torso 0.204 m / 5.9 kg; thigh 0.412 m / 13.2 kg /
0.56 kg m^2; calf 0.385 m / 7.7 kg / 0.28 kg m^2 (the table prints "Calf
length" twice; the second entry is the calf mass). Choices where the paper is
silent (see the method page of the docs, docs/method.md):

* the torso's inertia is that of a uniform rod, ``m l^2 / 12``;
* centres of mass at mid-link;
* the tabulated inertias are taken about the centres of mass.

Note: 0.56 = 13.2 x 0.206^2 and 0.28 ~ 7.7 x 0.1925^2, i.e. the tabulated
values equal ``m (l/2)^2``, so the paper may have meant inertia about the
joint of a point mass at mid-link. Override ``thigh_inertia`` and
``shin_inertia`` to study that reading.
"""

from __future__ import annotations

import math

from gaitopt.model.robot import RobotSpec
from gaitopt.optim.spec import HZD, GaitSpec

from ._chain import five_link_robot, mid_step_clearance
from ._params import GRAVITY, INERTIA, LENGTH, MASS, SLOPE, Param, check_parameters

PARAMETERS: dict[str, object] = {
    "torso_length": 0.204,
    "torso_mass": 5.9,
    "torso_inertia": None,  # None: uniform rod, m l^2 / 12
    "thigh_length": 0.412,
    "thigh_mass": 13.2,
    "thigh_inertia": 0.56,
    "shin_length": 0.385,
    "shin_mass": 7.7,
    "shin_inertia": 0.28,
    "g": 9.81,
    "slope": 0.0,
}

#: The allowed values of each parameter (checked by :func:`robot`).
RANGES: dict[str, Param] = {
    "torso_length": LENGTH,
    "torso_mass": MASS,
    "torso_inertia": Param(lo=0.0, hi=1e4, unit="kg m^2", optional=True),
    "thigh_length": LENGTH,
    "thigh_mass": MASS,
    "thigh_inertia": INERTIA,
    "shin_length": LENGTH,
    "shin_mass": MASS,
    "shin_inertia": INERTIA,
    "g": GRAVITY,
    "slope": SLOPE,
}


#: The default robot's leg length (thigh + shin), m.
LEG_LENGTH = float(PARAMETERS["thigh_length"]) + float(PARAMETERS["shin_length"])  # type: ignore[arg-type]


def robot(
    torso_length: float = 0.204,
    torso_mass: float = 5.9,
    torso_inertia: float | None = None,
    thigh_length: float = 0.412,
    thigh_mass: float = 13.2,
    thigh_inertia: float = 0.56,
    shin_length: float = 0.385,
    shin_mass: float = 7.7,
    shin_inertia: float = 0.28,
    g: float = 9.81,
    slope: float = 0.0,
) -> RobotSpec:
    """The five-link robot description (see the module docstring).

    Raises
    ------
    ValueError
        For a parameter of the wrong type or out of its range (:data:`RANGES`).
    """
    p = check_parameters("five_link", RANGES, dict(locals()))
    torso_length, torso_mass, torso_inertia = p["torso_length"], p["torso_mass"], p["torso_inertia"]
    thigh_length, thigh_mass, thigh_inertia = p["thigh_length"], p["thigh_mass"], p["thigh_inertia"]
    shin_length, shin_mass, shin_inertia = p["shin_length"], p["shin_mass"], p["shin_inertia"]
    g, slope = p["g"], p["slope"]
    if torso_inertia is None:
        torso_inertia = torso_mass * torso_length**2 / 12.0
    return five_link_robot(
        "five_link",
        torso=(torso_length, torso_mass, torso_length / 2, torso_inertia),
        thigh=(thigh_length, thigh_mass, thigh_length / 2, thigh_inertia),
        shin=(shin_length, shin_mass, shin_length / 2, shin_inertia),
        g=g,
        slope=slope,
        source="Wang and Chen, 'Adaptive robust control for biped walking under uncertain "
        "external forces', Table 1; torso inertia m l^2/12, centres of mass at mid-link",
    )


def default_gait(**changes: object) -> GaitSpec:
    """The default gait problem of the five-link walker: the paper's HZD gait.

    Hybrid zero dynamics with Bezier virtual constraints of degree 5 on the
    four actuated joints (phase: the hip's position along the ground), step
    0.5 m in 0.6 s, ``|u| <= 150`` N m on every joint, every link within
    +-pi/2 of vertical and +-10 rad/s, the torso within +-0.3 rad of
    vertical, knees never hyperextended (knee angle ``theta_shin -
    theta_thigh`` in [0, 2.5] rad), friction coefficient 0.8, the swing foot
    above the ground at every collocation point and at least
    :func:`gaitopt.problems.mid_step_clearance` of the default legs
    (1/16 of 0.797 m, 4.98 cm) above it at mid-step, cost
    ``torque_squared_per_distance``, 20 Hermite-Simpson intervals.
    ``changes`` override any GaitSpec field; ``hzd=None,
    mid_step_clearance=None`` is the free trajectory of the same step
    (cheaper, but it grazes the ground and computed torque does not walk it).

    Computed torque walks this gait (Poincare max ``|lambda|`` 0.601); the
    free trajectory costs 22 % less (1580 against 2031) but falls after 6
    steps (``|lambda|`` 5.19), and with the same clearance after 8
    (``|lambda|`` 1.43). The paper's experiments use this gait with exactly
    5 cm of clearance (:func:`gaitopt.apps.experiments.paper_gait`).
    """
    spec = GaitSpec(
        step_length=0.5,
        duration=0.6,
        torque_limit=150.0,
        default_angle_limits=(-math.pi / 2, math.pi / 2),
        angle_limits={"torso": (-0.3, 0.3)},
        velocity_limit=10.0,
        joint_limits={"stance_knee": (0.0, 2.5), "swing_knee": (0.0, 2.5)},
        mu=0.8,
        min_clearance=0.0,
        mid_step_clearance=mid_step_clearance(LEG_LENGTH),
        cost="torque_squared_per_distance",
        transcription="hermite-simpson",
        intervals=20,
        hzd=HZD(bezier_degree=5, phase="hip_position"),
    )
    return spec.replace(**changes) if changes else spec
