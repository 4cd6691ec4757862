"""Shared builder of the five-link planar walker topology (torso and two two-link legs)."""

from __future__ import annotations

from gaitopt.model.robot import Contact, Link, RobotSpec


def five_link_robot(
    name: str,
    *,
    torso: tuple[float, float, float, float],
    thigh: tuple[float, float, float, float],
    shin: tuple[float, float, float, float],
    g: float,
    slope: float,
    source: str,
) -> RobotSpec:
    """A torso on two legs of thigh and shin, knees and hips actuated, point feet.

    Each link is given as ``(length, mass, com, inertia)`` with ``com`` the
    distance from the proximal joint (the hip for the torso and the thighs,
    the knee for the shins) and ``inertia`` about the centre of mass.
    Coordinates, in order: ``stance_shin, stance_thigh, torso, swing_thigh,
    swing_shin`` (absolute angles, see :mod:`gaitopt.model`).
    """

    def link(nm: str, spec: tuple[float, float, float, float], **kw: object) -> Link:
        length, mass, com, inertia = spec
        return Link(nm, length=length, mass=mass, com=com, inertia=inertia, **kw)  # type: ignore[arg-type]

    links = (
        link("stance_shin", shin, parent="stance_thigh", joint="stance_knee"),
        link("stance_thigh", thigh, parent="torso", offset=0.0, joint="stance_hip"),
        link("torso", torso, direction="up"),
        link("swing_thigh", thigh, parent="torso", offset=0.0, joint="swing_hip"),
        link("swing_shin", shin, parent="swing_thigh", joint="swing_knee"),
    )
    feet = (Contact("stance_foot", "stance_shin"), Contact("swing_foot", "swing_shin"))
    return RobotSpec(name=name, links=links, feet=feet, g=g, slope=slope, source=source)


#: The default swing-foot clearance at mid-step of the presets with knees, as a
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


def mid_step_clearance(leg_length: float) -> float:
    """The default mid-step clearance of a walker with knees, m: the ratio times the leg."""
    return MID_STEP_CLEARANCE_RATIO * leg_length
