"""The paper's controllers: sliding mode, adaptive SMC, the recurrent RBF compensator,
and the paper's experiments."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from gaitopt.apps import experiments
from gaitopt.apps.cli import main
from gaitopt.controllers import (
    PD,
    AdaptiveSlidingMode,
    ComputedTorque,
    RecurrentRBF,
    SlidingMode,
    paper_controllers,
)
from gaitopt.problems import scenarios
from gaitopt.sim.closed_loop import ClosedLoop
from gaitopt.sim.metrics import tracking_metrics
from gaitopt.sim.reference import reference_from_gait
from gaitopt.sim.simulation import simulate


def _perturbed(model, gait, dq_kick: float = 0.05, q_kick: float = 0.005) -> np.ndarray:
    """The gait's post-impact state with the actuated joints displaced and kicked."""
    x0 = np.array(gait.x_plus, float)
    # The least change of the absolute angles that moves the joints (B' q) by d.
    Bt_pinv = np.linalg.pinv(np.asarray(model.B, float).T)
    x0[: model.nq] += Bt_pinv @ (q_kick * np.array([1.0, -1.0, 1.0, -1.0]))
    x0[model.nq :] += Bt_pinv @ (dq_kick * np.array([1.0, -0.5, 0.5, -1.0]))
    return x0


# --------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: SlidingMode(alpha=0), "alpha"),
        (lambda: SlidingMode(rho=-1), "rho"),
        (lambda: SlidingMode(phi=0), "phi"),
        (lambda: SlidingMode(phi=float("nan")), "phi"),
        (lambda: SlidingMode(alpha_i=-1), "alpha_i"),
        (lambda: SlidingMode(sample_time=0), "sample_time"),
        (lambda: AdaptiveSlidingMode(k_bound=0), "k_bound"),
        (lambda: AdaptiveSlidingMode(bound0=-1), "bound0"),
        (lambda: AdaptiveSlidingMode(bound0=5, bound_max=2), "bound_max"),
        (lambda: AdaptiveSlidingMode(sigma=-0.1), "sigma"),
        (lambda: AdaptiveSlidingMode(compensator="rnn"), "compensator"),
        (lambda: RecurrentRBF(n_fields=0), "n_fields"),
        (lambda: RecurrentRBF(n_fields=2.5), "n_fields"),
        (lambda: RecurrentRBF(width=-1), "width"),
        (lambda: RecurrentRBF(width=10), "width"),
        (lambda: RecurrentRBF(sigma_bounds=(0, 1)), "sigma_bounds"),
        (lambda: RecurrentRBF(m_bounds=(1, -1)), "m_bounds"),
        (lambda: RecurrentRBF(k_w=0), "k_w"),
        (lambda: RecurrentRBF(delay=0), "delay"),
        (lambda: RecurrentRBF(r_max=-1), "r_max"),
        (lambda: RecurrentRBF(leak=-1), "leak"),
        (lambda: RecurrentRBF(inputs="phase"), "inputs"),
        (lambda: RecurrentRBF(inputs=1), "inputs"),
        (lambda: RecurrentRBF(width_factor=0), "width_factor"),
        (lambda: RecurrentRBF(dead_zone=1), "dead_zone"),
        (lambda: RecurrentRBF(adapt_fields="yes"), "adapt_fields"),
        (lambda: AdaptiveSlidingMode(dead_zone="no"), "dead_zone"),
    ],
)
def test_bad_parameters_are_rejected_naming_the_field(make, field) -> None:
    with pytest.raises(ValueError, match=field):
        make()


def test_state_layout_and_initial_state(five_link_hzd) -> None:
    model, gait = five_link_hzd
    nR, nu = 4, model.nu
    for inputs, n_in in (("state", 2 * model.nq), ("error", 2 * model.nu)):
        rnn = RecurrentRBF(n_fields=nR, inputs=inputs).fitted(model, gait)
        c = AdaptiveSlidingMode(compensator=rnn, bound0=2.0)
        # bound, centres, widths, recurrent gains, weights, recurrent states
        assert c.state_size(model) == 1 + 2 * n_in * nR + nR + nR * nu + nR
        z0 = c.initial_state(model)
        assert z0[0] == 2.0
        assert z0.size == c.state_size(model)
        widths = z0[1 + n_in * nR : 1 + 2 * n_in * nR]
        if inputs == "error":
            assert np.all(widths == rnn.width)
        else:
            np.testing.assert_array_equal(widths, rnn.widths.ravel(order="F"))
    assert AdaptiveSlidingMode().state_size(model) == 1
    assert SlidingMode(alpha_i=5.0).state_size(model) == nu
    # A state-input network needs its gait before it can start.
    with pytest.raises(ValueError, match="not fitted"):
        AdaptiveSlidingMode(compensator=RecurrentRBF()).initial_state(model)


# ------------------------------------------------------ nominal convergence
@pytest.mark.parametrize("name", list(paper_controllers()))
def test_every_controller_drives_the_output_error_to_zero(five_link_hzd, name) -> None:
    """From a displaced and kicked start the HZD outputs converge to zero (onto the
    zero dynamics) and the walker settles on the gait's period-one orbit."""
    model, gait = five_link_hzd
    controller = paper_controllers()[name]
    x0 = _perturbed(model, gait)
    res = simulate(model, controller, gait, x0=x0, t_final=20.0, max_steps=8)
    assert res.status == "max_steps", res.message
    err = np.linalg.norm(res.signals["signal_y"], axis=0)
    t_imp = res.events["t"]
    first = err[res.t < t_imp[0]]
    last = err[(res.t > t_imp[-2]) & (res.t <= t_imp[-1])]
    assert first.max() > 0.02
    if name == "pd":
        # PD with the gait's feedforward: no exact cancellation, a small residual.
        assert last.max() < 0.05 * first.max()
    else:
        # Exact model-based laws: the error goes to zero (numerically).
        assert last.max() < 1e-6
    # The walker returns to the gait: its step duration and length.
    assert res.events["duration"][-1] == pytest.approx(gait.duration, abs=0.01)
    assert res.events["step_length"][-1] == pytest.approx(gait.metrics["step_length"], abs=0.01)


def test_sliding_variable_reaches_the_layer_in_finite_time_with_decreasing_Vs(
    five_link_hzd,
) -> None:
    """Eq. 12: outside the boundary layer V_s = s's/2 decreases, and with the nominal
    model the reaching law ds/dt = -rho sign(s) holds exactly, so |s_i| reaches Phi by
    t_i = (|s_i(0)| - Phi) / rho."""
    model, gait = five_link_hzd
    rho, phi = 2.0, 0.05
    c = SlidingMode(alpha=10.0, rho=rho, phi=phi)
    x0 = _perturbed(model, gait, dq_kick=0.25, q_kick=0.0)
    res = simulate(model, c, gait, x0=x0, t_final=0.4, max_steps=1)
    s = res.signals["signal_s"]
    t = res.t
    s0 = np.abs(s[:, 0])
    assert s0.max() > 4 * phi
    Vs = 0.5 * np.sum(s**2, axis=0)
    outside = np.abs(s).max(axis=0) > phi
    dV = np.diff(Vs)
    assert np.all(dV[outside[:-1]] < 0)
    for i in range(s.shape[0]):
        if s0[i] <= phi:
            continue
        t_reach = (s0[i] - phi) / rho
        inside = np.flatnonzero(np.abs(s[i]) <= phi + 1e-9)
        assert inside.size > 0
        assert t[inside[0]] == pytest.approx(t_reach, abs=2e-3)
        # Before reaching: the exact reaching law, |s_i| = |s_i(0)| - rho t.
        before = t < 0.9 * t_reach
        np.testing.assert_allclose(np.abs(s[i, before]), s0[i] - rho * t[before], atol=1e-6)
        # Once inside, it stays inside (no disturbance).
        assert np.all(np.abs(s[i, inside[0] :]) <= phi + 1e-9)


# -------------------------------------------------------- the paper's claim
@pytest.fixture(scope="module")
def paper_result(five_link_hzd):
    model, gait = five_link_hzd
    return experiments.paper(model, gait, scenarios=("A", "B"), keep_runs=True)


def test_adaptive_smc_with_rnn_beats_smc_and_pd_under_scenarios_a_and_b(paper_result) -> None:
    """The paper's claim: under the disturbance (A) and the mass faults (B, +10 ... +50 %)
    the adaptive SMC + RNN keeps walking with a lower post-event RMS tracking error than
    the non-adaptive SMC and PD."""
    variants = {(r["scenario"], r["variant"]) for r in paper_result.rows}
    assert variants == {("A", ""), *(("B", f"+{k}%") for k in (10, 20, 30, 40, 50))}
    for scenario, variant in variants:
        full = paper_result.row(scenario, "adaptive-smc+rnn", variant)
        assert full["walked"], (scenario, variant, full["message"])
        for other in ("smc", "pd"):
            row = paper_result.row(scenario, other, variant)
            assert full["rms_error_post"] < row["rms_error_post"], (scenario, variant, other)


def test_metrics_are_consistent_with_the_runs(five_link_hzd, paper_result) -> None:
    model, _ = five_link_hzd
    run = paper_result.runs[("A", "", "adaptive-smc+rnn")]
    row = paper_result.row("A", "adaptive-smc+rnn")
    assert row["steps"] == run.n_steps == 20
    err = np.linalg.norm(run.signals["signal_y"], axis=0)
    post = run.t >= 2.5
    assert row["peak_error_post"] == pytest.approx(err[post].max())
    assert row["rms_error_pre"] <= row["peak_error_pre"]
    assert row["peak_torque"] == pytest.approx(np.abs(run.u).max())
    # The work per step against an independent sum: |u . B' dq| integrated per step.
    w = np.asarray(model.B).T @ run.dq
    p = np.abs(run.u * w).sum(axis=0)
    step = (run.t > run.events["t"][5]) & (run.t <= run.events["t"][6])
    work = np.trapezoid(p[step], run.t[step])
    assert work == pytest.approx(row["energy_per_step"], rel=0.1)
    # A run with no event has no post-event values.
    m = tracking_metrics(run, model)
    assert np.isnan(m["rms_error_post"]) and m["walked"]


def test_network_estimate_correlates_with_the_injected_disturbance(
    five_link_hzd, paper_result
) -> None:
    """Under scenario A the uncertainty in the outputs' acceleration is A tau_d
    (A = J M^-1 B, the decoupling matrix): delta_hat must follow it."""
    model, gait = five_link_hzd
    run = paper_result.runs[("A", "", "adaptive-smc+rnn")]
    ref = reference_from_gait(model, gait)
    q, dq = ca.SX.sym("q", model.nq), ca.SX.sym("dq", model.nq)
    data = {k: ca.DM(np.asarray(v, float)) for k, v in ref.data.items()}
    out = ref.outputs(model, q, dq, ca.DM.zeros(ref.n_stage), data)
    M = model.functions["M"](q)
    A = out.J @ ca.solve(M, ca.DM(model.B))
    A_fn = ca.Function("A", [q, dq], [A])
    keep = np.flatnonzero((run.t > 3.0) & (np.arange(run.t.size) % 10 == 0))
    est = run.signals["signal_delta_hat"][:, keep]
    true = np.column_stack(
        [np.asarray(A_fn(run.q[:, k], run.dq[:, k])) @ run.signals["tau_d"][:, k] for k in keep]
    )
    # Every output that carries a sizeable part of the disturbance (a quarter of the
    # largest RMS; the knees' outputs see little of it) follows it closely ...
    rms = np.sqrt((true**2).mean(axis=1))
    big = np.flatnonzero(rms >= 0.25 * rms.max())
    assert big.size >= 2
    for i in big:
        corr = np.corrcoef(est[i], true[i])[0, 1]
        assert corr > 0.9, (i, corr)
    # ... and the estimate accounts for most of the whole.
    assert np.corrcoef(est.ravel(), true.ravel())[0, 1] > 0.95
    assert np.linalg.norm(est - true) < 0.2 * np.linalg.norm(true)


@pytest.mark.parametrize("scenario", ["paper-disturbance", "mass-fault"])
def test_adaptive_states_stay_bounded_over_60_s(five_link_hzd, scenario) -> None:
    """Under the decaying disturbance and under the persistent mass fault every
    estimate stays in its projection set, and neither the bound nor the weights'
    norm grows over the last 20 s."""
    model, gait = five_link_hzd
    rnn = RecurrentRBF()
    c = AdaptiveSlidingMode(compensator=rnn, sample_time=1e-3)
    res = simulate(model, c, gait, t_final=60.0, scenario=scenarios.get(scenario))
    assert res.status == "completed", res.message
    z = res.z
    assert np.all(np.isfinite(z))
    sizes = rnn.sizes(model)
    parts = {}
    k = 1
    for name, n in sizes.items():
        parts[name] = z[k : k + n]
        k += n
    bound = z[0]
    assert 0 <= bound.min() and bound.max() <= c.bound_max + 1e-9
    assert bound.max() > c.bound0  # it did adapt
    m, sig, r, W = parts["m"], parts["sigma"], parts["r"], parts["W"]
    assert rnn.m_bounds[0] - 1e-6 <= m.min() and m.max() <= rnn.m_bounds[1] + 1e-6
    assert rnn.sigma_bounds[0] - 1e-6 <= sig.min() and sig.max() <= rnn.sigma_bounds[1] + 1e-6
    assert np.abs(r).max() <= rnn.r_max + 1e-6
    w_norm = np.sqrt((W**2).sum(axis=0))
    assert w_norm.max() <= rnn.w_max * 1.001
    assert np.abs(parts["psi"]).max() <= 1.0 + 1e-9  # delayed field outputs, in (0, 1]
    mid = (res.t > 20) & (res.t < 40)
    late = res.t >= 40
    # Settled, not ratcheting (without the leaks both grew ~10 % per 20 s here).
    assert w_norm[late].max() <= 1.05 * w_norm[mid].max()
    assert bound[late].max() <= 1.05 * bound[mid].max()


def test_full_adaptive_closed_loop_runs_compiled(five_link_hzd) -> None:
    model, gait = five_link_hzd
    c = AdaptiveSlidingMode(compensator=RecurrentRBF())
    cl = ClosedLoop(model, c, reference_from_gait(model, gait))
    fns = cl.compiled(200)
    assert cl.is_compiled
    res = simulate(model, c, gait, t_final=1.0)
    assert res.info["compiled"] is True
    # The compiled step and the virtual machine's agree.
    X = cl.initial_state(_perturbed(model, gait))
    data = list(cl.data().values())
    vm = cl.functions()["step"](X, 0.0, 1e-3, *data)[0]
    cc = fns["step"](X, 0.0, 1e-3, *data)[0]
    np.testing.assert_allclose(np.asarray(cc).ravel(), np.asarray(vm).ravel(), atol=1e-10)


def test_pd_and_computed_torque_keep_their_roles_in_the_comparison(paper_result) -> None:
    """Sanity of the comparison: the model-based laws track the undisturbed gait more
    closely than PD before the event."""
    for name in ("computed-torque", "smc", "adaptive-smc", "adaptive-smc+rnn"):
        assert (
            paper_result.row("A", name)["rms_error_pre"]
            < paper_result.row("A", "pd")["rms_error_pre"]
        )


def test_experiment_cli_writes_the_tables(five_link_hzd, tmp_path, capsys) -> None:
    _model, gait = five_link_hzd
    path = gait.save(tmp_path / "gait.h5")
    code = main(
        [
            "experiment",
            "paper",
            "--gait",
            str(path),
            "--scenarios",
            "C",
            "--steps",
            "4",
            "--no-held-out",  # tests/test_evaluation.py runs the held-out comparison
            "--out",
            str(tmp_path / "out"),
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "adaptive-smc+rnn" in text and "recovery" in text
    assert "Tuned gains" in text and "Held-out cases" not in text
    out = tmp_path / "out"
    csv = (out / "paper.csv").read_text().splitlines()
    assert csv[0].startswith("configuration,scenario,variant,controller,status")
    assert len(csv) == 1 + 2 * 5  # both configurations
    assert {line.split(",")[0] for line in csv[1:]} == {"as published", "tuned"}
    md = (out / "paper.md").read_text()
    assert md.count("| C ") == 10
    assert (out / "tuning.json").is_file() and not (out / "comparison.csv").exists()
    assert main(["experiment", "paper", "--scenarios", "D"]) == 2
    assert "unknown scenario" in capsys.readouterr().err
    assert main(["experiment", "paper", "--steps", "0"]) == 2


def test_controllers_are_compared_with_the_same_settings() -> None:
    ctrls = paper_controllers(sample_time=2e-3)
    assert set(ctrls) == {"pd", "computed-torque", "smc", "adaptive-smc", "adaptive-smc+rnn"}
    assert all(c.sample_time == 2e-3 for c in ctrls.values())
    assert ctrls["adaptive-smc+rnn"].compensator.delay == 2e-3
    assert isinstance(ctrls["pd"], PD) and isinstance(ctrls["computed-torque"], ComputedTorque)


@pytest.mark.parametrize("n_in, nR", [(8, 5), (10, 12)])
def test_closed_form_gradients_match_automatic_differentiation(n_in, nR) -> None:
    """The network's adaptive laws use closed-form derivatives of s' delta_hat (error
    inputs: 2 nu = 8; state inputs of the five-link walker: 2 nq = 10, 12 fields)."""
    rng = np.random.default_rng(3)
    nu = 4
    x, psi, r = rng.normal(size=n_in), rng.uniform(0, 1, nR), rng.normal(size=nR) * 0.3
    m, sig = rng.normal(size=(n_in, nR)), rng.uniform(0.5, 2, (n_in, nR))
    W, s = rng.normal(size=(nR, nu)), rng.normal(size=nu)
    ms, ss_, rs = ca.SX.sym("m", n_in, nR), ca.SX.sym("s", n_in, nR), ca.SX.sym("r", nR)
    phi, dh, gm, gs, gr = RecurrentRBF.gradients(
        ca.DM(x), ms, ss_, rs, ca.DM(psi), ca.DM(W), ca.DM(s)
    )
    obj = ca.dot(ca.DM(s), dh)
    auto = [ca.gradient(obj, ca.vec(v)) for v in (ms, ss_, rs)]
    f = ca.Function("f", [ms, ss_, rs], [phi, dh, gm, gs, gr, *auto])
    out = [np.asarray(v).ravel() for v in f(m, sig, r)]
    # Phi and delta_hat from their definitions (eq. 15-16 with the square).
    a = (x[:, None] + r[None, :] * psi[None, :] - m) / sig
    phi_ref = np.exp(-(a**2).sum(axis=0))
    np.testing.assert_allclose(out[0], phi_ref, rtol=1e-12)
    np.testing.assert_allclose(out[1], W.T @ phi_ref, rtol=1e-12)
    for mine, ref in zip(out[2:5], out[5:8]):
        np.testing.assert_allclose(mine, ref, rtol=1e-10, atol=1e-14)
