"""The seven-link biped of :mod:`gaitopt.problems.seven_link` with passive ankles.

The same robot (D. A. Winter, *Biomechanics and Motor Control of Human
Movement*, 4th ed., Wiley, 2009, Table 4.1: a 70 kg, 1.75 m adult; the
numbers of ``examples/robots/seven_link.urdf``), the same parameters and
contact points (``stance_sole``/``swing_sole`` under the ankles, heels
``st_heel``/``sw_heel`` and toes ``st_toe``/``sw_toe``), but with unactuated
ankles: hips and knees actuated, 7 DOF, 4 inputs. Coordinates, in order:
``stance_foot, stance_shin, stance_thigh, torso, swing_thigh, swing_shin,
swing_foot``.

The default gait problem (:func:`default_gait`) is an interim one that
pivots on the sole point under the ankle, like a point foot. The
seven-link biped's flat-foot cycle
(:func:`gaitopt.problems.seven_link.default_gait`) needs the ankles: with
passive ankles a flat foot is not fully actuated (six free angles, four
torques).
"""

from __future__ import annotations

import math

from gaitopt.model.robot import RobotSpec
from gaitopt.optim.spec import GaitSpec

from ._chain import mid_step_clearance
from .seven_link import LEG_LENGTH, PARAMETERS, RANGES, seven_link_robot

__all__ = ["PARAMETERS", "RANGES", "default_gait", "robot"]


def robot(
    torso_length: float = 0.504,
    torso_mass: float = 47.46,
    torso_com: float = 0.3155,
    torso_inertia: float = 2.966,
    thigh_length: float = 0.42875,
    thigh_mass: float = 7.0,
    thigh_com: float = 0.1856,
    thigh_inertia: float = 0.1343,
    shin_length: float = 0.4305,
    shin_mass: float = 3.255,
    shin_com: float = 0.1864,
    shin_inertia: float = 0.055,
    ankle_height: float = 0.06825,
    foot_mass: float = 1.015,
    foot_com: float = 0.034,
    foot_com_forward: float = 0.075,
    foot_inertia: float = 0.00625,
    heel_length: float = 0.05,
    toe_length: float = 0.216,
    g: float = 9.81,
    slope: float = 0.0,
) -> RobotSpec:
    """The seven-link robot description with passive ankles (see the module docstring).

    Raises
    ------
    ValueError
        For a parameter of the wrong type or out of its range (:data:`RANGES`).
    """
    return seven_link_robot("seven_link_passive", dict(locals()), actuated_ankles=False)


def default_gait(**changes: object) -> GaitSpec:
    """The interim default gait problem: a step that pivots on the sole point under
    the ankle, like a point foot, as a free trajectory (no virtual constraints:
    with the ankles passive, the hips and knees are too few inputs for them).

    0.6 m steps at an average 1.0 m/s (0.6 s), ``|u| <= 250`` N m, every link
    within +-pi/2 of vertical and +-10 rad/s, the torso within +-0.3 rad, knees
    never hyperextended, friction coefficient 0.8, the swing sole above the
    ground at every collocation point and at least
    :func:`gaitopt.problems.mid_step_clearance` of the default legs (5.8 cm)
    above it at mid-step, cost ``torque_squared_per_distance``, 16
    Hermite-Simpson intervals. It solves (optimal in about 3 s, cost 2124, at
    the friction bound), but computed torque cannot track it on a robot with
    three unactuated degrees of freedom: the stance foot loses contact at
    once.

    It stays interim because the seven-link biped's walking default, the
    flat-foot cycle (:func:`gaitopt.problems.seven_link.default_gait`), needs
    the ankles: on a flat foot the stance foot's angle is fixed and six
    angles are free, but with passive ankles only four torques drive them,
    so the flat foot is not fully actuated and the joint-space law
    (:func:`gaitopt.controllers.joint_space.joint_space`) refuses it.
    ``changes`` override any GaitSpec field.
    """
    spec = GaitSpec(
        step_length=0.6,
        speed=1.0,
        torque_limit=250.0,
        default_angle_limits=(-math.pi / 2, math.pi / 2),
        angle_limits={"torso": (-0.3, 0.3)},
        velocity_limit=10.0,
        joint_limits={"stance_knee": (0.0, 2.5), "swing_knee": (0.0, 2.5)},
        mu=0.8,
        mid_step_clearance=mid_step_clearance(LEG_LENGTH),
        cost="torque_squared_per_distance",
        transcription="hermite-simpson",
        intervals=16,
    )
    return spec.replace(**changes) if changes else spec
