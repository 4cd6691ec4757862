"""The robot and its physics: description, symbolic derivation, the BipedModel, generated C.

=============================  ================================================
:mod:`~gaitopt.model.robot`    frozen, validated robot descriptions (TOML/JSON)
:mod:`~gaitopt.model.urdf`     planar bipeds imported from URDF files
:mod:`~gaitopt.model.biped`    :func:`build_model`: M, C, G, B, kinematics,
                               energy, the impact map; the conventions
:mod:`~gaitopt.model.contact`  contact domains: constrained dynamics, contact
                               wrench, centre of pressure, impact and release
:mod:`~gaitopt.model.bezier`   Bezier polynomials of the virtual constraints
:mod:`~gaitopt.model.codegen`  generated C, compiled and cached on disk
=============================  ================================================
"""

from .biped import MODEL_FORMAT, BipedModel, build_model, model_hash
from .robot import Contact, Link, PointMass, RobotSpec, load_robot

__all__ = [
    "MODEL_FORMAT",
    "BipedModel",
    "Contact",
    "Link",
    "PointMass",
    "RobotSpec",
    "build_model",
    "load_robot",
    "model_hash",
]
