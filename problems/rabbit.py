"""RABBIT, the five-link planar biped of the French ROBEA project.

Parameters: Chevallereau, Abba, Aoustin, Plestan, Westervelt, Canudas-de-Wit
and Grizzle, "RABBIT: a testbed for advanced control theory", IEEE Control
Systems Magazine 23(5), 2003, Table 2 (lengths, masses, inertias); the
positions of the centres of mass are those of Westervelt, Grizzle,
Chevallereau, Choi and Morris, *Feedback Control of Dynamic Bipedal Robot
Locomotion* (CRC Press, 2007), Table 6.3:

========  ========  ========  =============  ===========================
link      length    mass      inertia (com)  com from proximal joint
========  ========  ========  =============  ===========================
torso     0.625 m   12 kg     1.33 kg m^2    0.24 m above the hip
femur     0.4 m     6.8 kg    0.47 kg m^2    0.11 m below the hip
tibia     0.4 m     3.2 kg    0.20 kg m^2    0.24 m below the knee
========  ========  ========  =============  ===========================

The motors' rotor inertia (3.32e-4 kg m^2 behind a 50:1 gear) is not
modelled. Point feet; hips and knees actuated: 5 DOF, 4 inputs. Coordinates,
in order: ``stance_shin, stance_thigh, torso, swing_thigh, swing_shin``
(absolute angles; see :mod:`gaitopt.model`).
"""

from __future__ import annotations

import math

from gaitopt.model.robot import RobotSpec
from gaitopt.optim.spec import HZD, GaitSpec

from ._chain import five_link_robot, mid_step_clearance
from ._params import GRAVITY, INERTIA, LENGTH, MASS, SLOPE, Param, check_parameters

PARAMETERS: dict[str, object] = {
    "torso_length": 0.625,
    "torso_mass": 12.0,
    "torso_inertia": 1.33,
    "torso_com": 0.24,
    "femur_length": 0.4,
    "femur_mass": 6.8,
    "femur_inertia": 0.47,
    "femur_com": 0.11,
    "tibia_length": 0.4,
    "tibia_mass": 3.2,
    "tibia_inertia": 0.20,
    "tibia_com": 0.24,
    "g": 9.81,
    "slope": 0.0,
}

#: The default robot's leg length (femur + tibia), m.
LEG_LENGTH = float(PARAMETERS["femur_length"]) + float(PARAMETERS["tibia_length"])  # type: ignore[arg-type]

_COM = Param(lo=0.0, hi=100.0, unit="m from the proximal joint, at most the link's length")
#: The allowed values of each parameter (checked by :func:`robot`).
RANGES: dict[str, Param] = {
    "torso_length": LENGTH,
    "torso_mass": MASS,
    "torso_inertia": INERTIA,
    "torso_com": _COM,
    "femur_length": LENGTH,
    "femur_mass": MASS,
    "femur_inertia": INERTIA,
    "femur_com": _COM,
    "tibia_length": LENGTH,
    "tibia_mass": MASS,
    "tibia_inertia": INERTIA,
    "tibia_com": _COM,
    "g": GRAVITY,
    "slope": SLOPE,
}


def robot(
    torso_length: float = 0.625,
    torso_mass: float = 12.0,
    torso_inertia: float = 1.33,
    torso_com: float = 0.24,
    femur_length: float = 0.4,
    femur_mass: float = 6.8,
    femur_inertia: float = 0.47,
    femur_com: float = 0.11,
    tibia_length: float = 0.4,
    tibia_mass: float = 3.2,
    tibia_inertia: float = 0.20,
    tibia_com: float = 0.24,
    g: float = 9.81,
    slope: float = 0.0,
) -> RobotSpec:
    """The RABBIT robot description (see the module docstring).

    Raises
    ------
    ValueError
        For a parameter of the wrong type or out of its range (:data:`RANGES`).
    """
    p = check_parameters("rabbit", RANGES, dict(locals()))
    for part in ("torso", "femur", "tibia"):
        if p[f"{part}_com"] > p[f"{part}_length"]:
            raise ValueError(
                f"{part}_com: must lie in [0, {part}_length = {p[f'{part}_length']}] m, "
                f"got {p[f'{part}_com']}"
            )
    torso_length, torso_mass, torso_inertia = p["torso_length"], p["torso_mass"], p["torso_inertia"]
    femur_length, femur_mass, femur_inertia = p["femur_length"], p["femur_mass"], p["femur_inertia"]
    tibia_length, tibia_mass, tibia_inertia = p["tibia_length"], p["tibia_mass"], p["tibia_inertia"]
    torso_com, femur_com, tibia_com = p["torso_com"], p["femur_com"], p["tibia_com"]
    g, slope = p["g"], p["slope"]
    return five_link_robot(
        "rabbit",
        torso=(torso_length, torso_mass, torso_com, torso_inertia),
        thigh=(femur_length, femur_mass, femur_com, femur_inertia),
        shin=(tibia_length, tibia_mass, tibia_com, tibia_inertia),
        g=g,
        slope=slope,
        source="Chevallereau et al. (2003) IEEE CSM 23(5) Table 2; centres of mass per "
        "Westervelt et al. (2007) Table 6.3",
    )


def default_gait(**changes: object) -> GaitSpec:
    """The default gait problem of RABBIT.

    Hybrid zero dynamics with Bezier virtual constraints of degree 5 on the
    four actuated joints (phase: the hip's position along the ground), 25
    Hermite-Simpson intervals, average speed 0.8 m/s with the step duration
    free in [0.3, 1.0] s, ``|u| <= 150`` N m, links within +-pi/2 of vertical
    and +-10 rad/s, the torso within +-0.3 rad, knees never hyperextended,
    friction coefficient 0.8, the swing foot above the ground at every
    collocation point and at least
    :func:`gaitopt.problems.mid_step_clearance` of the default legs
    (1/16 of 0.8 m, 5 cm) above it at mid-step (the optimum clears 18 cm, so
    the bound is not active), cost ``torque_squared_per_distance``.
    ``changes`` override any GaitSpec field.
    """
    spec = GaitSpec(
        speed=0.8,
        duration_bounds=(0.3, 1.0),
        torque_limit=150.0,
        default_angle_limits=(-math.pi / 2, math.pi / 2),
        angle_limits={"torso": (-0.3, 0.3)},
        velocity_limit=10.0,
        joint_limits={"stance_knee": (0.0, 2.5), "swing_knee": (0.0, 2.5)},
        mu=0.8,
        mid_step_clearance=mid_step_clearance(LEG_LENGTH),
        cost="torque_squared_per_distance",
        transcription="hermite-simpson",
        intervals=25,
        hzd=HZD(bezier_degree=5, phase="hip_position"),
    )
    return spec.replace(**changes) if changes else spec
