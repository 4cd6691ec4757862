"""A default gait problem for any robot, scaled from its size and mass.

The presets carry their own default problems (``gaitopt.problems``); a robot
of one's own gets :func:`default_spec`, whose numbers are scaled from the
robot the way the presets' are, and a record of which fields were derived
and how (so that a result says what it assumed):

=========================  ==================================================
``step_length``            :data:`STEP_PER_LEG` x the leg length (the
                           five-link preset's 0.5 m on 0.797 m legs)
``torque_limit``           :data:`TORQUE_PER_MGL` x ``m g`` x the leg length
                           (the five-link preset's 150 N m)
``min_normal_force``       :data:`NORMAL_FORCE_PER_WEIGHT` x ``m g``
``mid_step_clearance``     :data:`MID_STEP_CLEARANCE_RATIO` x the leg length,
                           for legs with knees (more than one link per leg);
                           none for straight legs, whose swing foot must
                           pass the ground as the legs cross
``hzd``                    ``HZD(5)`` for robots with at least as many
                           actuated joints as a leg has links plus one (the
                           virtual constraints need an actuator per relative
                           angle); none otherwise
``duration_bounds``        ``(0.5, 2.5) sqrt(leg / g)``: the pendulum time of
                           the leg bounds the step
``angle_limits``           every link outside the legs (a torso) within
                           :data:`TORSO_ANGLE_LIMIT` of the vertical (0.5
                           rad, half the simulation's fall limit of 1 rad;
                           the presets use 0.3)
``joint_limits``           each knee (the joint below a leg's hip link, for
                           legs with knees) in :data:`KNEE_RANGE`: never
                           hyperextended (the presets' [0, 2.5] rad)
=========================  ==================================================

Everything else keeps :class:`~gaitopt.optim.spec.GaitSpec`'s defaults; any
field given in ``changes`` overrides the derived one (and is not reported as
derived).
"""

from __future__ import annotations

import math
from typing import Any

from ..model.robot import RobotSpec
from .spec import HZD, GaitSpec

__all__ = [
    "KNEE_RANGE",
    "MID_STEP_CLEARANCE_RATIO",
    "NORMAL_FORCE_PER_WEIGHT",
    "STEP_PER_LEG",
    "TORQUE_PER_MGL",
    "TORSO_ANGLE_LIMIT",
    "default_spec",
    "mid_step_clearance",
]

#: The largest angle from the vertical of a link outside the legs (a torso), rad: half the
#: simulation's fall limit (1 rad), which a scaled problem without it may pass. It is looser
#: than the presets' 0.3 rad on purpose: the three-link walker's torque-optimal gait leans
#: its torso 0.32-0.47 rad forward, and 0.3 rad would cost it 4.8 times the torque squared
#: per distance (121 against 581; tests/test_robot_defaults.py).
TORSO_ANGLE_LIMIT = 0.5
#: The range of a knee's angle ``theta_shin - theta_thigh``, rad: never hyperextended, and
#: short of folding (the presets'). It assumes knees that bend the human way.
KNEE_RANGE = (0.0, 2.5)

#: The default swing-foot clearance at mid-step of a walker with knees (the presets' too), as a
#: fraction of the leg length (thigh + shin): 1/16, 4.98 cm on the five-link
#: walker (0.797 m legs), 5.0 cm on RABBIT (0.8 m). Without it the five-link
#: walker's torque-optimal gaits graze the ground (1.7 mm at mid-step for the
#: free trajectory, 8 mm for the HZD one), which leaves no margin for a
#: tracking error. The clearance is a margin, not a cure: the free trajectory
#: stays unstable under computed torque with it (max ``|lambda|`` 1.43
#: instead of 5.19), which is why the five-link default is an HZD gait. A knee
#: lifts the foot for little torque: 4.98 cm costs 6.7 % more torque squared
#: per distance on the five-link HZD gait (2031 vs 1904) and nothing on
#: RABBIT, whose optimum already clears 18 cm. On the five-link HZD gait more
#: clearance lowers max ``|lambda|`` slightly (0.618 at 1/50 of the leg, 0.601
#: at 1/16, 0.573 at 1/10); with none, the limit-cycle search does not
#: converge (the walk still lasts 20 steps). ``benchmarks/bench_defaults.py``
#: prints the trade-off at several ratios.
MID_STEP_CLEARANCE_RATIO = 0.0625
#: Default step length as a fraction of the leg length (the five-link preset's 0.5 m).
STEP_PER_LEG = 0.625
#: Default torque limit as a fraction of ``m g`` times the leg length (150 N m on the
#: five-link preset: 47.7 kg, 0.797 m).
TORQUE_PER_MGL = 0.4
#: Default lower bound on the stance foot's normal force, as a fraction of the weight.
NORMAL_FORCE_PER_WEIGHT = 0.05


def mid_step_clearance(leg_length: float) -> float:
    """The default mid-step clearance of a walker with knees, m: the ratio times the leg."""
    return MID_STEP_CLEARANCE_RATIO * leg_length


def default_spec(robot: RobotSpec, **changes: Any) -> tuple[GaitSpec, dict[str, str]]:
    """A gait problem for ``robot`` scaled from its size (see the module docstring).

    Parameters
    ----------
    robot : RobotSpec
        The robot (its description: no model needs to be built).
    **changes
        GaitSpec fields that replace the derived ones.

    Returns
    -------
    spec : GaitSpec
        With ``spec.derived`` the same record as ``derived``.
    derived : dict
        Field name to how it was derived, for every field that was.

    Raises
    ------
    ValueError
        A change that is not a GaitSpec field, or an invalid value.
    """
    leg = float(robot.leg_length)
    weight = float(robot.total_mass) * float(robot.g)
    links_per_leg = len(robot.legs[0])  # the description's own legs, foot to hip
    n_actuated = len(robot.actuated_joints)
    derived: dict[str, str] = {}
    values: dict[str, Any] = {}

    def derive(name: str, value: Any, how: str) -> None:
        if name not in changes:
            values[name] = value
            derived[name] = how

    derive("step_length", STEP_PER_LEG * leg, f"{STEP_PER_LEG:g} x the leg length ({leg:.4g} m)")
    derive(
        "torque_limit",
        TORQUE_PER_MGL * weight * leg,
        f"{TORQUE_PER_MGL:g} x m g x the leg length ({weight:.4g} N x {leg:.4g} m)",
    )
    derive(
        "min_normal_force",
        NORMAL_FORCE_PER_WEIGHT * weight,
        f"{NORMAL_FORCE_PER_WEIGHT:g} x the weight ({weight:.4g} N)",
    )
    pendulum = math.sqrt(leg / float(robot.g))
    derive(
        "duration_bounds",
        (0.5 * pendulum, 2.5 * pendulum),
        f"(0.5, 2.5) x sqrt(leg / g) ({pendulum:.4g} s)",
    )
    if links_per_leg > 1:
        derive(
            "mid_step_clearance",
            mid_step_clearance(leg),
            f"{MID_STEP_CLEARANCE_RATIO:g} x the leg length (legs with knees)",
        )
    else:
        derive("min_clearance", None, "not constrained: straight legs cross the ground")
    leg_links = set(robot.legs[0]) | set(robot.legs[1])
    upper = [link.name for link in robot.links if link.name not in leg_links]
    if upper:
        derive(
            "angle_limits",
            {name: (-TORSO_ANGLE_LIMIT, TORSO_ANGLE_LIMIT) for name in upper},
            f"{', '.join(upper)} within +-{TORSO_ANGLE_LIMIT:g} rad of the vertical",
        )
    if links_per_leg > 1:
        by_name = robot.link_map
        knees = [str(by_name[leg[-2]].joint) for leg in robot.legs]
        derive(
            "joint_limits",
            {name: KNEE_RANGE for name in knees},
            f"{', '.join(knees)} in [{KNEE_RANGE[0]:g}, {KNEE_RANGE[1]:g}] rad (not hyperextended)",
        )
    if n_actuated >= links_per_leg + 1:
        derive("hzd", HZD(5), "Bezier degree 5 (an actuator per relative angle)")
    spec = GaitSpec(**{**values, **changes, "derived": derived})
    return spec, derived
