"""Units of the simulator: one loop for both integrators, the disturbance protocol,
the structure cache, settings, events and the stored schema."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any, get_args

import casadi as ca
import h5py
import numpy as np
import pytest

import gaitopt
from gaitopt import problems
from gaitopt._util.cache import LRUCache
from gaitopt.controllers import ComputedTorque
from gaitopt.sim import closed_loop as closed_loop_module
from gaitopt.sim.closed_loop import FallLimits, closed_loop
from gaitopt.sim.disturbances import Disturbance, JointTorque, ParameterFault, PushForce
from gaitopt.sim.events import Events
from gaitopt.sim.poincare import LimitCycleStatus, find_limit_cycle, return_map
from gaitopt.sim.settings import SimSettings, SimStatus
from gaitopt.sim.simulation import SimResult, load_sim, simulate

# Tedrake's passive compass gait fixed point (see test_simulate.py), off the cycle.
COMPASS_X0 = np.array([-0.2187, 0.3234, 1.0918 + 0.02, 0.3772 - 0.02])


@pytest.fixture(scope="module")
def compass() -> gaitopt.BipedModel:
    return gaitopt.build_model(problems.get("compass_gait", g=9.8, slope=math.radians(3)))


@pytest.fixture(scope="module")
def five_link() -> gaitopt.BipedModel:
    return gaitopt.build_model(problems.get("five_link"))


def _pre_impact_columns(res: SimResult) -> list[int]:
    """The sample of each impact's pre-impact state."""
    cols = []
    for k in range(res.n_steps):
        hits = np.flatnonzero(
            (res.t == res.events.t[k]) & np.all(res.x == res.events.x_minus[:, [k]], axis=0)
        )
        assert hits.size == 1
        cols.append(int(hits[0]))
    return cols


# ------------------------------------------------------- one loop, two integrators
def test_both_integrators_record_the_pre_impact_sample_alike(compass) -> None:
    rk4 = simulate(compass, x0=COMPASS_X0, t_final=6.0, max_steps=5)
    ada = simulate(compass, x0=COMPASS_X0, t_final=6.0, max_steps=5, integrator="adaptive")
    assert rk4.status == ada.status == "max_steps"
    np.testing.assert_allclose(rk4.events.t, ada.events.t, atol=1e-4)
    slope = compass.robot.slope
    normal = np.array([math.sin(slope), math.cos(slope)])
    for res in (rk4, ada):
        cols = _pre_impact_columns(res)
        # The pre-impact sample carries the diagnostics of the state itself: the swing
        # foot on the ground, and the hip height and energy of x_minus.
        np.testing.assert_allclose(res.signals["swing_height"][cols], 0.0, atol=1e-8)
        for k, c in enumerate(cols):
            q, dq = res.events.x_minus[:2, k], res.events.x_minus[2:, k]
            hip = np.asarray(compass.points(q=q)["hip"], float).ravel()
            assert res.signals["hip_height"][c] == pytest.approx(normal @ hip, abs=1e-12)
            energy = float(compass.energy(q=q, dq=dq)["total"])
            assert res.energy[c] == pytest.approx(energy, abs=1e-9)
        # Each impact's sample comes just before the post-impact one, at the same time.
        assert all(res.t[c + 1] == res.t[c] for c in cols[:-1])
        np.testing.assert_array_equal(res.x[:, np.array(cols[:-1]) + 1], res.events.x_plus[:, :-1])


def test_both_integrators_end_a_fall_alike(five_link) -> None:
    x0 = np.r_[0.3 * np.ones(5), np.zeros(5)]
    rk4 = simulate(five_link, x0=x0, t_final=5.0)
    ada = simulate(five_link, x0=x0, t_final=5.0, integrator="adaptive")
    assert rk4.status == ada.status == "fell"
    assert rk4.message == ada.message
    # The sample whose step fell is not kept by either.
    np.testing.assert_allclose(rk4.t, ada.t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rk4.x, ada.x, atol=1e-6)


# ------------------------------------------------------------ disturbance protocol
@dataclasses.dataclass(frozen=True)
class StepForce:
    """A constant generalised force ``Q`` from ``start`` on, written against the
    Disturbance protocol alone."""

    Q: tuple[float, ...]
    start: float = 0.0

    def check(self, model: Any) -> None:
        if len(self.Q) != model.nq:
            raise ValueError(f"StepForce.Q: must have {model.nq} entries, got {len(self.Q)}")

    def size(self, model: Any) -> int:
        return 1 + model.nq

    def pack(self, model: Any) -> list[float]:
        return [self.start, *self.Q]

    def generalized_force(
        self, model: Any, q: ca.SX, t: ca.SX, p_plant: ca.SX, data: ca.SX
    ) -> tuple[ca.SX, ca.SX]:
        Q = ca.if_else(t >= data[0], data[1:], ca.SX.zeros(model.nq))
        return Q, ca.SX.zeros(model.nu)

    def breakpoints(self) -> tuple[float, ...]:
        return (self.start,)

    def structure(self) -> str:
        return "StepForce"


@pytest.mark.parametrize("integrator", ["rk4", "adaptive"])
def test_a_new_disturbance_kind_works_through_the_protocol(five_link_hzd, integrator) -> None:
    model, gait = five_link_hzd
    assert isinstance(StepForce((0.0,) * 5), Disturbance)
    # 3 N m on the swing hip from t = 0.05 s is the generalised force B[:, 2] * 3.
    torque = JointTorque(start=0.05, amplitude=3.0, joints=("swing_hip",))
    Q = tuple(float(v) for v in model.B @ torque.torques(model))
    assert Q == (0.0, 0.0, -3.0, 3.0, 0.0)
    ct = ComputedTorque()
    kw = {"t_final": 0.3, "integrator": integrator}
    a = simulate(model, ct, gait, disturbances=[torque], **kw)
    b = simulate(model, ct, gait, disturbances=[StepForce(Q, 0.05)], **kw)
    free = simulate(model, ct, gait, **kw)
    assert a.status == b.status == "completed"
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_allclose(b.x, a.x, atol=1e-12)
    np.testing.assert_allclose(b.u, a.u, atol=1e-9)
    assert np.abs(b.x[:, -1] - free.x[:, -1]).max() > 1e-4  # it did push
    before = b.t < 0.05
    np.testing.assert_allclose(b.x[:, before], free.x[:, before], atol=1e-12)
    # Its numbers are inputs: another value, the same structure.
    cl1 = closed_loop(model, ct, gait, disturbances=[StepForce(Q, 0.05)])
    cl2 = closed_loop(model, ct, gait, disturbances=[StepForce(tuple(2 * v for v in Q), 0.1)])
    assert cl1.loop is cl2.loop
    assert cl2.breakpoints(1.0) == [0.1]


def test_a_foot_resting_on_the_ground_does_not_stall_the_adaptive_integrator(five_link) -> None:
    """Upright with both feet on the ground, the swing height is zero throughout; the
    touchdown event fires at every segment start, and the run still advances."""
    rk4 = simulate(five_link, x0=np.zeros(10), t_final=0.05)
    ada = simulate(five_link, x0=np.zeros(10), t_final=0.05, integrator="adaptive")
    assert rk4.status == ada.status == "completed"
    assert rk4.n_steps == ada.n_steps == 0
    assert ada.t[-1] == pytest.approx(0.049)
    np.testing.assert_allclose(ada.x, 0.0, atol=1e-12)


def test_disturbance_sizes_are_checked(five_link) -> None:
    with pytest.raises(ValueError, match=r"StepForce\.Q: must have 5 entries"):
        closed_loop(five_link, disturbances=[StepForce((1.0, 2.0))])
    with pytest.raises(TypeError, match="disturbances: unknown disturbance"):
        closed_loop(five_link, disturbances=[object()])


# ------------------------------------------------------------------ the cache
def test_cached_structure_does_not_leak_gains_between_runs(five_link_hzd) -> None:
    model, gait = five_link_hzd
    gains1, gains2 = ComputedTorque(kp=400.0, kd=40.0), ComputedTorque(kp=100.0, kd=15.0)
    a1 = simulate(model, gains1, gait, t_final=0.6, x0=gait.x_plus + 0.02)
    b = simulate(model, gains2, gait, t_final=0.6, x0=gait.x_plus + 0.02)
    a2 = simulate(model, gains1, gait, t_final=0.6, x0=gait.x_plus + 0.02)
    cl1, cl2 = closed_loop(model, gains1, gait), closed_loop(model, gains2, gait)
    assert cl1.loop is cl2.loop  # one compiled structure
    np.testing.assert_array_equal(cl1.data()["ctrl"], [40.0, 400.0])
    np.testing.assert_array_equal(cl2.data()["ctrl"], [15.0, 100.0])
    for key in ("t", "x", "u", "energy"):
        np.testing.assert_array_equal(getattr(a2, key), getattr(a1, key))
    np.testing.assert_array_equal(a2.signals["signal_y"], a1.signals["signal_y"])
    assert np.abs(b.x[:, -1] - a1.x[:, -1]).max() > 1e-4  # the gains matter

    # Softer gains track the perturbed start more slowly.
    def error_at(res: SimResult, t: float) -> float:
        return float(np.abs(res.signals["signal_y"][:, np.searchsorted(res.t, t)]).max())

    assert error_at(b, 0.1) > 2 * error_at(a1, 0.1)


def test_the_structure_cache_is_bounded(compass, monkeypatch) -> None:
    assert isinstance(closed_loop_module.LOOP_CACHE, LRUCache)
    monkeypatch.setattr(closed_loop_module, "LOOP_CACHE", LRUCache(maxsize=2))
    params = ("stance_leg.mass", "swing_leg.mass", "hip_mass.mass")
    loops = [closed_loop(compass, faults=[ParameterFault(p, scale=1.0)]) for p in params]
    cache = closed_loop_module.LOOP_CACHE
    assert len(cache) == 2
    assert loops[0].structure() not in cache
    assert all(lp.structure() in cache for lp in loops[1:])
    again = closed_loop(compass, faults=[ParameterFault(params[0], scale=2.0)])
    assert again.loop is not loops[0].loop  # rebuilt after eviction
    assert closed_loop(compass, faults=[ParameterFault(params[0])]).loop is again.loop


# --------------------------------------------------------------- settings
def test_settings_are_validated_with_field_and_range() -> None:
    with pytest.raises(ValueError, match=r"h: must be a finite number > 0, got -0\.001"):
        SimSettings(h=-1e-3)
    with pytest.raises(ValueError, match="chunk: must be an integer >= 1, got 0"):
        SimSettings(chunk=0)
    with pytest.raises(ValueError, match="max_steps: must be an integer >= 1"):
        SimSettings(max_steps=0)
    with pytest.raises(ValueError, match="guard_distance: must be >= 0"):
        SimSettings(guard_distance=-0.1)
    with pytest.raises(ValueError, match="rtol: must be a finite number > 0"):
        SimSettings(rtol=math.nan)
    with pytest.raises(ValueError, match="integrator: must be 'rk4' or 'adaptive'"):
        SimSettings(integrator="euler")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"FallLimits\.min_step_duration: must be >= 0"):
        FallLimits(min_step_duration=-1.0)
    s = SimSettings(h=2e-3, max_steps=3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.h = 1e-3  # type: ignore[misc]
    assert s.fall == FallLimits()


def test_settings_object_and_keywords_give_the_same_run(compass) -> None:
    s = SimSettings(h=2e-3, chunk=50, max_steps=3)
    a = simulate(compass, x0=COMPASS_X0, t_final=5.0, settings=s)
    b = simulate(compass, x0=COMPASS_X0, t_final=5.0, h=2e-3, chunk=50, max_steps=3)
    assert a.status == b.status == "max_steps"
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.events.t, b.events.t)
    # A compass gait's straight legs: the guard distance defaults to 0.1 leg lengths.
    assert s.guard_for(compass) == pytest.approx(0.1 * compass.leg_length)
    with pytest.raises(TypeError, match="settings: give either settings= or the keywords h"):
        simulate(compass, x0=COMPASS_X0, settings=s, h=1e-3 / 2)


# ------------------------------------------------------------ vocabularies
def test_status_vocabularies() -> None:
    assert get_args(SimStatus) == ("completed", "max_steps", "fell", "diverged", "slipped")
    assert get_args(LimitCycleStatus) == ("converged", "not_converged", "failed")


def test_find_limit_cycle_takes_the_simulate_argument_order(compass, five_link_hzd) -> None:
    model, gait = five_link_hzd
    with pytest.raises(TypeError, match="argument order changed"):
        find_limit_cycle(compass, COMPASS_X0)
    with pytest.raises(TypeError, match="argument order changed"):
        find_limit_cycle(model, gait, ComputedTorque(), gait)
    with pytest.raises(TypeError, match="argument order changed"):
        return_map(compass, list(COMPASS_X0))
    # One application of the map from the published fixed point nearly returns to it.
    x = np.array([-0.2187, 0.3234, 1.0918, 0.3772])
    np.testing.assert_allclose(return_map(compass, state=x), x, atol=2e-3)


# ------------------------------------------------------------ events and storage
def test_events_are_a_frozen_record_that_reads_like_a_mapping(compass) -> None:
    res = simulate(compass, x0=COMPASS_X0, t_final=5.0, max_steps=3)
    ev = res.events
    assert isinstance(ev, Events) and ev.n == res.n_steps == 3
    assert ev["t"] is ev.t and ev.get("nothing", 7) == 7 and "speed" in ev
    assert dict(ev.items()).keys() == set(ev.keys()) == {f.name for f in dataclasses.fields(ev)}
    np.testing.assert_allclose(ev.speed, ev.step_length / ev.duration)
    np.testing.assert_allclose(np.diff(ev.t), ev.duration[1:])
    with pytest.raises(dataclasses.FrozenInstanceError):
        ev.t = np.zeros(3)  # type: ignore[misc]
    with pytest.raises(KeyError):
        ev["x"]


def _write_v1(path: Any, n: int, k: int, nx: int = 4) -> dict[str, np.ndarray]:
    """A gaitopt.sim version-1 file written with h5py alone, as the schema says."""
    rng = np.random.default_rng(1)
    events = {
        "t": np.sort(rng.uniform(0, 1, k)),
        "x_minus": rng.normal(size=(nx, k)),
        "x_plus": rng.normal(size=(nx, k)),
        "z_plus": np.zeros((0, k)),
        "impulse": rng.normal(size=(2, k)),
        "step_length": rng.uniform(0.1, 0.3, k),
        "duration": rng.uniform(0.5, 0.8, k),
        "energy_lost": rng.uniform(0, 1, k),
    }
    events["speed"] = events["step_length"] / events["duration"]
    with h5py.File(path, "w") as fh:
        fh.attrs["format"] = "gaitopt.sim"
        fh.attrs["version"] = 1
        fh.attrs["gaitopt_version"] = "0.0"
        fh.attrs["status"] = "max_steps"
        fh.attrs["message"] = "completed 2 steps"
        fh.attrs["model_hash"] = "abc"
        fh.attrs["info_json"] = json.dumps({"model_hash": "abc", "h": 0.001})
        fh["t"] = np.linspace(0, 1, n)
        fh["x"] = rng.normal(size=(nx, n))
        fh["u"] = np.zeros((0, n))
        fh["z"] = np.zeros((0, n))
        fh["energy"] = rng.normal(size=n)
        fh.create_group("signals")["swing_height"] = rng.normal(size=n)
        g = fh.create_group("events")
        for key, v in events.items():
            g[key] = v
    return events


def test_files_of_the_version_1_schema_load_and_round_trip(tmp_path) -> None:
    events = _write_v1(tmp_path / "old.h5", n=50, k=2)
    res = load_sim(tmp_path / "old.h5")
    assert res.status == "max_steps" and res.info["h"] == 0.001 and res.n_steps == 2
    assert isinstance(res.events, Events)
    for key, v in events.items():
        np.testing.assert_array_equal(getattr(res.events, key), v)
    # Written again, the file has the same layout and loads to the same numbers.
    res.save(tmp_path / "new.h5")
    with h5py.File(tmp_path / "old.h5") as a, h5py.File(tmp_path / "new.h5") as b:
        assert set(a) == set(b) and set(a["events"]) == set(b["events"])
        assert set(a["signals"]) == set(b["signals"])
        for key in events:
            assert b["events"][key].shape == a["events"][key].shape
    back = load_sim(tmp_path / "new.h5")
    for key in events:
        np.testing.assert_array_equal(back.events[key], res.events[key])
    # A file missing part of the schema is refused with its name.
    with h5py.File(tmp_path / "old.h5", "a") as fh:
        del fh["events"]["speed"]
    with pytest.raises(ValueError, match="/events: missing speed"):
        load_sim(tmp_path / "old.h5")


def test_push_and_torque_disturbances_pack_their_numbers(five_link) -> None:
    push = PushForce(point="hip", force=(20.0, -5.0), start=0.5, duration=0.2)
    torque = JointTorque(start=1.0, amplitude=2.0, decay=0.1, joints=("stance_hip",))
    cl = closed_loop(five_link, disturbances=[push, torque])
    np.testing.assert_array_equal(
        cl.data()["dist"], [0.5, 0.7, 20.0, -5.0, 1.0, 1e300, 0.1, 0.0, 2.0, 0.0, 0.0]
    )
    assert cl.breakpoints(5.0) == [0.5, 0.7, 1.0]
