"""Bad input at the Python API: every case is a ValueError whose message names the
field (or the file) and what it accepts, never a TypeError, a RecursionError or a
value silently coerced; the valid forms still work (the positive controls).

The cases are grouped by class: wrong types (never coerced), preset parameters,
simulation arguments, warm-start guesses, nested spec fields, robot files,
callable costs, impossible numbers and messages that describe the actual
problem. Nothing here solves a gait; the only closed loop is the passive compass
gait's, which other modules compile too.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pytest

import gaitopt
from gaitopt import (
    HZD,
    Contact,
    FallLimits,
    GaitSpec,
    JointTorque,
    Link,
    ParameterFault,
    Plant,
    PointMass,
    PushForce,
    RobotSpec,
    Rollout,
    SimSettings,
    SolverOptions,
    find_limit_cycle,
    load_robot,
    optimize_gait,
    problems,
    rollouts,
    simulate,
)
from gaitopt._util.validate import WrongType
from gaitopt.controllers import PD, AdaptiveSlidingMode, RecurrentRBF, SlidingMode
from gaitopt.optim.guess import check_guess
from gaitopt.optim.spec import check_cost
from gaitopt.problems import scenarios

#: Near the compass gait's passive cycle (post-impact state).
X0 = [-0.2187, 0.3234, 1.0918, 0.3772]


def _deep(n: int) -> list:
    """A list nested ``n`` deep (its repr overflows the stack)."""
    out: list = []
    cur = out
    for _ in range(n):
        cur.append([])
        cur = cur[0]
    return out


def _fake_gait(model: gaitopt.BipedModel, **changes: Any) -> gaitopt.Gait:
    """A well-formed gait of ``model`` on a 2-interval trapezoidal mesh (not a solution)."""
    z = np.zeros((model.nq, 3))
    gait = gaitopt.Gait(
        status="optimal",
        success=True,
        message="fake",
        cost=1.0,
        iterations=1,
        timing={"setup": 0.0, "solve": 0.0, "evaluation": 0.0, "total": 0.0},
        spec=GaitSpec(step_length=0.3),
        robot=model.robot,
        model_hash=model.hash,
        scheme="trapezoidal",
        degree=1,
        intervals=2,
        duration=0.5,
        t=np.array([0.0, 0.25, 0.5]),
        q=z,
        dq=z,
        ddq=z,
        t_u=np.array([0.0, 0.25, 0.5]),
        u=np.zeros((model.nu, 3)),
        x_minus=np.zeros(2 * model.nq),
        x_plus=np.zeros(2 * model.nq),
        impulse=np.zeros(2),
        metrics={},
        constraint_violation=0.0,
    )
    return dataclasses.replace(gait, **changes)


def _link(**kw: Any) -> Link:
    return Link(**{"name": "a", "length": 1.0, "mass": 1.0, "com": 0.5, **kw})


def _robot_dict(**link0: Any) -> dict[str, Any]:
    data = problems.get("compass_gait").to_dict()
    data["links"][0].update(link0)
    return data


@dataclasses.dataclass
class Ctx:
    """What a case needs: the session's models, a hip-actuated compass gait model and a
    scratch folder."""

    models: dict[str, gaitopt.BipedModel]
    actuated: gaitopt.BipedModel
    tmp: Path

    @property
    def cg(self) -> gaitopt.BipedModel:
        return self.models["compass_gait"]

    def write(self, name: str, text: str | bytes) -> Path:
        path = self.tmp / name
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text)
        return path


_ACTUATED: dict[str, gaitopt.BipedModel] = {}


@pytest.fixture
def ctx(models: dict[str, gaitopt.BipedModel], tmp_path: Path) -> Ctx:
    if "cg" not in _ACTUATED:
        _ACTUATED["cg"] = gaitopt.build_model(problems.default_problem("compass_gait")[0])
    return Ctx(models, _ACTUATED["cg"], tmp_path)


def _spec(**kw: Any) -> GaitSpec:
    return problems.default_gait("compass_gait", **kw)


Case = tuple[str, Callable[[Ctx], Any], str]

# ------------------------------------------------- 1. wrong types, never coerced
COERCION: list[Case] = [
    ("link-mass-bool", lambda c: _link(mass=True), r"links\['a'\]\.mass: must be a real number"),
    ("link-length-str", lambda c: _link(length="1.0"), r"links\['a'\]\.length: must be a real"),
    ("link-actuated-str", lambda c: _link(actuated="no"), r"actuated: must be true or false"),
    ("link-actuated-int", lambda c: _link(actuated=1), r"actuated: must be true or false"),
    ("link-direction", lambda c: _link(direction=1), r"direction: must be 'down' or 'up'"),
    (
        "pointmass-str",
        lambda c: PointMass("h", "a", 0.0, "1"),
        r"point_masses\['h'\]\.mass: must be a real number > 0 kg",
    ),
    (
        "contact-bool",
        lambda c: Contact("f", "a", True),
        r"feet\['f'\]\.distance: must be a real number",
    ),
    ("robot-g-str", lambda c: c.cg.robot.replace(g="9.81"), r"^g: must be a real number > 0"),
    (
        "dict-mass-str",
        lambda c: RobotSpec.from_dict(_robot_dict(mass="7.7")),
        r"links\['stance_leg'\]\.mass: must be a real number >= 0 kg, got '7\.7'",
    ),
    (
        "dict-links-dict",
        lambda c: RobotSpec.from_dict({**_robot_dict(), "links": {"a": 1}}),
        r"^links: must be a list of Link",
    ),
    (
        "robot-links-set",
        lambda c: RobotSpec("r", set(c.cg.robot.links), c.cg.robot.feet),
        r"^links: must be a list of Link",
    ),
    (
        "dict-missing-key",
        lambda c: RobotSpec.from_dict({**_robot_dict(), "links": [{"name": "a", "length": 1}]}),
        r"links\[0\]: missing required keys \['mass', 'com'\]",
    ),
    (
        "compass-actuated-str",
        lambda c: problems.get("compass_gait", actuated="no"),
        r"^actuated: must be true or false",
    ),
    (
        "compass-actuated-int",
        lambda c: problems.get("compass_gait", actuated=1),
        r"^actuated: must be true or false",
    ),
    (
        "bounds-dict",
        lambda c: _spec(duration_bounds={0.3: 1, 1.0: 2}),
        r"^duration_bounds: must be a pair \(low, high\)",
    ),
    (
        "bounds-set",
        lambda c: _spec(duration_bounds={0.3, 1.0}),
        r"^duration_bounds: must be a pair",
    ),
    ("bounds-str", lambda c: _spec(duration_bounds="ab"), r"^duration_bounds: must be a pair"),
    ("torque-dict", lambda c: _spec(torque_limit={100: 1}), r"^torque_limit: must be a number > 0"),
    ("torque-bool", lambda c: _spec(torque_limit=True), r"^torque_limit: must be a number > 0"),
    ("torque-str", lambda c: _spec(torque_limit="150"), r"^torque_limit: must be a number > 0"),
    ("step-bool", lambda c: _spec(step_length=True), r"^step_length: must be a number > 0"),
    ("duration-bool", lambda c: _spec(duration=True), r"^duration: must be a number > 0"),
    ("intervals-float", lambda c: _spec(intervals=20.0), r"^intervals: must be an integer in \[2"),
    ("intervals-bool", lambda c: _spec(intervals=True), r"^intervals: must be an integer in \[2"),
    (
        "angle-limits-dict",
        lambda c: _spec(angle_limits={"stance_leg": {0: 1, 1: 2}}),
        r"^angle_limits\['stance_leg'\]: must be a pair",
    ),
    ("mu-str", lambda c: _spec(mu="0.8"), r"^mu: must be a number > 0"),
    ("solver-iter-bool", lambda c: SolverOptions(max_iter=True), r"^solver\.max_iter: must be an"),
    ("solver-tol-str", lambda c: SolverOptions(tol="1e-8"), r"^solver\.tol: must be a number > 0"),
    (
        "solver-compile-bool",
        lambda c: SolverOptions(compile=True),
        r"^solver\.compile: must be 'auto', 'yes' or 'no'",
    ),
    ("solver-print-float", lambda c: SolverOptions(print_level=1.0), r"^solver\.print_level"),
    ("hzd-degree-float", lambda c: HZD(bezier_degree=5.0), r"^hzd\.bezier_degree: must be an"),
    ("settings-h-bool", lambda c: SimSettings(h=True), r"^h: must be a finite number > 0"),
    ("settings-chunk-float", lambda c: SimSettings(chunk=2.5), r"^chunk: must be an integer in"),
    ("settings-steps-str", lambda c: SimSettings(max_steps="3"), r"^max_steps: must be an integer"),
    ("settings-fall-dict", lambda c: SimSettings(fall={}), r"^fall: must be a FallLimits"),
    ("fall-bool", lambda c: FallLimits(torso_angle=True), r"^FallLimits\.torso_angle: must be"),
    ("plant-delay-bool", lambda c: Plant(delay=True), r"^Plant\.delay: must be an integer >= 0"),
    ("pd-kp-bool", lambda c: PD(kp=True), r"^kp: must be a number > 0"),
    ("pd-kd-str", lambda c: PD(kd="30"), r"^kd: must be a number > 0"),
    ("pd-kp-list-bool", lambda c: PD(kp=[1.0, True]), r"^kp: must be numbers > 0"),
    ("pd-ff-str", lambda c: PD(feedforward="no"), r"^feedforward: must be true or false"),
    ("pd-sample-list", lambda c: PD(sample_time=[1e-3, 2e-3]), r"^sample_time: must be a number"),
    ("smc-phi-str", lambda c: SlidingMode(phi="0.05"), r"^phi: must be a number > 0"),
    (
        "rbf-bounds-dict",
        lambda c: RecurrentRBF(m_bounds={-3: 0, 3: 1}),
        r"^m_bounds: must be a pair",
    ),
    (
        "asmc-deadzone-str",
        lambda c: AdaptiveSlidingMode(dead_zone="yes"),
        r"^dead_zone: must be a bool",
    ),
    ("torque-amp-str", lambda c: JointTorque(amplitude="1"), r"^JointTorque\.amplitude: must be"),
    ("torque-joints-str", lambda c: JointTorque(joints="hip"), r"^JointTorque\.joints: must be a"),
    ("push-set", lambda c: PushForce(force={1.0, 2.0}), r"^PushForce\.force: must be a pair"),
    ("push-dict", lambda c: PushForce(force={"x": 1, "y": 2}), r"^PushForce\.force: must be a"),
    ("fault-param-int", lambda c: ParameterFault(param=3), r"^ParameterFault\.param: must be a"),
    ("fault-scale-bool", lambda c: ParameterFault(scale=True), r"^ParameterFault\.scale: must be"),
    (
        "scenario-disturbances-str",
        lambda c: scenarios.Scenario("s", "d", disturbances="push"),
        r"^Scenario\.disturbances: must be a list or tuple",
    ),
    (
        "scenario-force-str",
        lambda c: scenarios.get("push", force="50"),
        r"^force: must be a number",
    ),
    ("scenario-point-int", lambda c: scenarios.get("push", point=1), r"^point: must be a string"),
    ("joints-empty", lambda c: JointTorque(joints=[]), r"^JointTorque\.joints: must name at least"),
    ("plant-2d", lambda c: Plant(viscous=np.zeros((2, 2))), r"^Plant\.viscous: must be a number"),
    ("mass-huge-int", lambda c: _link(mass=10**400), r"^links\['a'\]\.mass: must be finite"),
    ("spec-huge-int", lambda c: _spec(mu=10**400), r"^mu: must be finite"),
    ("gain-huge-int", lambda c: PD(kp=10**400), r"^kp: must be finite numbers > 0"),
    ("gain-matrix", lambda c: PD(kp=np.zeros((2, 2))), r"^kp: must be > 0, got array\("),
    (
        "limits-deep",
        lambda c: _spec(angle_limits=_deep(5000)),
        r"^angle_limits: must be a mapping of name to \(low, high\)",
    ),
    ("scenario-deep", lambda c: scenarios.get("push", force=_deep(5000)), r"^force: nested too"),
    ("pd-ff-deep", lambda c: PD(feedforward=_deep(5000)), r"^feedforward: must be true or false"),
]

# ----------------------------------------------------- 2. preset parameters
PRESETS: list[Case] = [
    (
        "torso-none",
        lambda c: problems.get("five_link", torso_length=None),
        r"^torso_length: must be a finite number in \(0, 100\] \(m\), got None",
    ),
    (
        "thigh-mass-str",
        lambda c: problems.get("five_link", thigh_mass="13"),
        r"^thigh_mass: must be a finite number in \(0, 10000\] \(kg\), got '13'",
    ),
    (
        "shin-inertia-negative",
        lambda c: problems.get("five_link", shin_inertia=-1.0),
        r"^shin_inertia: must be a finite number in \[0, 10000\] \(kg m\^2\), got -1\.0",
    ),
    (
        "torso-inertia-str",
        lambda c: problems.get("five_link", torso_inertia="rod"),
        r"^torso_inertia: must be a finite number in \[0, 10000\] .*or None for the default",
    ),
    (
        "rabbit-com",
        lambda c: problems.get("rabbit", tibia_com=1.0),
        r"^tibia_com: must lie in \[0, tibia_length = 0\.4\] m",
    ),
    (
        "rabbit-g-none",
        lambda c: problems.get("rabbit", g=None),
        r"^g: must be a finite number in \(0, 100\] \(m/s\^2\), got None",
    ),
    (
        "compass-m-nan",
        lambda c: problems.get("compass_gait", m=math.nan),
        r"^m: must be a finite number in \(0, 10000\] \(kg\), got nan",
    ),
    (
        "compass-unknown",
        lambda c: problems.get("compass_gait", leg=1.0),
        r"^leg: unknown parameter of problem 'compass_gait'; known parameters: m, m_h, a, b",
    ),
    (
        "unknown-problem",
        lambda c: problems.get("hexapod"),
        r"unknown problem 'hexapod'; known problems: compass_gait, five_link, rabbit",
    ),
    (
        "torso-length-huge",
        lambda c: problems.get("five_link", torso_length=1e308),
        r"^torso_length: must be a finite number in \(0, 100\] \(m\), got 1e\+308",
    ),
    ("problem-none", lambda c: problems.get(None), r"unknown problem None; known problems"),
    (
        "default-gait-unknown",
        lambda c: problems.default_gait("five_link", colour=1),
        r"^colour: unknown GaitSpec field; fields: step_length",
    ),
    (
        "unknown-scenario",
        lambda c: scenarios.get("storm"),
        r"unknown scenario 'storm'; known scenarios: nominal",
    ),
    (
        "scenario-unknown-parameter",
        lambda c: scenarios.get("push", strength=1.0),
        r"^strength: unknown parameter of scenario 'push'; known parameters: start, force",
    ),
]

# ---------------------------------------------------- 3. simulate's arguments
SIMULATE: list[Case] = [
    (
        "scenario-str",
        lambda c: simulate(c.cg, x0=X0, scenario="push"),
        r"^scenario: must be a Scenario \(problems\.scenarios\.get\(name\)\) or None, got str",
    ),
    (
        "scenario-int",
        lambda c: simulate(c.cg, x0=X0, scenario=42),
        r"^scenario: must be a Scenario",
    ),
    (
        "disturbances-str",
        lambda c: simulate(c.cg, x0=X0, disturbances="push"),
        r"^disturbances: must be a list or tuple of JointTorque, PushForce",
    ),
    (
        "disturbances-item",
        lambda c: simulate(c.cg, x0=X0, disturbances=[1]),
        r"^disturbances\[0\]: unknown disturbance 1",
    ),
    (
        "faults-single",
        lambda c: simulate(c.cg, x0=X0, faults=ParameterFault()),
        r"^faults: must be a list or tuple of ParameterFault",
    ),
    (
        "settings-dict",
        lambda c: simulate(c.cg, x0=X0, settings={"h": 1e-3}),
        r"^settings: expected a SimSettings",
    ),
    ("plant-str", lambda c: simulate(c.cg, x0=X0, plant="ideal"), r"^plant: expected a Plant"),
    (
        "controller-str",
        lambda c: simulate(c.cg, "pd", x0=X0),
        r"^controller: expected a Controller",
    ),
    (
        "reference-str",
        lambda c: simulate(c.cg, None, "gait.h5", x0=X0),
        r"^reference: expected a Reference, a Gait or None",
    ),
    ("model-str", lambda c: simulate("compass_gait", x0=X0), r"^model: expected a BipedModel"),
    (
        "reference-other-robot",
        lambda c: simulate(c.cg, None, _fake_gait(c.models["five_link"])),
        r"^reference: a gait of robot 'five_link' \(model \w+\) does not fit this model of "
        r"robot 'compass_gait'",
    ),
    (
        "rollouts-settings",
        lambda c: rollouts(c.cg, None, [Rollout(None, 1.0, x0=X0)], settings={"h": 1e-3}),
        r"^settings: expected a SimSettings",
    ),
]

# ------------------------------------------------------ 4. warm-start guesses
GUESSES: list[Case] = [
    (
        "guess-other-robot",
        lambda c: optimize_gait(c.actuated, _spec(), guess=_fake_gait(c.models["five_link"])),
        r"^guess: a gait of robot 'five_link' \(coordinates stance_shin.*\) cannot warm-start "
        r"the model of robot 'compass_gait' \(coordinates stance_leg, swing_leg",
    ),
    (
        "guess-passive-robot",
        lambda c: optimize_gait(c.actuated, _spec(), guess=_fake_gait(c.cg)),
        r"^guess: a gait of robot 'compass_gait' .*inputs none.* inputs hip_joint",
    ),
    (
        "guess-path",
        lambda c: optimize_gait(c.actuated, _spec(), guess="gait.h5"),
        r"^guess: must be a Gait .* or None, got str",
    ),
    (
        "guess-array",
        lambda c: optimize_gait(c.actuated, _spec(), guess=np.zeros(4)),
        r"^guess: must be a Gait",
    ),
    (
        "guess-q-shape",
        lambda c: optimize_gait(
            c.actuated, _spec(), guess=_fake_gait(c.actuated, q=np.zeros((2, 2)))
        ),
        r"^guess\.q: has shape \(2, 2\), but the model of robot 'compass_gait' needs \(2, 3\)",
    ),
    (
        "guess-u-shape",
        lambda c: optimize_gait(
            c.actuated, _spec(), guess=_fake_gait(c.actuated, u=np.zeros((2, 3)))
        ),
        r"^guess\.u: has shape \(2, 3\), but .* needs \(1, 3\)",
    ),
    (
        "guess-dq-nan",
        lambda c: optimize_gait(
            c.actuated, _spec(), guess=_fake_gait(c.actuated, dq=np.full((2, 3), np.nan))
        ),
        r"^guess\.dq: must be finite, got nan at flat index 0",
    ),
    (
        "guess-duration",
        lambda c: optimize_gait(c.actuated, _spec(), guess=_fake_gait(c.actuated, duration=-1.0)),
        r"^guess\.duration: must be a finite number > 0 s, got -1\.0",
    ),
    ("model-not-model", lambda c: optimize_gait("cg", _spec()), r"^model: expected a BipedModel"),
    ("spec-dict", lambda c: optimize_gait(c.actuated, {"step_length": 0.5}), r"^spec: expected"),
]

# --------------------------------------------------------- 5. nested spec fields
NESTED: list[Case] = [
    (
        "hzd-unknown-key",
        lambda c: GaitSpec(step_length=0.5, hzd={"bezier": 5}),
        r"^hzd: unknown keys \['bezier'\]; allowed: \['bezier_degree', 'max_delta2', 'phase'\]",
    ),
    (
        "hzd-int",
        lambda c: GaitSpec(step_length=0.5, hzd=5),
        r"^hzd: must be an HZD\(\.\.\.\) or a mapping with keys \{bezier_degree, phase, "
        r"max_delta2\} or None",
    ),
    ("hzd-str", lambda c: GaitSpec(step_length=0.5, hzd="hip_position"), r"^hzd: must be an HZD"),
    ("hzd-int-key", lambda c: GaitSpec(step_length=0.5, hzd={1: 2}), r"^hzd: keys must be strings"),
    (
        "solver-unknown-key",
        lambda c: GaitSpec(step_length=0.5, solver={"tolerance": 1e-6}),
        r"^solver: unknown keys \['tolerance'\]; allowed: \['compile', 'constr_viol_tol'",
    ),
    (
        "solver-str",
        lambda c: GaitSpec(step_length=0.5, solver="ipopt"),
        r"^solver: must be a SolverOptions\(\.\.\.\) or a mapping with keys \{tol, ",
    ),
    ("cost-int", lambda c: GaitSpec(step_length=0.5, cost=5), r"^cost: must be one of .* callable"),
    (
        "from-dict-hzd",
        lambda c: GaitSpec.from_dict({**_spec().to_dict(), "hzd": {"bezier": 5}}),
        r"^hzd: unknown keys \['bezier'\]",
    ),
    (
        "from-dict-bounds-dict",
        lambda c: GaitSpec.from_dict({**_spec().to_dict(), "duration_bounds": {"0.3": 1}}),
        r"^duration_bounds: must be a pair",
    ),
    ("from-dict-list", lambda c: GaitSpec.from_dict([1, 2]), r"^gait spec: must be a mapping"),
    (
        "from-dict-unknown",
        lambda c: GaitSpec.from_dict({**_spec().to_dict(), "colour": 1}),
        r"^gait spec: unknown keys \['colour'\]",
    ),
    ("replace-unknown", lambda c: _spec().replace(colour=1), r"^colour: unknown GaitSpec field"),
    (
        "with-link-unknown",
        lambda c: c.cg.robot.with_link("swing_leg", colour=1),
        r"^links\['swing_leg'\]: unknown fields \['colour'\]; allowed: \['actuated'",
    ),
]

# ------------------------------------------------------------ 6. robot files
FILES: list[Case] = [
    (
        "json-deep",
        lambda c: load_robot(c.write("deep.json", "[" * 100_000 + "]" * 100_000)),
        r"deep\.json: nested too deeply",
    ),
    (
        "toml-deep",
        lambda c: load_robot(c.write("deep.toml", "a = " + "[" * 100_000 + "]" * 100_000)),
        r"deep\.toml: nested too deeply",
    ),
    (
        "json-deep-value",
        lambda c: load_robot(
            c.write("value.json", json.dumps({**_robot_dict(), "g": [[[[[[[[[[1]]]]]]]]]]}))
        ),
        r"value\.json: robot description: nested too deeply \(more than 8 levels\)",
    ),
    (
        "json-huge",
        lambda c: load_robot(c.write("huge.json", b" " * (10 * 1024 * 1024 + 1))),
        r"huge\.json: too large for a robot description \(more than 10485760 bytes\)",
    ),
    (
        "json-not-utf8",
        lambda c: load_robot(c.write("latin.json", b"\xff\xfe")),
        r"latin\.json: not UTF-8 text",
    ),
    ("json-invalid", lambda c: load_robot(c.write("x.json", "{")), r"x\.json: not valid JSON"),
    (
        "toml-invalid",
        lambda c: load_robot(c.write("x.toml", "a = = 1")),
        r"x\.toml: not valid TOML",
    ),
    (
        "json-list",
        lambda c: load_robot(c.write("list.json", "[1, 2]")),
        r"list\.json: robot description: expected a table/object, got list",
    ),
    (
        "json-mass-str",
        lambda c: load_robot(c.write("m.json", json.dumps(_robot_dict(mass="7.7")))),
        r"m\.json: links\['stance_leg'\]\.mass: must be a real number >= 0 kg, got '7\.7'",
    ),
    (
        "json-actuated-int",
        lambda c: load_robot(
            c.write(
                "a.json",
                json.dumps(
                    {
                        **_robot_dict(),
                        "links": [
                            _robot_dict()["links"][0],
                            {**_robot_dict()["links"][1], "actuated": 1},
                        ],
                    }
                ),
            )
        ),
        r"a\.json: links\['swing_leg'\]\.actuated: must be true or false",
    ),
    ("path-int", lambda c: load_robot(3), r"^path: must be a str or os\.PathLike"),
    (
        "json-too-many-links",
        lambda c: load_robot(
            c.write("many.json", json.dumps({**_robot_dict(), "links": [{}] * 101}))
        ),
        r"many\.json: links: at most 100 entries, got 101",
    ),
]


# ----------------------------------------------------------- 7. callable costs
def _cost_case(cost: Callable[..., Any]) -> Callable[[Ctx], Any]:
    return lambda c: optimize_gait(c.actuated, _spec(cost=cost))


COSTS: list[Case] = [
    (
        "cost-str",
        _cost_case(lambda q, dq, u: "x"),
        r"^cost: the callable must return a scalar CasADi expression of \(q, dq, u\), got str",
    ),
    (
        "cost-bool",
        _cost_case(lambda q, dq, u: True),
        r"^cost: the callable must return a scalar CasADi expression",
    ),
    (
        "cost-vector",
        _cost_case(lambda q, dq, u: q),
        r"^cost: the callable must return a scalar \(1 x 1\) expression, got shape \(2, 1\)",
    ),
    ("cost-nan", _cost_case(lambda q, dq, u: math.nan), r"^cost: the callable returned a constant"),
    (
        "cost-nan-expression",
        _cost_case(lambda q, dq, u: ca.sqrt(-ca.sumsqr(u) - 1.0)),
        r"^cost: the expression evaluates to NaN at a generic point",
    ),
    (
        "cost-raises",
        _cost_case(lambda q, dq, u: 1 / 0),
        r"^cost: the callable raised ZeroDivisionError on symbolic \(q, dq, u\) of sizes \(2, 2, 1",
    ),
    (
        "cost-free-symbol",
        _cost_case(lambda q, dq, u: ca.SX.sym("z")),
        r"^cost: the expression depends on symbols other than its arguments",
    ),
    (
        "cost-arity",
        lambda c: _spec(cost=lambda q, dq: 1.0),
        r"^cost: a callable cost must take three arguments cost\(q, dq, u\)",
    ),
]

# ------------------------------------------------------- 8. impossible numbers
NUMBERS: list[Case] = [
    (
        "t-final-below-h",
        lambda c: simulate(c.cg, x0=X0, t_final=0.01, h=0.5),
        r"^t_final: must be >= h = 0\.5 s \(at least one integration step\), got 0\.01",
    ),
    ("t-final-bool", lambda c: simulate(c.cg, x0=X0, t_final=True), r"^t_final: must be a finite"),
    (
        "t-final-huge",
        lambda c: simulate(c.cg, x0=X0, t_final=1e12),
        r"^t_final: at most 1e\+08 steps of h = 0\.001 s",
    ),
    (
        "rtol-negative",
        lambda c: simulate(c.cg, x0=X0, rtol=-1),
        r"^rtol: must be a finite number > 0",
    ),
    ("rtol-one", lambda c: SimSettings(rtol=2.0), r"^rtol: must be a finite number > 0 and < 1"),
    ("atol-nan", lambda c: simulate(c.cg, x0=X0, atol=math.nan), r"^atol: must be a finite number"),
    ("event-tol-zero", lambda c: simulate(c.cg, x0=X0, event_tol=0.0), r"^event_tol: must be a"),
    ("h-inf", lambda c: simulate(c.cg, x0=X0, h=math.inf), r"^h: must be a finite number > 0"),
    ("max-steps-zero", lambda c: simulate(c.cg, x0=X0, max_steps=0), r"^max_steps: must be an"),
    ("chunk-huge", lambda c: SimSettings(chunk=10**9), r"^chunk: must be an integer <= 100000"),
    (
        "plant-delay-huge",
        lambda c: Plant(delay=10**6),
        r"^Plant\.delay: must be an integer <= 1000",
    ),
    (
        "limit-cycle-tol-nan",
        lambda c: find_limit_cycle(c.cg, guess=X0, tol=math.nan),
        r"^tol: must be a finite number > 0, got nan",
    ),
    ("limit-cycle-tol-neg", lambda c: find_limit_cycle(c.cg, guess=X0, tol=-1.0), r"^tol: must be"),
    (
        "limit-cycle-iter-zero",
        lambda c: find_limit_cycle(c.cg, guess=X0, max_iter=0),
        r"^max_iter: must be an integer >= 1",
    ),
    (
        "limit-cycle-iter-bool",
        lambda c: find_limit_cycle(c.cg, guess=X0, max_iter=True),
        r"^max_iter: must be an integer in \[1, 1000\]",
    ),
    (
        "limit-cycle-rtol-bool",
        lambda c: find_limit_cycle(c.cg, guess=X0, rtol=True),
        r"^rtol: must be a finite number > 0 and < 1",
    ),
    ("limit-cycle-atol-zero", lambda c: find_limit_cycle(c.cg, guess=X0, atol=0.0), r"^atol: must"),
    (
        "limit-cycle-jacobian",
        lambda c: find_limit_cycle(c.cg, guess=X0, jacobian="exact"),
        r"^jacobian: must be 'fd' or 'sensitivity'",
    ),
    ("solver-tol-nan", lambda c: SolverOptions(tol=math.nan), r"^solver\.tol: must be finite"),
    ("solver-cpu-neg", lambda c: SolverOptions(max_cpu_time=-1.0), r"^solver\.max_cpu_time: must"),
    ("solver-iter-zero", lambda c: SolverOptions(max_iter=0), r"^solver\.max_iter: must be an"),
    ("intervals-huge", lambda c: _spec(intervals=1000), r"^intervals: must be an integer in \[2"),
]

# ------------------------------------------- 9. messages that describe the problem
MESSAGES: list[Case] = [
    (
        "x0-nan",
        lambda c: simulate(c.cg, x0=[0.0, 0.1, math.nan, 0.0]),
        r"^x0: must be 4 finite numbers \(q, dq: 2 x nq = 2 x 2\), got nan at index 2$",
    ),
    (
        "x0-size",
        lambda c: simulate(c.cg, x0=[0.0, 0.0, 0.0]),
        r"^x0: must be 4 finite numbers \(q, dq: 2 x nq = 2 x 2\), got 3 values \(shape \(3,\)\)",
    ),
    (
        "x0-matrix",
        lambda c: simulate(c.cg, x0=np.zeros((2, 2))),
        r"^x0: must be 4 finite numbers .*, got an array of shape \(2, 2\) \(not a vector\)",
    ),
    ("cost-huge-int", _cost_case(lambda q, dq, u: 10**400), r"^cost: the callable returned a"),
    (
        "x0-str",
        lambda c: simulate(c.cg, x0="0000"),
        r"^x0: must be 4 finite numbers \(q, dq: 2 x nq = 2 x 2\), got",
    ),
    (
        "x0-bool",
        lambda c: simulate(c.cg, x0=[True, 0.0, 0.0, 0.0]),
        r"^x0: must be 4 finite numbers .*, got an entry True \(not a number\)",
    ),
    (
        "x0-dict",
        lambda c: simulate(c.cg, x0={"q": 0}),
        r"^x0: must be 4 finite numbers \(q, dq: 2 x nq = 2 x 2\), got",
    ),
]

ALL = COERCION + PRESETS + SIMULATE + GUESSES + NESTED + FILES + COSTS + NUMBERS + MESSAGES


def test_there_are_enough_cases() -> None:
    assert len(ALL) >= 60
    assert len({name for name, _, _ in ALL}) == len(ALL)


@pytest.mark.parametrize("make, match", [(m, r) for _, m, r in ALL], ids=[n for n, _, _ in ALL])
def test_bad_input_is_one_value_error_naming_the_field(ctx: Ctx, make, match: str) -> None:
    with pytest.raises(ValueError, match=match) as info:
        make(ctx)
    message = str(info.value)
    assert "\n" not in message and "Traceback" not in message
    assert len(message) < 600


def test_wrong_types_are_value_errors_and_type_errors() -> None:
    """A wrong type stays catchable as TypeError, which callers caught before."""
    with pytest.raises(WrongType):
        _link(mass=True)
    assert issubclass(WrongType, ValueError) and issubclass(WrongType, TypeError)


# ------------------------------------------------------------- positive controls
def test_valid_forms_still_work(ctx: Ctx) -> None:
    """Ints are numbers, NumPy scalars and bools are accepted, lists and tuples and
    arrays are sequences, and a mapping builds a nested spec."""
    link = Link("a", np.float64(1.0), 2, 0.5, actuated=np.bool_(True), parent="p")
    assert (link.mass, link.actuated) == (2.0, True) and type(link.actuated) is bool
    robot = problems.get("compass_gait", m=5, actuated=True, slope=0)
    assert robot.links[1].actuated is True and robot.slope == 0.0
    fl = problems.get("five_link", torso_inertia=None, torso_length=np.float64(0.2))
    assert fl.link_map["torso"].inertia == pytest.approx(5.9 * 0.2**2 / 12)
    spec = GaitSpec(
        step_length=1,
        duration_bounds=[0.3, 1],
        torque_limit=np.array([100.0]),
        intervals=np.int64(10),
        hzd={"bezier_degree": 4},
        solver={"tol": 1e-6, "max_iter": 100},
        angle_limits={"stance_leg": np.array([-1.0, 1.0])},
    )
    assert spec.duration_bounds == (0.3, 1.0) and spec.torque_limit == (100.0,)
    assert spec.hzd == HZD(bezier_degree=4) and spec.solver.max_iter == 100
    assert spec.intervals == 10 and type(spec.intervals) is int
    assert GaitSpec.from_dict(spec.to_dict()) == spec
    assert SimSettings(h=2e-3, chunk=np.int64(50), rtol=1e-8).chunk == 50
    assert PD(kp=[300, 200], sample_time=1e-3).kp.tolist() == [300.0, 200.0]
    assert scenarios.get("push", force=60, point="hip").disturbances[0].force == (60.0, 0.0)
    assert JointTorque(amplitude=[1, 2], joints=["stance_hip", "swing_hip"]).amplitude == (1.0, 2.0)
    assert PushForce(force=np.array([1.0, 2.0])).force == (1.0, 2.0)
    friction = scenarios.get("friction", viscous=[0.1, 0.2, 0.1, 0.2])
    assert friction.plant is not None and friction.plant.viscous == (0.1, 0.2, 0.1, 0.2)


def test_valid_guess_and_cost_pass_the_checks(ctx: Ctx) -> None:
    check_guess(ctx.actuated, None)
    check_guess(ctx.actuated, _fake_gait(ctx.actuated))
    # The same coordinates and inputs with other numbers (a heavier robot) are a valid guess.
    heavier = ctx.actuated.robot.with_link("stance_leg", mass=6.0)
    check_guess(ctx.actuated, _fake_gait(ctx.actuated, robot=heavier))
    check_cost(lambda q, dq, u: ca.sumsqr(u) + 0.1 * ca.sumsqr(dq), 2, 1)
    check_cost(lambda q, dq, u: 1.0, 2, 1)
    check_cost("torque_squared", 2, 1)


def test_valid_robot_files_load(ctx: Ctx) -> None:
    for suffix in (".json", ".toml"):
        robot = problems.get("rabbit")
        assert load_robot(robot.save(ctx.tmp / f"rabbit{suffix}")) == robot


def test_a_valid_run_still_completes(ctx: Ctx) -> None:
    res = simulate(ctx.cg, x0=np.array([X0]).T, t_final=0.05)  # a column is a vector too
    # 50 steps of h = 1 ms (the run stops within a step of t_final).
    assert res.status == "completed" and res.t.size >= 50
    assert res.t[-1] == pytest.approx(0.05, abs=1.5e-3)
