"""Controllers in the contact domain the robot is in (simulate(..., hybrid=...)).

On ``seven_link``'s flat foot (heel and toe on the ground, fully actuated) computed torque
and the joint-space sliding-mode law hold a standing posture: the centre of pressure
stays inside the sole, both normal forces positive, the friction cone holds, and
``V_s = s's / 2`` decreases outside the boundary layer while ``||delta|| < rho``. A
posture leaning beyond the toe demands an ankle torque the sole cannot give: the foot
rolls onto the toe (an unplanned switch of the flat-foot cycle) and the law that runs
from then on is the one built for the toe domain, with the actuated outputs.

The runs share two compiled loops (computed torque, sliding mode; the gains, the posture
and the disturbance's amplitude are numbers).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq

from gaitopt.controllers import ComputedTorque, SlidingMode
from gaitopt.controllers.base import ControlContext
from gaitopt.hybrid import HybridGait
from gaitopt.sim.disturbances import JointTorque
from gaitopt.sim.reference import PostureReference, TimeReference
from gaitopt.sim.simulation import simulate

FLAT = ("st_heel", "st_toe")
MU = 1.0


def _posture(lean: float) -> np.ndarray:
    """The stance foot flat, the body leaned forward by ``lean``, the swing leg forward
    with its foot off the ground."""
    return np.array([0.0, lean, lean, lean, 0.4 + lean, 0.1 + lean, 0.0])


def _run(model, ctrl, q_d, x0, t_final, amplitude=0.0):
    return simulate(
        model,
        ctrl,
        PostureReference(model, q_d),
        x0=x0,
        t_final=t_final,
        hybrid=HybridGait.flat_foot(model, friction=MU),
        start_domain="flat",
        disturbances=[JointTorque(amplitude=amplitude, joints=("stance_hip",))],
    )


def _sole(model, res, k):
    """The flat foot's centre of pressure, support interval and contact forces
    ``(f_t heel, f_n heel, f_t toe, f_n toe)`` at sample ``k``."""
    w = res.domains.contacts
    cf = res.signals["contact_force"][:, k]
    f = np.concatenate([cf[2 * w.index(c) : 2 * w.index(c) + 2] for c in FLAT])
    out = model.domain(FLAT).functions["cop"](q=res.q[:, k], force=f)
    return float(out["cop"]), float(out["lower"]), float(out["upper"]), f


def _law_fn(model, ctrl, reference, contacts) -> ca.Function:
    """The controller's law built for the domain ``contacts``: ``x -> (u, y)``."""
    x = ca.SX.sym("x", model.nx)
    data = {k: ca.SX(ca.DM(v)) for k, v in reference.data.items()}
    dom = model.domain(contacts)
    ref = reference.domain_outputs(model, dom, x[: model.nq], x[model.nq :], ca.SX(0, 1), data)
    params = {k: ca.SX(ca.DM(np.asarray(v, float))) for k, v in ctrl.parameters.items()}
    ctx = ControlContext(
        model=model,
        x=x,
        z=ca.SX(0, 1),
        t=ca.SX(0),
        ref=ref,
        params=params,
        p_model=ca.SX(ca.DM(model.p_nominal)),
        domain=dom,
    )
    law = ctrl.law(ctx)
    return ca.Function("law", [x], [law.u, ref.y])


# -------------------------------------------------------------------- standing
@pytest.mark.parametrize("law", ["computed_torque", "sliding_mode"])
def test_the_flat_foot_holds_a_standing_posture_inside_its_sole(seven, law) -> None:
    ctrl = ComputedTorque(kp=100.0, kd=20.0) if law == "computed_torque" else SlidingMode()
    q_d = _posture(0.0)
    offset = np.array([0.0, 0.005, -0.005, 0.01, -0.01, 0.01, 0.005])
    res = _run(seven, ctrl, q_d, np.r_[q_d + offset, np.zeros(7)], 1.0)
    assert res.status == "completed", res.message
    d = res.domains
    assert d.name == ("flat",)  # stands throughout: no roll, no step
    # The stance foot stays flat on the ground (its angle fixed, heel and toe at 0).
    w = d.contacts
    heights = res.signals["contact_height"]
    for c in FLAT:
        assert np.abs(heights[w.index(c)]).max() < 1e-9
    assert np.abs(res.q[0]).max() < 1e-9
    # The swing foot above the ground.
    assert heights[w.index("sw_heel")].min() > 0.01 and heights[w.index("sw_toe")].min() > 0.01
    # The outputs are the joint-space ones, y = S (q - q_d): every angle but the foot's.
    y = res.signals["signal_y"]
    np.testing.assert_allclose(y, res.q[1:] - q_d[1:, None], rtol=0, atol=1e-12)
    # It converges to the posture (from 0.01 rad off).
    assert np.abs(y[:, 0]).max() == pytest.approx(0.01)
    assert np.abs(y[:, -1]).max() < 1e-4
    # The centre of pressure inside the sole, both feet's contacts pushing, friction holds.
    margin, worst_mu, least_n = np.inf, 0.0, np.inf
    for k in range(res.t.size):
        cop, lo, hi, f = _sole(seven, res, k)
        margin = min(margin, cop - lo, hi - cop)
        least_n = min(least_n, f[1], f[3])
        worst_mu = max(worst_mu, abs(f[0] + f[2]) / (MU * (f[1] + f[3])))
    assert margin > 0.01, margin
    assert least_n > 50.0, least_n
    assert worst_mu < 0.5, worst_mu
    # The weight on the ground at the end (at rest): the normal forces carry m g.
    mass = sum(seven.p_nominal[i] for i, n in enumerate(seven.param_names) if n.endswith(".mass"))
    g = seven.p_nominal[seven.param_names.index("g")]
    f_end = _sole(seven, res, res.t.size - 1)[3]
    assert f_end[1] + f_end[3] == pytest.approx(mass * g, rel=1e-3)


# ---------------------------------------------------------------- V_s decreases
def test_joint_space_smc_decreases_Vs_outside_the_boundary_layer_along_the_run(seven) -> None:
    alpha, rho, phi = 5.0, 5.0, 0.01  # the paper's boundary layer
    ctrl = SlidingMode(alpha=alpha, rho=rho, phi=phi)
    q_d = _posture(0.0)
    offset = np.array([0.0, 0.01, -0.01, 0.02, -0.01, 0.01, 0.01])
    # An unmodelled torque on the stance hip: the uncertainty delta the law is robust to.
    res = _run(seven, ctrl, q_d, np.r_[q_d + offset, np.zeros(7)], 0.6, amplitude=0.5)
    assert res.status == "completed", res.message
    assert res.domains.name == ("flat",)
    s, delta = res.signals["signal_s"], res.signals["delta"]
    # s = dy + alpha y of the joint-space outputs.
    np.testing.assert_allclose(s, res.dq[1:] + alpha * (res.q[1:] - q_d[1:, None]), atol=1e-12)
    nd = np.linalg.norm(delta, axis=0)
    assert nd.max() < rho and nd.min() > 0.2 * rho  # the plant differs, within the bound
    # delta is the flat foot's true minus nominal constrained acceleration of the outputs.
    dom = seven.domain(FLAT)
    k = 100
    tau = seven.B @ res.signals["tau_d"][:, k]
    q, dq, u = res.q[:, k], res.dq[:, k], res.u[:, k]
    ddq_true = np.asarray(dom.functions["dynamics_ext"](q, dq, u, tau)[0]).ravel()
    ddq_nom = np.asarray(dom.functions["dynamics"](q, dq, u)[0]).ravel()
    np.testing.assert_allclose(delta[:, k], ddq_true[1:] - ddq_nom[1:], rtol=1e-9, atol=1e-9)
    V = 0.5 * np.sum(s**2, axis=0)
    outside = np.abs(s).max(axis=0) > phi
    assert outside[0] and outside.sum() >= 15
    # Outside the layer V_s falls from every sample to the next ...
    k_out = np.flatnonzero(outside[:-1])
    assert np.all(V[k_out + 1] < V[k_out])
    # ... at the rate the law guarantees: dV/dt <= -||s|| (rho - ||delta||) (the
    # samples' differences, midpoint values, 1 ms steps).
    h = np.diff(res.t)
    rate = np.diff(V) / h
    norm_mid = 0.5 * (np.linalg.norm(s[:, :-1], axis=0) + np.linalg.norm(s[:, 1:], axis=0))
    bound = -norm_mid * (rho - 0.5 * (nd[:-1] + nd[1:]))
    every = np.abs(s[:, :-1]).min(axis=0) > phi
    assert every.sum() >= 5
    assert np.all(rate[every] <= bound[every])
    # And it ends inside the layer, the posture held.
    assert np.abs(s[:, -1]).max() <= phi


# ------------------------------------------------------------- rolling the foot
def test_a_posture_beyond_the_toe_rolls_the_foot_and_the_toe_domains_law_runs(seven) -> None:
    points = seven.domain(FLAT).functions["points"]

    def com_from_toe(lean: float) -> float:
        p = points(q=_posture(lean))
        return float(np.asarray(p["com"]).ravel()[0] - np.asarray(p["st_toe"]).ravel()[0])

    start = brentq(lambda a: com_from_toe(a) + 0.03, -0.5, 0.5)  # 3 cm behind the toe
    lean = brentq(lambda a: com_from_toe(a) - 0.05, -0.5, 0.5)  # 5 cm beyond it
    ctrl = SlidingMode(alpha=2.0, rho=1.0, phi=0.05)
    q_d = _posture(lean)
    res = _run(seven, ctrl, q_d, np.r_[_posture(start), np.zeros(7)], 0.4)
    assert res.status == "completed", res.message
    d = res.domains
    # Not ignored: the heel lifts, the foot rolls onto the toe, a switch the flat-foot
    # cycle did not plan.
    assert d.name == ("flat", "st_toe")
    assert d.exit[0] == "liftoff st_heel" and not d.planned[0]
    t_roll = d.t[1]
    assert 0.1 < t_roll < 0.35
    i, j = (int(x) for x in np.flatnonzero(res.t == t_roll))
    cop, lo, hi, f = _sole(seven, res, i)
    # An unplanned release is at zero force (not the domain's least, 1 N): the heel's
    # force is 0 and the centre of pressure is at the toe.
    assert f[1] == pytest.approx(0.0, abs=1e-6)
    assert cop == pytest.approx(hi, abs=1e-8)
    cop0 = _sole(seven, res, 0)[0]
    assert lo < cop0 < hi - 0.02  # from inside the sole
    np.testing.assert_array_equal(res.x[:, j], res.x[:, i])  # a release: state unchanged
    # The outputs: joint-space on the flat foot, the actuated joints on the toe.
    y = res.signals["signal_y"]
    np.testing.assert_allclose(y[:, : i + 1], res.q[1:, : i + 1] - q_d[1:, None], atol=1e-12)
    e = res.q[:, j:] - q_d[:, None]
    np.testing.assert_allclose(y[:, j:], seven.B.T @ e, atol=1e-12)
    # The heel rises: the foot rotates about the toe.
    heel = res.signals["contact_height"][d.contacts.index("st_heel")]
    assert np.abs(heel[j]) < 1e-9 and np.all(np.diff(heel[j + 5 :]) > 0) and heel[-1] > 1e-4
    assert np.abs(res.q[0, -1]) > 1e-3
    # The torques applied on the toe are the law built for the toe domain ...
    ref = PostureReference(seven, q_d)
    toe_law = _law_fn(seven, ctrl, ref, ("st_toe",))
    flat_law = _law_fn(seven, ctrl, ref, FLAT)
    ks = np.arange(j, res.t.size, 25)
    u_toe = np.hstack([np.asarray(toe_law(res.x[:, k])[0]) for k in ks])
    np.testing.assert_allclose(res.u[:, ks], u_toe, rtol=1e-9, atol=1e-9)
    u_flat = np.hstack([np.asarray(flat_law(res.x[:, k])[0]) for k in ks])
    assert np.abs(u_flat - u_toe).max() > 1.0  # (not the flat foot's law)
    # ... with which ds/dt = -rho sat(s / Phi) in the toe's own dynamics.
    dyn = seven.domain(("st_toe",)).functions["dynamics"]
    s = res.signals["signal_s"]
    for k in ks:
        ddq = np.asarray(dyn(res.q[:, k], res.dq[:, k], res.u[:, k])[0]).ravel()
        sdot = seven.B.T @ ddq + ctrl.alpha * (seven.B.T @ res.dq[:, k])
        np.testing.assert_allclose(sdot, -1.0 * np.clip(s[:, k] / 0.05, -1, 1), atol=1e-8)


def _outputs_at(model, ref, tau, q, dq, domain=None):
    """A reference's outputs ``(y, dy, J, bias, u_ff)`` at the phase ``tau`` (numbers)."""
    syms = {
        k: ca.MX.sym(k, *np.shape(v)) if np.ndim(v) == 2 else ca.MX.sym(k, np.size(v))
        for k, v in ref.data.items()
    }
    stage = ca.Function("stage", list(syms.values()), [ref.lookup(syms, ca.MX(tau))])
    st = ca.DM(stage(*[ca.DM(v) for v in ref.data.values()]))
    data = {k: ca.SX(ca.DM(v)) for k, v in ref.data.items()}
    qs, dqs = ca.SX(ca.DM(q)), ca.SX(ca.DM(dq))
    if domain is None:
        o = ref.outputs(model, qs, dqs, ca.SX(st), data)
    else:
        o = ref.domain_outputs(model, domain, qs, dqs, ca.SX(st), data)
    return [np.asarray(ca.evalf(v)) for v in (o.y, o.dy, o.J, o.bias, o.u_ff)]


def test_a_time_reference_with_joint_outputs_keeps_the_actuated_ones_where_underactuated(
    seven, five_link_hzd
) -> None:
    """TimeReference(outputs="joint") interpolates every angle; on a domain that is not
    fully actuated (the point foot) its outputs are the default's actuated ones, from
    the same gait, to rounding."""
    model, gait = five_link_hzd
    act = TimeReference(model, gait)
    joint = TimeReference(model, gait, outputs="joint")
    assert act.structure() != joint.structure()
    assert joint.data["table"].shape[0] == 4 * model.nq + 3 * model.nu
    rng = np.random.default_rng(3)
    q, dq = rng.uniform(-0.3, 0.3, model.nq), rng.uniform(-1, 1, model.nq)
    point = model.domain((model.robot.feet[0].name,))
    for tau in (0.37 * gait.duration, 1.2 * gait.duration):
        a = _outputs_at(model, act, tau, q, dq)
        for b in (
            _outputs_at(model, joint, tau, q, dq),
            _outputs_at(model, joint, tau, q, dq, point),
        ):
            for x, z in zip(a, b):
                np.testing.assert_allclose(z, x, rtol=1e-10, atol=1e-10)
    # The desired angles are the gait's (at a knot: exactly its state).
    dt = gait.duration / gait.intervals
    x_d = gait.state(np.array([3 * dt]))[:, 0]
    y = _outputs_at(model, joint, 3 * dt, q, dq)[0].ravel()
    np.testing.assert_allclose(y, model.B.T @ (q - x_d[: model.nq]), atol=1e-12)


def test_bad_reference_options_are_refused_naming_the_field(seven, five_link_hzd) -> None:
    model, gait = five_link_hzd
    with pytest.raises(ValueError, match="outputs: must be one of 'actuated', 'joint'"):
        TimeReference(model, gait, outputs="free")
    with pytest.raises(ValueError, match=r"q_d: expected 7 numbers .*shape \(6,\)"):
        PostureReference(seven, np.zeros(6))
    with pytest.raises(ValueError, match=r"q_d: expected 7 numbers"):
        PostureReference(seven, ["0"] * 7)
    with pytest.raises(ValueError, match=r"u_ff: every entry must be finite"):
        PostureReference(seven, np.zeros(7), u_ff=[np.nan] * 6)
    with pytest.raises(ValueError, match="outputs: must be one of"):
        PostureReference(seven, np.zeros(7), outputs="S")


def test_switches_inside_a_step_keep_the_controllers_states_and_the_phase(seven) -> None:
    """An integral sliding mode (6 states): a roll or a heel coming down keeps z and the
    time since the step began; a switch that ends the step resets the phase and relabels."""
    from gaitopt.sim.closed_loop import closed_loop
    from gaitopt.sim.domains import cycle_for

    cycle = cycle_for(seven, HybridGait.flat_foot(seven))
    cl = closed_loop(
        seven, SlidingMode(alpha_i=2.0), PostureReference(seven, _posture(0.0)), cycle=cycle
    )
    assert cl.nz == 6
    fns = cl.functions()
    o = cl.offsets
    rng = np.random.default_rng(7)
    X = cl.initial_state(np.r_[_posture(0.1), rng.uniform(-0.5, 0.5, 7)])
    X[o["z"]] = rng.uniform(-1, 1, 6)
    X[o["tau"]] = 0.3
    kinds = set()
    for k, (_i, _j, kind, relabel) in enumerate(cl.loop.switches()):
        X_plus = np.asarray(fns[f"switch_{k}"](X, 0.5, cl.data()["faults"])[0]).ravel()
        np.testing.assert_array_equal(X_plus[o["z"]], X[o["z"]])
        if relabel:
            assert X_plus[o["tau"]][0] == 0.0
            np.testing.assert_allclose(X_plus[o["x"]][: seven.nq], seven.R @ X[o["x"]][: seven.nq])
        else:
            assert X_plus[o["tau"]][0] == 0.3
            np.testing.assert_array_equal(X_plus[o["x"]][: seven.nq], X[o["x"]][: seven.nq])
        kinds.add((kind, relabel))
    assert kinds == {("impact", True), ("impact", False), ("release", False)}


def test_the_resets_are_shared_by_the_loops_of_every_controller_on_a_cycle(seven) -> None:
    """A switch is the robot's reset (of the model and the cycle alone) and then the loop's
    state: two controllers' loops on one cycle share the resets (one compiled library), and
    their ``switch_<k>`` is exactly the reset followed by the state function."""
    from gaitopt.sim.closed_loop import closed_loop
    from gaitopt.sim.domains import cycle_for

    cycle = cycle_for(seven, HybridGait.flat_foot(seven))
    ref = PostureReference(seven, _posture(0.0))
    a = closed_loop(seven, SlidingMode(alpha_i=2.0), ref, cycle=cycle)
    b = closed_loop(seven, ComputedTorque(), ref, cycle=cycle)
    assert a.loop is not b.loop and a.nz != b.nz
    assert a.loop.resets() is b.loop.resets()
    assert len(a.loop.resets()) == len(a.loop.switches()) > 0
    assert not a.loop.resets_take_p  # no faults, a symmetric robot: nominal constants
    fns = a.functions()
    X = a.initial_state(np.r_[_posture(0.1), np.random.default_rng(2).uniform(-0.5, 0.5, 7)])
    x = X[a.offsets["x"]]
    for k, (_i, _j, _kind, relabel) in enumerate(a.loop.switches()):
        whole = [np.asarray(v).ravel() for v in fns[f"switch_{k}"](X, 0.5, a.data()["faults"])]
        reset = [np.asarray(v).ravel() for v in a.loop.resets()[k](x[: seven.nq], x[seven.nq :])]
        state = fns["switch_relabel" if relabel else "switch_keep"](X, reset[0])
        np.testing.assert_array_equal(whole[0], np.asarray(state).ravel())
        for w, r in zip(whole[1:], reset[1:], strict=True):
            np.testing.assert_array_equal(w, r)
