"""A seven-link planar biped with feet: a 70 kg, 1.75 m adult.

A torso (head, arms and trunk) on two legs of thigh, shin and foot; hips,
knees and ankles actuated: 7 DOF, 6 inputs. Coordinates, in order:
``stance_foot, stance_shin, stance_thigh, torso, swing_thigh, swing_shin,
swing_foot`` (absolute angles; see :mod:`gaitopt.model`).

Numbers: the anthropometric table of D. A. Winter, *Biomechanics and Motor
Control of Human Movement*, 4th ed., Wiley, 2009, Table 4.1 (segment mass /
total mass, centre of mass from the proximal end / segment length, radius of
gyration about the centre of mass / segment length; segment length / height
from its Figure 4.1), for a total mass M = 70 kg and a height H = 1.75 m:

=========  ==========================  =========  ======================  ==========
segment    length                      mass       centre of mass          inertia
=========  ==========================  =========  ======================  ==========
torso      0.288 H = 0.504 m           0.678 M    0.626 of it: 0.3155 m   2.966
           (hip to shoulder)           47.46 kg   above the hip           kg m^2
thigh      0.245 H = 0.42875 m         0.100 M    0.433: 0.1856 m         0.1343
                                       7.0 kg     below the hip
shin       0.246 H = 0.4305 m          0.0465 M   0.433: 0.1864 m         0.0550
                                       3.255 kg   below the knee
foot       ankle height 0.039 H =      0.0145 M   0.034 m below and       0.00625
           0.06825 m; length 0.152 H   1.015 kg   0.075 m ahead of the
           = 0.266 m                              ankle
=========  ==========================  =========  ======================  ==========

(inertia = mass x (gyration ratio x length)^2 about the centre of mass:
torso 0.496, thigh 0.323, shin 0.302, foot 0.475 of the distance from the
ankle to the second metatarsal head.) These are the numbers of
``examples/robots/seven_link.urdf``, whose import this preset equals to
rounding.

The foot link hangs from the ankle: its segment runs straight down to the
sole (its length is the ankle height) and its centre of mass lies off that
line (``com_normal``). Its sole carries three points, all on the ground
line at the link's distal end: the reference point under the ankle
(``feet``: ``stance_sole`` and ``swing_sole``), the heel 0.05 m behind it
and the toe 0.216 m ahead of it (``contacts``: ``st_heel``, ``st_toe``,
``sw_heel``, ``sw_toe``). The foot's length is ``heel_length +
toe_length``.

The default gait problem (:func:`default_gait`) is the flat-foot cycle: the
stance heel and toe on the ground until the sole strike, a gait of one
contact domain on which the robot is fully actuated, posed with margins (the
least normal force, torque headroom, swing clearance) for a real plant.
"""

from __future__ import annotations

import math

from gaitopt.model.robot import Contact, Link, RobotSpec
from gaitopt.optim.spec import GaitSpec

from ._params import GRAVITY, INERTIA, LENGTH, MASS, SLOPE, Param, check_parameters

PARAMETERS: dict[str, object] = {
    "torso_length": 0.504,
    "torso_mass": 47.46,
    "torso_com": 0.3155,
    "torso_inertia": 2.966,
    "thigh_length": 0.42875,
    "thigh_mass": 7.0,
    "thigh_com": 0.1856,
    "thigh_inertia": 0.1343,
    "shin_length": 0.4305,
    "shin_mass": 3.255,
    "shin_com": 0.1864,
    "shin_inertia": 0.055,
    "ankle_height": 0.06825,
    "foot_mass": 1.015,
    "foot_com": 0.034,
    "foot_com_forward": 0.075,
    "foot_inertia": 0.00625,
    "heel_length": 0.05,
    "toe_length": 0.216,
    "g": 9.81,
    "slope": 0.0,
}

_COM = Param(lo=0.0, hi=100.0, unit="m from the proximal joint, at most the link's length")
#: A horizontal distance on the sole from the point under the ankle, m.
_SOLE = Param(lo=0.0, hi=100.0, lo_open=True, unit="m along the sole from under the ankle")

#: The allowed values of each parameter (checked by :func:`robot`).
RANGES: dict[str, Param] = {
    "torso_length": LENGTH,
    "torso_mass": MASS,
    "torso_com": _COM,
    "torso_inertia": INERTIA,
    "thigh_length": LENGTH,
    "thigh_mass": MASS,
    "thigh_com": _COM,
    "thigh_inertia": INERTIA,
    "shin_length": LENGTH,
    "shin_mass": MASS,
    "shin_com": _COM,
    "shin_inertia": INERTIA,
    "ankle_height": LENGTH,
    "foot_mass": MASS,
    "foot_com": _COM,
    "foot_com_forward": Param(lo=-100.0, hi=100.0, unit="m ahead of the ankle"),
    "foot_inertia": INERTIA,
    "heel_length": _SOLE,
    "toe_length": _SOLE,
    "g": GRAVITY,
    "slope": SLOPE,
}

#: The default gait's least normal force of each contact (the heel, the toe), N.
MIN_NORMAL_FORCE = 100.0
#: The default gait's torque bound, N m: 20 N m below the evaluation plant's 150 N m.
TORQUE_LIMIT = 130.0
#: The default gait's least height of the swing heel and toe before the strike, m.
SWING_CLEARANCE = 0.015
#: The seven-link gaits' joint limits, rad: knees never hyperextended (0 to 2.5),
#: ankles within +-0.4.
JOINT_LIMITS: dict[str, tuple[float, float]] = {
    "stance_knee": (0.0, 2.5),
    "swing_knee": (0.0, 2.5),
    "stance_ankle": (-0.4, 0.4),
    "swing_ankle": (-0.4, 0.4),
}

#: The default robot's leg length (thigh + shin + ankle height), m.
LEG_LENGTH = 0.42875 + 0.4305 + 0.06825

SOURCE = (
    "D. A. Winter, Biomechanics and Motor Control of Human Movement, 4th ed., Wiley 2009, "
    "Table 4.1: a 70 kg, 1.75 m adult (the numbers of examples/robots/seven_link.urdf)"
)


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
    """The seven-link robot description, ankles actuated (see the module docstring).

    Raises
    ------
    ValueError
        For a parameter of the wrong type or out of its range (:data:`RANGES`),
        or a centre of mass beyond its link (``foot_com`` is measured down from
        the ankle, at most ``ankle_height``).
    """
    return seven_link_robot("seven_link", dict(locals()), actuated_ankles=True)


def seven_link_robot(
    problem: str, values: dict[str, object], *, actuated_ankles: bool
) -> RobotSpec:
    """The seven-link biped named ``problem`` from the parameters ``values``
    (every key of :data:`RANGES`), ankles actuated or passive."""
    p = check_parameters(problem, RANGES, values)
    ends = {
        "torso": "torso_length",
        "thigh": "thigh_length",
        "shin": "shin_length",
        "foot": "ankle_height",
    }
    for part, end in ends.items():
        if p[f"{part}_com"] > p[end]:
            raise ValueError(
                f"{part}_com: must lie in [0, {end} = {p[end]}] m, got {p[f'{part}_com']}"
            )

    def link(name: str, part: str, length: float, **kw: object) -> Link:
        return Link(
            name,
            length=length,
            mass=p[f"{part}_mass"],
            com=p[f"{part}_com"],
            inertia=p[f"{part}_inertia"],
            **kw,  # type: ignore[arg-type]
        )

    foot = {"com_normal": p["foot_com_forward"] or None, "actuated": actuated_ankles}
    links = (
        link(
            "stance_foot",
            "foot",
            p["ankle_height"],
            parent="stance_shin",
            joint="stance_ankle",
            **foot,
        ),
        link("stance_shin", "shin", p["shin_length"], parent="stance_thigh", joint="stance_knee"),
        link(
            "stance_thigh",
            "thigh",
            p["thigh_length"],
            parent="torso",
            offset=0.0,
            joint="stance_hip",
        ),
        link("torso", "torso", p["torso_length"], direction="up"),
        link(
            "swing_thigh", "thigh", p["thigh_length"], parent="torso", offset=0.0, joint="swing_hip"
        ),
        link("swing_shin", "shin", p["shin_length"], parent="swing_thigh", joint="swing_knee"),
        link(
            "swing_foot",
            "foot",
            p["ankle_height"],
            parent="swing_shin",
            joint="swing_ankle",
            **foot,
        ),
    )
    feet = (Contact("stance_sole", "stance_foot"), Contact("swing_sole", "swing_foot"))
    heel, toe = -p["heel_length"], p["toe_length"]
    contacts = (
        Contact("st_heel", "stance_foot", normal=heel),
        Contact("st_toe", "stance_foot", normal=toe),
        Contact("sw_heel", "swing_foot", normal=heel),
        Contact("sw_toe", "swing_foot", normal=toe),
    )
    return RobotSpec(
        name=problem,
        links=links,
        feet=feet,
        contacts=contacts,
        g=p["g"],
        slope=p["slope"],
        source=SOURCE + ("" if actuated_ankles else "; ankles passive"),
    )


def default_gait(**changes: object) -> GaitSpec:
    """The default gait problem of the seven-link biped: a flat-foot walking cycle.

    One contact domain, ``"flat"``: the stance heel and toe on the ground
    (:meth:`gaitopt.hybrid.HybridGait.flat_foot`), until the swing heel and toe
    touch down together (a sole strike), the impact and the relabelling. On
    it the robot is fully actuated (six torques for the six angles the flat
    foot leaves free), so the joint-space laws apply as they are
    (:mod:`gaitopt.controllers.joint_space`).

    The gait is posed with margins meant for a real plant (the evaluation's
    150 N m actuator limit, sensor noise, 1 kHz sampled controllers; enough for
    computed torque, not yet for the other families, see below): each
    contact's normal force at least :data:`MIN_NORMAL_FORCE` (100 N, against
    the 1 N of a bare solve, so that a torque error does not lift the heel or
    the toe), ``|u| <=``
    :data:`TORQUE_LIMIT` (130 N m: 20 N m of headroom below the plant's limit
    for the feedback), the swing heel and toe at least :data:`SWING_CLEARANCE`
    (1.5 cm)
    above the ground until the strike, every link within +-pi/2 of vertical
    and the torso within +-0.3 rad, rates within 3 rad/s, knees never
    hyperextended, ankles within +-0.4 rad, friction coefficient 0.8. An
    average 0.4 m/s, the step's duration free in [0.6, 1.2] s, cost
    ``torque_squared_per_distance``, 24 Hermite-Simpson intervals. It solves
    from the generic guess (optimal in about 6 s in the virtual machine: 0.48 m
    in 1.2 s, the least normal force and the torque bound active). On the
    ideal plant the default ``ComputedTorque()`` (continuous) walks it 20
    steps (``tests/test_seven_link_walk.py``); under the evaluation's plant
    computed torque sampled at 1 kHz walks it, the other families as
    published fall (see "seven_link" in ``docs/evaluation.md``).
    ``changes`` override any GaitSpec field.
    """
    from gaitopt.hybrid import HybridGait

    hybrid = HybridGait.flat_foot(
        robot(), min_normal_force=MIN_NORMAL_FORCE, clearance=SWING_CLEARANCE
    )
    spec = GaitSpec(
        speed=0.4,
        duration_bounds=(0.6, 1.2),
        torque_limit=TORQUE_LIMIT,
        default_angle_limits=(-math.pi / 2, math.pi / 2),
        angle_limits={"torso": (-0.3, 0.3)},
        velocity_limit=3.0,
        joint_limits=JOINT_LIMITS,
        mu=0.8,
        cost="torque_squared_per_distance",
        transcription="hermite-simpson",
        intervals=24,
        hybrid=hybrid,
    )
    return spec.replace(**changes) if changes else spec


def heel_toe_gait(robot_spec: RobotSpec | None = None, **changes: object) -> GaitSpec:
    """seven_link's heel-toe gait problem: a foot that lands on its heel, rolls flat
    and pushes off from its toe (``HybridGait.heel_toe``), posed so that its optimum
    walks in closed loop.

    The cycle, in the NLP's order: ``flat`` (the stance heel and toe on the
    ground, 12 Hermite-Simpson intervals, 0.3 to 0.8 s), the heel's lift-off and
    release into ``toe`` (on the toe alone, 8 intervals, 0.1 to 0.3 s), the
    swing heel's strike with impact and relabelling into ``heel`` (on the heel
    alone, 6 intervals, 0.05 to 0.15 s), the toe's strike with impact back into
    ``flat``. The bounds keep the under-actuated toe and heel domains short (with
    looser ones the optimum spends most of the step on its toe, where the closed
    loop drifts: its foot's rotation is not tracked) and the heel domain on a mesh
    of its own.

    Every domain: friction coefficient 0.8, a least normal force of 20 N on each
    contact on the ground, the swing heel and toe 1 cm above the ground. An
    average 0.6 m/s over a step of 0.7 to 1.1 s (its length free), ``|u| <= 200``
    N m (headroom for feedback below the peak a looser bound lets it use), joint rates within
    3 rad/s, the knees within 0 to 2.5 rad, the ankles within +-0.4 rad, the
    torso within +-0.3 rad, cost ``torque_squared_per_distance``; Ipopt at most
    3000 iterations and 600 s of CPU time. From the generic guess the optimum
    (about 1350 iterations) is a step of 0.615 m in 1.026 s: flat 0.726 s, toe
    0.150 s, heel 0.150 s (at its bound), cost 5971, peak torque 160 N m.

    Parameters
    ----------
    robot_spec : RobotSpec, optional
        The robot whose contacts the cycle names (default: :func:`robot`).
    **changes
        Override any GaitSpec field.
    """
    import dataclasses

    from gaitopt.hybrid import HybridGait

    spec = default_gait(
        speed=0.6,
        duration_bounds=(0.7, 1.1),
        torque_limit=200.0,
        intervals=12,
        domain_intervals=(12, 8, 6),
        domain_durations=((0.3, 0.8), (0.1, 0.3), (0.05, 0.15)),
        joint_limits=JOINT_LIMITS,
        hybrid=HybridGait.heel_toe(
            robot() if robot_spec is None else robot_spec, min_normal_force=20.0, clearance=0.01
        ),
    )
    spec = spec.replace(solver=dataclasses.replace(spec.solver, max_iter=3000, max_cpu_time=600.0))
    return spec.replace(**changes) if changes else spec
