"""The non-ideal plant: saturation, measurement noise, quantisation, delay, friction,
late impact, and model mismatch through parameter faults."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

import gaitopt
from gaitopt import problems
from gaitopt.controllers import AdaptiveSlidingMode, ComputedTorque, RecurrentRBF
from gaitopt.controllers.base import ControlContext, ControlLaw, Controller
from gaitopt.problems import scenarios
from gaitopt.sim.closed_loop import closed_loop
from gaitopt.sim.plant import Plant, input_relabelling, seed_state
from gaitopt.sim.reference import reference_from_gait
from gaitopt.sim.settings import SimSettings
from gaitopt.sim.simulation import SimResult, _run, simulate

TS = 1e-3  # the controllers' sample period (= h: every step is a sample)


class _Zero(Controller):
    """A sampled controller that applies no torque whatever it measures."""

    name = "zero"
    needs_reference = False

    def __init__(self) -> None:
        self.sample_time = TS

    def law(self, ctx: ControlContext) -> ControlLaw:
        return ControlLaw(u=ca.SX.zeros(ctx.model.nu))


@pytest.fixture(scope="module")
def walker(five_link_hzd):
    return five_link_hzd


def _x0(model, gait) -> np.ndarray:
    """The gait's post-impact state."""
    return reference_from_gait(model, gait).x0


def free_at(t: np.ndarray, res: SimResult) -> np.ndarray:
    """A run's states at times ``t`` (linear interpolation; held after its end)."""
    return np.array([np.interp(t, res.t, row) for row in res.x])


def _pre_impact(res: SimResult) -> np.ndarray:
    """The columns of the pre-impact samples (not controller samples)."""
    cols = []
    for k in range(res.n_steps):
        hits = np.flatnonzero(
            (res.t == res.events.t[k]) & np.all(res.x == res.events.x_minus[:, [k]], axis=0)
        )
        assert hits.size == 1
        cols.append(int(hits[0]))
    return np.asarray(cols, int)


def _samples(res: SimResult) -> np.ndarray:
    """The columns that are controller samples (with sample_time = h: all but the
    pre-impact ones)."""
    keep = np.ones(res.t.size, bool)
    keep[_pre_impact(res)] = False
    return np.flatnonzero(keep)


def _same(a: SimResult, b: SimResult) -> None:
    for k in ("t", "x", "u", "z", "energy"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    assert a.signals.keys() == b.signals.keys()
    for k in a.signals:
        np.testing.assert_array_equal(a.signals[k], b.signals[k], err_msg=k)


# ------------------------------------------------------------------ all off
@pytest.mark.parametrize("sample_time", [None, TS])
def test_an_ideal_plant_is_no_plant_bitwise(walker, sample_time) -> None:
    model, gait = walker
    c = ComputedTorque(sample_time=sample_time)
    a = simulate(model, c, gait, t_final=1.5)
    b = simulate(model, c, gait, t_final=1.5, plant=Plant())
    assert a.n_steps >= 2
    _same(a, b)
    assert (
        closed_loop(model, c, gait).structure()
        == closed_loop(model, c, gait, plant=Plant()).structure()
    )
    assert b.info["plant"] == repr(Plant())


def test_one_structure_serves_a_sweep_of_noise_levels_and_seeds(walker) -> None:
    model, gait = walker
    c = ComputedTorque(sample_time=TS)
    key = closed_loop(model, c, gait, plant=Plant(noise_q=1e-3)).structure()
    assert closed_loop(model, c, gait, plant=Plant(noise_dq=0.2, seed=9)).structure() == key
    assert closed_loop(model, c, gait, plant=Plant(noise_q=1e-3, delay=1)).structure() != key
    d1 = closed_loop(model, c, gait, plant=Plant(delay=1)).structure()
    assert closed_loop(model, c, gait, plant=Plant(delay=2)).structure() != d1


def test_noise_switched_on_with_zero_deviations_changes_nothing(walker) -> None:
    model, gait = walker
    c = ComputedTorque(sample_time=TS)
    ref = simulate(model, c, gait, t_final=1.5)
    cl = closed_loop(model, c, gait, plant=Plant(noise_q=1e-3, noise_dq=1e-2, seed=4))
    # The same compiled structure (noise on), run with the deviations 0.
    cl._data["plant"] = np.array([0.0, 0.0, seed_state(4)])
    out = _run(cl, SimSettings(), cl.reference.x0, None, 1.5)
    assert out["status"] == ref.status
    np.testing.assert_allclose(out["x"], ref.x, rtol=0, atol=1e-12)
    # At the controller's samples it measured the true state (the pre-impact
    # samples, at the time of the next sample, are not samples).
    t = out["t"]
    cols = np.flatnonzero(np.append(t[1:] != t[:-1], True))
    assert cols.size == t.size - ref.n_steps
    np.testing.assert_array_equal(out["signals"]["x_meas"][:, cols], out["x"][:, cols])


# -------------------------------------------------------------------- noise
def test_measurement_noise_has_the_stated_mean_and_deviation(walker) -> None:
    model, gait = walker
    sq, sdq = 1e-3, 1e-2
    res = simulate(
        model,
        ComputedTorque(sample_time=TS),
        gait,
        t_final=6.0,
        plant=Plant(noise_q=sq, noise_dq=sdq, seed=3),
    )
    assert res.status == "completed", res.message
    cols = _samples(res)
    assert cols.size >= 5000
    err = res.signals["x_meas"][:, cols] - res.x[:, cols]
    nq = model.nq
    n = cols.size
    for rows, sd in ((slice(0, nq), sq), (slice(nq, 2 * nq), sdq)):
        e = err[rows]
        assert abs(e.mean()) < 4 * sd / math.sqrt(e.size)
        np.testing.assert_allclose(e.std(axis=1), sd, rtol=0.05)
        # White: successive samples uncorrelated.
        lag1 = [np.corrcoef(r[:-1], r[1:])[0, 1] for r in e]
        assert np.max(np.abs(lag1)) < 4 / math.sqrt(n)
    # Different coordinates are independent too.
    assert abs(np.corrcoef(err[0], err[nq])[0, 1]) < 4 / math.sqrt(n)


def test_the_same_seed_repeats_the_run_and_another_seed_does_not(walker) -> None:
    model, gait = walker
    c = ComputedTorque(sample_time=TS)
    runs = [
        simulate(model, c, gait, t_final=1.0, plant=Plant(noise_q=1e-3, noise_dq=1e-2, seed=s))
        for s in (1, 1, 2)
    ]
    _same(runs[0], runs[1])
    assert not np.array_equal(runs[0].signals["x_meas"], runs[2].signals["x_meas"])
    assert not np.array_equal(runs[0].x, runs[2].x)


def test_the_plant_integrates_the_true_state_the_controller_sees_the_measurement(
    walker,
) -> None:
    model, gait = walker
    # A controller that ignores what it measures: the noise cannot reach the plant.
    clean = simulate(model, _Zero(), None, x0=_x0(model, gait), t_final=0.2)
    noisy = simulate(
        model,
        _Zero(),
        None,
        x0=_x0(model, gait),
        t_final=0.2,
        plant=Plant(noise_q=1e-2, noise_dq=0.1),
    )
    np.testing.assert_array_equal(noisy.x, clean.x)
    dev = np.abs(noisy.signals["x_meas"][:, 1:] - noisy.x[:, 1:])
    assert dev.min() > 0 and dev.max() > 1e-3
    # The true state is continuous (steps of ~h dq), the measurement jumps.
    assert np.abs(np.diff(noisy.x[: model.nq], axis=1)).max() < 0.02
    assert np.abs(np.diff(noisy.signals["x_meas"][: model.nq], axis=1)).max() > 0.02


# ----------------------------------------------------- quantisation, delay
def test_quantised_angles_are_multiples_of_the_resolution(walker) -> None:
    model, gait = walker
    res_q = 2 * math.pi / 2**12
    res = simulate(
        model, ComputedTorque(sample_time=TS), gait, t_final=1.5, plant=Plant(quantization=res_q)
    )
    assert res.n_steps >= 2
    nq = model.nq
    cols = _samples(res)
    qm, q = res.signals["x_meas"][:nq, cols], res.x[:nq, cols]
    np.testing.assert_allclose(qm, res_q * np.round(qm / res_q), rtol=0, atol=1e-12)
    assert np.abs(qm - q).max() <= res_q / 2 + 1e-12
    assert np.abs(qm - q).max() > res_q / 4
    np.testing.assert_array_equal(res.signals["x_meas"][nq:, cols], res.x[nq:, cols])


@pytest.mark.parametrize("delay", [1, 3])
def test_delayed_measurements_are_the_state_delay_samples_ago(walker, delay) -> None:
    model, gait = walker
    res = simulate(
        model, ComputedTorque(sample_time=TS), gait, t_final=1.5, plant=Plant(delay=delay)
    )
    assert res.n_steps >= 2
    nq = model.nq
    R = np.asarray(model.R)
    cols = _samples(res)
    xm, x, t = res.signals["x_meas"], res.x, res.t
    relabelled_once = 0
    for k in range(delay, cols.size):
        j, i = cols[k], cols[k - delay]
        expect = x[:, i]
        # Impacts between the measurement and its use relabel the buffer.
        n_imp = int(np.sum((res.events.t > t[i]) & (res.events.t <= t[j])))
        for _ in range(n_imp):
            expect = np.concatenate([R @ expect[:nq], R @ expect[nq:]])
        relabelled_once += n_imp == 1
        np.testing.assert_allclose(xm[:, j], expect, rtol=0, atol=1e-15)
    assert relabelled_once >= delay * res.n_steps
    # Before delay samples have been taken the controller sees the initial state.
    np.testing.assert_array_equal(xm[:, cols[:delay]], np.repeat(x[:, :1], delay, axis=1))


# ------------------------------------------------------------ torque limit
@pytest.mark.parametrize("sample_time", [None, TS])
def test_the_applied_torque_is_the_clipped_command(walker, sample_time) -> None:
    model, gait = walker
    limit = np.array([40.0, 25.0, 25.0, 40.0])
    res = simulate(
        model,
        ComputedTorque(sample_time=sample_time),
        gait,
        t_final=1.5,
        plant=Plant(torque_limit=tuple(limit)),
    )
    cmd = res.signals["u_command"]
    assert np.all(np.abs(res.u) <= limit[:, None])
    np.testing.assert_array_equal(res.u, np.clip(cmd, -limit[:, None], limit[:, None]))
    assert np.any(np.abs(cmd) > limit[:, None])  # the limit was reached


# ----------------------------------------------------------------- friction
def test_friction_dissipates_exactly_the_energy_the_plant_loses(walker) -> None:
    model, gait = walker
    plant = Plant(viscous=0.5, coulomb=(0.3, 0.2, 0.2, 0.3))
    h = 1e-4
    res = simulate(model, None, None, x0=_x0(model, gait), t_final=0.15, h=h, plant=plant)
    assert res.n_steps == 0 and res.t.size > 1000
    w = np.asarray(model.B).T @ res.dq
    tau_f = res.signals["tau_f"]
    power = np.sum(w * tau_f, axis=0)
    # Friction only slows the joints: it opposes every joint rate.
    assert np.all(w * tau_f <= 0)
    assert np.all(np.diff(res.energy) <= 1e-12)
    dissipated = np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(res.t))
    lost = res.energy[-1] - res.energy[0]
    assert dissipated < -0.01
    assert lost == pytest.approx(dissipated, rel=1e-5)
    # Without friction the passive flow conserves the energy.
    free = simulate(model, None, None, x0=_x0(model, gait), t_final=0.15, h=h)
    assert np.ptp(free.energy) < 1e-8
    # And the adaptive integrator agrees on the right-hand side with friction.
    ada = simulate(
        model, None, None, x0=_x0(model, gait), t_final=0.15, plant=plant, integrator="adaptive"
    )
    # (At the adaptive samples, the RK4 run interpolated: an error of h^2/8 |d2x/dt2|.)
    inside = ada.t <= res.t[-1]
    assert np.sum(inside) > 100
    rk4_at = np.array([np.interp(ada.t[inside], res.t, row) for row in res.x])
    np.testing.assert_allclose(ada.x[:, inside], rk4_at, rtol=0, atol=1e-5)
    both = inside & (ada.t <= free.t[-1])
    assert np.abs(ada.x[:, both] - free_at(ada.t[both], free)).max() > 1e-3


def test_the_friction_scenario_carries_its_plant(walker) -> None:
    model, gait = walker
    sc = scenarios.get("friction")
    assert sc.plant is not None and sc.plant.friction
    res = simulate(model, ComputedTorque(), gait, t_final=1.0, scenario=sc)
    assert "tau_f" in res.signals and res.info["plant"] == repr(sc.plant)
    with pytest.raises(ValueError, match="plant: the scenario 'friction' has a plant"):
        simulate(model, ComputedTorque(), gait, t_final=1.0, scenario=sc, plant=Plant())


# -------------------------------------------------------------- late impact
def test_late_impact_holds_the_torques_on_the_same_motors(walker) -> None:
    model, gait = walker
    late = 5
    P = input_relabelling(model)
    res = simulate(
        model, ComputedTorque(sample_time=TS), gait, t_final=1.5, plant=Plant(late_impact=late)
    )
    on_time = simulate(model, ComputedTorque(sample_time=TS), gait, t_final=1.5)
    assert res.n_steps >= 2
    for k, col in enumerate(_pre_impact(res)):
        t_e = res.events.t[k]
        held = P @ res.u[:, col]
        after = np.flatnonzero((res.t >= t_e) & (res.t < t_e + late * TS - 0.5 * TS))
        after = after[after != col]
        assert after.size == late
        np.testing.assert_array_equal(res.u[:, after], np.repeat(held[:, None], late, axis=1))
        # Then the controller samples again.
        assert not np.array_equal(res.u[:, after[-1] + 1], held)
    # On time, the controller samples at the impact: the torques change at once.
    col = _pre_impact(on_time)[0]
    assert not np.allclose(on_time.u[:, col + 1], P @ on_time.u[:, col])


def test_the_input_relabelling_swaps_the_legs_motors(walker) -> None:
    model, _ = walker
    P = input_relabelling(model)
    np.testing.assert_array_equal(P, np.eye(4)[:, ::-1])
    np.testing.assert_allclose(np.asarray(model.B) @ P, np.asarray(model.R) @ model.B)


# --------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "field, value",
    [
        ("noise_q", 1e-3),
        ("noise_dq", 1e-3),
        ("delay", 1),
        ("quantization", 1e-3),
        ("late_impact", 1),
    ],
)
@pytest.mark.parametrize("controller", [None, ComputedTorque()])
def test_measurement_and_timing_need_a_sampled_controller(walker, field, value, controller) -> None:
    model, gait = walker
    with pytest.raises(ValueError, match=rf"Plant\.{field}: needs a sampled controller"):
        simulate(model, controller, gait, t_final=0.1, plant=Plant(**{field: value}))


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"noise_q": -1e-3}, ValueError, r"Plant\.noise_q: must be >= 0"),
        ({"noise_dq": True}, TypeError, r"Plant\.noise_dq: must be a number >= 0"),
        ({"noise_q": "0.1"}, TypeError, r"Plant\.noise_q: must be a number >= 0"),
        ({"delay": 1.0}, TypeError, r"Plant\.delay: must be an integer >= 0"),
        ({"delay": True}, TypeError, r"Plant\.delay: must be an integer >= 0"),
        ({"delay": -1}, ValueError, r"Plant\.delay: must be an integer >= 0"),
        ({"late_impact": 0.5}, TypeError, r"Plant\.late_impact: must be an integer >= 0"),
        ({"seed": -2}, ValueError, r"Plant\.seed: must be an integer >= 0"),
        ({"torque_limit": 0.0}, ValueError, r"Plant\.torque_limit: must be > 0"),
        ({"torque_limit": "10"}, TypeError, r"Plant\.torque_limit: must be a number > 0"),
        ({"torque_limit": (10, None)}, TypeError, r"Plant\.torque_limit\[1\]: must be a number"),
        ({"viscous": -0.1}, ValueError, r"Plant\.viscous: must be >= 0"),
        ({"coulomb": (0.1, -0.1)}, ValueError, r"Plant\.coulomb\[1\]: must be >= 0"),
        ({"coulomb_width": 0.0}, ValueError, r"Plant\.coulomb_width: must be > 0"),
        ({"quantization": math.inf}, ValueError, r"Plant\.quantization: must be finite"),
    ],
)
def test_bad_plant_values_name_the_field_and_the_range(kwargs, error, match) -> None:
    with pytest.raises(error, match=match):
        Plant(**kwargs)


def test_per_actuator_arrays_must_fit_the_model(walker) -> None:
    model, gait = walker
    for field in ("torque_limit", "viscous", "coulomb"):
        with pytest.raises(ValueError, match=rf"Plant\.{field}: .*one per actuator \(4\), got 3"):
            simulate(model, None, gait, t_final=0.1, plant=Plant(**{field: (1.0, 2.0, 3.0)}))
    compass = gaitopt.build_model(problems.get("compass_gait"))
    with pytest.raises(ValueError, match="the model has none"):
        closed_loop(compass, plant=Plant(viscous=0.1))
    with pytest.raises(TypeError, match="plant: expected a Plant"):
        simulate(model, None, gait, t_final=0.1, plant="noisy")  # type: ignore[arg-type]


# ------------------------------------------------------------ model mismatch
@pytest.mark.parametrize(
    "name, param", [("length-fault", "stance_thigh.length"), ("com-fault", "torso.com")]
)
def test_geometry_faults_change_the_plant_not_the_controllers_model(walker, name, param) -> None:
    model, gait = walker
    sc = scenarios.get(name, start=0.0)
    assert [f.param for f in sc.faults] == [param]
    c = ComputedTorque()
    nominal = simulate(model, c, gait, t_final=0.3)
    faulty = simulate(model, c, gait, t_final=0.3, scenario=sc)
    # The same state gives the same torques: the controller's model is nominal ...
    np.testing.assert_array_equal(faulty.x[:, 0], nominal.x[:, 0])
    np.testing.assert_allclose(faulty.u[:, 0], nominal.u[:, 0], rtol=1e-12)
    # ... while the plant differs: its energy and what it does with the torques.
    assert abs(faulty.energy[0] - nominal.energy[0]) > 1e-3
    assert np.abs(nominal.signals["delta"]).max() < 1e-8
    assert np.abs(faulty.signals["delta"][:, 0]).max() > 1e-2
    assert np.abs(faulty.x[:, -1] - nominal.x[:, -1]).max() > 1e-3


# ---------------------------------------------------------- adaptive, noisy
def _bound_and_weights(res, comp, model):
    bound = res.signals["signal_bound"].ravel()
    sizes = comp.sizes(model)
    w0 = res.z.shape[0] - comp.state_size(model) + sizes["m"] + sizes["sigma"] + sizes["r"]
    return bound, np.linalg.norm(res.z[w0 : w0 + sizes["W"]], axis=0)


def test_adaptive_states_stay_bounded_under_noise_over_60_s(walker) -> None:
    """With encoder-level noise (2e-4 rad, 2e-3 rad/s: the evaluation's sensors) the
    adaptive bound and the network's weights settle: neither grows over the last 20 s
    beyond its level over the 20 s before (the sigma-modifications' leaks balance the
    noise's excursions out of the boundary layer)."""
    model, gait = walker
    comp = RecurrentRBF(delay=1e-3)
    c = AdaptiveSlidingMode(compensator=comp, sample_time=1e-3)
    res = simulate(model, c, gait, t_final=60.0, plant=Plant(noise_q=2e-4, noise_dq=2e-3, seed=1))
    assert res.status == "completed", res.message
    assert res.t[-1] == pytest.approx(60.0, abs=2e-3)
    bound, w_norm = _bound_and_weights(res, comp, model)
    assert bound.min() >= 0 and bound.max() <= c.bound_max
    assert w_norm.max() <= comp.w_max * (1 + 1e-6)
    mid, late = (res.t >= 20.0) & (res.t < 40.0), res.t >= 40.0
    for v in (bound, w_norm):
        assert v[late].max() <= 1.1 * v[mid].max()
    assert bound.max() < 0.25 * c.bound_max  # far from the ceiling


def test_a_boundary_layer_thinner_than_the_noise_floor_drives_the_bound_up(walker) -> None:
    """Five times that noise puts the RMS of s above the default layer (Phi = 0.05):
    the dead zone never engages, the bound climbs to its ceiling within two seconds
    (and the walker falls). The layer must be thicker than the noise floor of s."""
    model, gait = walker
    comp = RecurrentRBF(delay=1e-3)
    c = AdaptiveSlidingMode(compensator=comp, sample_time=1e-3)
    res = simulate(model, c, gait, t_final=5.0, plant=Plant(noise_q=1e-3, noise_dq=1e-2, seed=1))
    s = res.signals["signal_s"]
    early = res.t < 1.0
    assert np.sqrt(np.mean(s[:, early] ** 2)) > float(c.phi)
    bound, _ = _bound_and_weights(res, comp, model)
    assert bound[res.t < 2.0].max() >= 0.95 * c.bound_max
    assert res.status == "fell"
