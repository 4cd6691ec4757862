"""Shared builder of the five-link planar walker topology (torso and two two-link legs)."""

from __future__ import annotations

from gaitopt.model.robot import Contact, Link, RobotSpec
from gaitopt.optim.defaults import MID_STEP_CLEARANCE_RATIO, mid_step_clearance

__all__ = ["MID_STEP_CLEARANCE_RATIO", "five_link_robot", "mid_step_clearance"]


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
