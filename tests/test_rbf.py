"""The recurrent RBF compensator: state inputs fitted to the gait, binding to the
reference, learning a state-dependent uncertainty against the true ``delta``, and
the sampled loop's stability limit."""

from __future__ import annotations

from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest

from gaitopt.controllers import (
    AdaptiveSlidingMode,
    RecurrentRBF,
    SlidingMode,
    paper_controllers,
)
from gaitopt.controllers.rnn import MIN_HALF_RANGE
from gaitopt.sim.closed_loop import ClosedLoop
from gaitopt.sim.disturbances import ParameterFault
from gaitopt.sim.metrics import learning_metrics
from gaitopt.sim.reference import reference_from_gait
from gaitopt.sim.simulation import simulate


# ------------------------------------------------------------ normalisation
def test_state_inputs_are_normalised_by_the_gait_and_no_field_is_dead(five_link_hzd) -> None:
    """Along the gait the normalised state stays in [-1, 1] (and spans it where the
    range is not floored); every field is active somewhere on the gait, and at every
    point of the gait some field is active."""
    model, gait = five_link_hzd
    rnn = RecurrentRBF().fitted(model, gait)
    nq = model.nq
    floor = np.r_[np.full(nq, MIN_HALF_RANGE[0]), np.full(nq, MIN_HALF_RANGE[1])]
    assert np.all(rnn.half_range >= floor)
    # Other times than the fit's samples.
    t = np.linspace(0.0, float(gait.duration), 997)
    X = gait.state(t)
    xn = rnn.normalise(X)
    assert np.abs(xn).max() <= 1.01
    unfloored = rnn.half_range > floor
    assert unfloored.sum() >= nq  # the gait moves most coordinates
    assert np.all(np.abs(xn[unfloored]).max(axis=1) > 0.99)
    # The centres lie on the gait, in the order of time.
    assert rnn.centres.shape == (2 * nq, rnn.n_fields)
    assert np.abs(rnn.centres).max() <= 1.0 + 1e-9
    phi = rnn.activations(X)
    threshold = 0.3
    assert np.all(phi.max(axis=1) > threshold)  # no dead field
    assert phi.max(axis=0).min() > threshold  # no stretch of the gait without a field
    peaks = np.argmax(phi, axis=1) / (t.size - 1)
    assert np.all(np.diff(peaks) > 0)


def test_normalisation_floors_a_constant_coordinate(five_link_hzd) -> None:
    """A coordinate that does not move along the gait gets the floor, not a zero
    half-range (a fake gait that freezes the first angle)."""
    model, gait = five_link_hzd

    class Frozen:
        duration = gait.duration

        @staticmethod
        def state(t):
            X = np.array(gait.state(t), float)
            X[0] = 0.3
            return X

    mid, half = RecurrentRBF.normalisation(model, Frozen())
    assert half[0] == MIN_HALF_RANGE[0] and mid[0] == pytest.approx(0.3)
    assert np.all(np.isfinite(half)) and np.all(half > 0)


# ------------------------------------------------------------------ binding
def test_the_loop_binds_the_network_to_the_reference(five_link_hzd) -> None:
    """A state-input network given to simulate without fitting gets the gait's range
    and centres: the controller states at t = 0 are the fitted centres and widths; the
    user's controller is not modified, and an explicitly fitted network is kept."""
    model, gait = five_link_hzd
    c = AdaptiveSlidingMode(compensator=RecurrentRBF(n_fields=8), sample_time=1e-3)
    assert not c.compensator.is_fitted
    ref = reference_from_gait(model, gait)
    cl = ClosedLoop(model, c, ref)
    assert cl.controller is not c and cl.controller.compensator.is_fitted
    assert not c.compensator.is_fitted
    fitted = c.compensator.fitted(model, gait)
    res = simulate(model, c, gait, t_final=0.05)
    assert res.status == "completed", res.message
    n_in, nR = 2 * model.nq, 8
    z0 = res.z[:, 0]
    np.testing.assert_allclose(z0[1 : 1 + n_in * nR], fitted.centres.ravel(order="F"))
    np.testing.assert_allclose(
        z0[1 + n_in * nR : 1 + 2 * n_in * nR], fitted.widths.ravel(order="F")
    )
    np.testing.assert_allclose(cl.data()["ctrl"], ClosedLoop(model, c, ref).data()["ctrl"])
    # The normalisation is a parameter of the loop (numbers, not structure).
    params = cl.controller.parameters
    np.testing.assert_allclose(params["rnn_mid"], fitted.mid)
    np.testing.assert_allclose(params["rnn_half_range"], fitted.half_range)
    # An explicitly fitted network (here with moved centres) is not refitted.
    mine = fitted.fitted(model, gait)
    mine.centres = mine.centres + 0.1
    c2 = AdaptiveSlidingMode(compensator=mine, sample_time=1e-3)
    assert ClosedLoop(model, c2, ref).controller is c2
    res2 = simulate(model, c2, gait, t_final=0.01)
    np.testing.assert_allclose(res2.z[1 : 1 + n_in * nR, 0], mine.centres.ravel(order="F"))
    # Same structure: one compiled loop for both.
    assert ClosedLoop(model, c2, ref).loop is cl.loop


# ----------------------------------------------------------------- learning
#: The held-out run: both thighs 40 % heavier from t = 1.8 s. The defaults were
#: chosen on other runs: a +30 % torso-mass fault from t = 2 s, both shins +40 %
#: from t = 1.5 s, and a nominal run (not the paper's scenarios A-C).
HELD_OUT = dict(start=1.8, scale=1.4, t_final=9.0, settle=3.0)


@pytest.fixture(scope="module")
def held_out_runs(five_link_hzd):
    model, gait = five_link_hzd
    h = HELD_OUT
    faults = [
        ParameterFault(param=f"{leg}_thigh.mass", scale=h["scale"], start=h["start"])
        for leg in ("stance", "swing")
    ]
    out = {}
    for inputs in ("state", "error"):
        rnn = RecurrentRBF(inputs=inputs, n_fields=12 if inputs == "state" else 5)
        c = AdaptiveSlidingMode(compensator=rnn, sample_time=1e-3)
        run = simulate(model, c, gait, t_final=h["t_final"], faults=faults)
        assert run.status == "completed", run.message
        after = h["start"] + h["settle"]
        out[inputs] = learning_metrics(run, after=after)
        out[inputs + "-between"] = learning_metrics(run, after=after, skip_after_impact=0.05)
    return out


def test_the_state_network_learns_a_held_out_state_dependent_uncertainty(
    held_out_runs,
) -> None:
    """delta_hat against the true delta (J (ddq_plant - ddq_nominal)) on the held-out
    run, from 3 s after the fault: the default state-input network explains at least
    80 % of delta's variance (measured 0.873, correlation 0.936), and 88 % outside
    the first 50 ms after every impact (measured 0.942); the error-input network
    explains far less (measured 0.543, correlation 0.760)."""
    state, error = held_out_runs["state"], held_out_runs["error"]
    assert state["samples"] > 3000
    assert state["explained_pooled"] >= 0.80, state
    assert state["correlation_pooled"] >= 0.90, state
    # Every output is learnt (measured 0.73 ... 0.97).
    assert np.all(state["explained"] >= 0.6), state
    between = held_out_runs["state-between"]
    assert between["explained_pooled"] >= 0.88, between
    assert state["explained_pooled"] > error["explained_pooled"] + 0.2, (state, error)
    assert state["correlation_pooled"] > error["correlation_pooled"], (state, error)


def test_learning_metrics_definitions() -> None:
    t = np.linspace(0.0, 2.0, 2001)
    delta = np.vstack([np.sin(5 * t), 3 + np.cos(3 * t)])
    run = SimpleNamespace(t=t, signals={"delta": delta, "signal_delta_hat": delta.copy()})
    m = learning_metrics(run, after=0.5)
    np.testing.assert_allclose(m["explained"], 1.0)
    assert m["explained_pooled"] == pytest.approx(1.0)
    np.testing.assert_allclose(m["correlation"], 1.0)
    assert m["samples"] == int((t >= 0.5).sum())
    # A constant estimate explains nothing; the opposite sign is worse than nothing.
    run.signals["signal_delta_hat"] = np.zeros_like(delta) + 3.0
    m = learning_metrics(run)
    np.testing.assert_allclose(m["explained"], 0.0, atol=1e-12)
    assert np.all(np.isnan(m["correlation"]))
    run.signals["signal_delta_hat"] = -delta
    m = learning_metrics(run)
    assert m["explained_pooled"] < -2 and m["correlation_pooled"] == pytest.approx(-1.0)
    with pytest.raises(ValueError, match="before"):
        learning_metrics(run, after=1.0, before=0.5)
    with pytest.raises(ValueError, match="delta_hat"):
        learning_metrics(SimpleNamespace(t=t, signals={"delta": delta}))


# ---------------------------------------------------------- stability limit
@pytest.mark.parametrize(
    "make, fields",
    [
        (lambda: SlidingMode(rho=150.0, phi=0.05, sample_time=1e-3), "rho, phi"),
        (lambda: SlidingMode(rho=[1.0, 120.0], phi=0.05, sample_time=1e-3), "rho, phi"),
        (lambda: SlidingMode(rho=10.0, phi=0.01, sample_time=2e-3), "rho, phi"),
        (lambda: AdaptiveSlidingMode(bound_max=200.0, sample_time=1e-3), "bound_max, phi"),
        (lambda: AdaptiveSlidingMode(bound_max=100.0, sample_time=1e-3), "bound_max, phi"),
        (lambda: AdaptiveSlidingMode(sample_time=2e-3), "bound_max, phi"),
    ],
)
def test_the_sampled_loops_stability_limit_is_enforced(make, fields) -> None:
    with pytest.raises(ValueError, match=fields) as info:
        make()
    assert "2/sample_time" in str(info.value)


def test_the_defaults_satisfy_the_stability_limit() -> None:
    # Continuous-time laws are not checked (the limit belongs to the sampling).
    SlidingMode(rho=150.0)
    AdaptiveSlidingMode(bound_max=200.0)
    assert AdaptiveSlidingMode(bound_max=99.0, sample_time=1e-3).bound_max == 99.0
    for ts in (None, 1e-3, 2e-3, 5e-3):
        ctrls = paper_controllers(sample_time=ts)
        for c in ctrls.values():
            assert c.sample_time == ts
            if ts is None:
                continue
            if isinstance(c, AdaptiveSlidingMode):
                assert c.bound_max / float(c.phi) < 2 / ts
            elif isinstance(c, SlidingMode):
                assert np.max(c.rho) / float(c.phi) < 2 / ts
    c = AdaptiveSlidingMode(sample_time=1e-3)
    assert c.bound_max / float(c.phi) < 2 / 1e-3
    assert paper_controllers(1e-3)["adaptive-smc+rnn"].bound_max == 90.0


# ---------------------------------------------------- symbolic network
def test_the_compiled_fields_are_the_fitted_activations(five_link_hzd) -> None:
    """The symbolic law's Phi at a state of the gait (normalised through the loop's
    parameters) equals RecurrentRBF.activations there (no recurrent term)."""
    model, gait = five_link_hzd
    rnn = RecurrentRBF(n_fields=6).fitted(model, gait)
    nu = model.nu
    x = ca.SX.sym("x", 2 * model.nq)
    z = ca.SX.sym("z", rnn.state_size(model))
    params = {k: ca.DM(v) for k, v in rnn.parameters().items()}
    e, de, s = ca.SX.zeros(nu), ca.SX.zeros(nu), ca.SX.sym("s", nu)
    dh, dz, sig = rnn.evaluate(e, de, s, z, ca.SX(1), params, x)
    f = ca.Function("f", [x, z, s], [sig["phi"], dh, dz])
    X = gait.state(np.array([0.1, 0.37]))
    z0 = rnn.initial_state(model)
    for k in range(X.shape[1]):
        phi, dh0, dz0 = (np.asarray(v).ravel() for v in f(X[:, k], z0, np.ones(nu)))
        np.testing.assert_allclose(phi, rnn.activations(X[:, k : k + 1]).ravel(), rtol=1e-12)
        assert np.all(dh0 == 0)  # no weights yet
        # dW/dt = K_w Phi s' with s = 1: the weights of every output rise with Phi.
        n_in, nR = 2 * model.nq, 6
        dW = dz0[2 * n_in * nR + nR : 2 * n_in * nR + nR + nR * nu].reshape(nR, nu, order="F")
        np.testing.assert_allclose(dW, rnn.k_w * np.outer(phi, np.ones(nu)), rtol=1e-12)
    with pytest.raises(ValueError, match="not fitted"):
        RecurrentRBF().evaluate(
            e, de, s, z, ca.SX(1), {k: ca.DM(v) for k, v in RecurrentRBF().parameters().items()}, x
        )


def test_the_state_network_law_matches_automatic_differentiation(five_link_hzd) -> None:
    """Through the whole law (normalisation, fields, weights): the centres' and widths'
    rates are K times the automatic gradient of s' delta_hat with respect to them,
    at a state off the gait with nonzero weights and recurrent terms."""
    model, gait = five_link_hzd
    rnn = RecurrentRBF(n_fields=12).fitted(model, gait)
    nu, n_in, nR = model.nu, 2 * model.nq, 12
    # Inside the projection boxes (at a bound the projection stops outward motion).
    assert rnn.sigma_bounds[0] < rnn.widths.min() and rnn.widths.max() < rnn.sigma_bounds[1]
    params = {k: ca.DM(v) for k, v in rnn.parameters().items()}
    rng = np.random.default_rng(7)
    x = np.asarray(gait.state(np.array([0.2])), float).ravel() + 0.05 * rng.normal(size=n_in)
    z0 = rnn.initial_state(model)
    sizes = rnn.sizes(model)
    k_r, k_W = 2 * n_in * nR, 2 * n_in * nR + nR
    z0[k_r : k_r + nR] = 0.2 * rng.normal(size=nR)
    z0[k_W : k_W + nR * nu] = rng.normal(size=nR * nu)
    z0[k_W + nR * nu :] = rng.uniform(0.1, 0.9, nR)
    s_val = rng.normal(size=nu) * 0.01
    z = ca.SX.sym("z", rnn.state_size(model))
    s = ca.SX.sym("s", nu)
    dh, dz, _ = rnn.evaluate(ca.SX.zeros(nu), ca.SX.zeros(nu), s, z, ca.SX(1), params, ca.DM(x))
    grad = ca.gradient(ca.dot(s, dh), z)
    f = ca.Function("f", [z, s], [dz, grad])
    dz0, g0 = (np.asarray(v).ravel() for v in f(z0, s_val))
    n_m = sizes["m"]
    np.testing.assert_allclose(dz0[:n_m], rnn.k_m * g0[:n_m], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(
        dz0[n_m : 2 * n_m], rnn.k_sigma * g0[n_m : 2 * n_m], rtol=1e-9, atol=1e-12
    )
    np.testing.assert_allclose(
        dz0[k_r : k_r + nR], rnn.k_r * g0[k_r : k_r + nR], rtol=1e-9, atol=1e-12
    )
