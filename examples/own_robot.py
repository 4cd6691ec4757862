"""A robot of your own, from a TOML file: its facts and two physics checks.

Run: ``python own_robot.py [robots/three_link.toml]``. The description is plain data
(loading it never executes code); every model function works on it at once.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import gaitopt


def main() -> None:
    path = (
        Path(sys.argv[1])
        if len(sys.argv) > 1
        else Path(__file__).parent / "robots" / "three_link.toml"
    )
    robot = gaitopt.load_robot(path)
    model = gaitopt.build_model(robot)
    print(model)
    print("coordinates:", ", ".join(model.coordinate_names))
    print("actuated joints:", ", ".join(model.input_names))
    print(f"total mass {model.total_mass:.3f} kg, leg length {model.leg_length:.3f} m")

    rng = np.random.default_rng(0)
    q, dq = rng.uniform(-0.5, 0.5, model.nq), rng.uniform(-2.0, 2.0, model.nq)

    # dM/dt - 2C is skew-symmetric (C from the Christoffel symbols of M).
    h = 1e-6
    dM = (np.asarray(model.M(q + h * dq)) - np.asarray(model.M(q - h * dq))) / (2 * h)
    N = dM - 2 * np.asarray(model.C(q, dq))
    print(f"max |N + N^T| with N = dM/dt - 2C: {np.abs(N + N.T).max():.2e}")

    # With zero torque, the total energy is conserved along the flow (RK4, 1 ms steps).
    def f(x: np.ndarray) -> np.ndarray:
        ddq = np.asarray(model.forward_dynamics(x[: model.nq], x[model.nq :], np.zeros(model.nu)))
        return np.concatenate([x[model.nq :], ddq.ravel()])

    x, dt = np.concatenate([q, dq]), 1e-3
    e0 = float(model.energy(x[: model.nq], x[model.nq :])[2])
    for _ in range(1000):
        k1 = f(x)
        k2 = f(x + dt / 2 * k1)
        k3 = f(x + dt / 2 * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    e1 = float(model.energy(x[: model.nq], x[model.nq :])[2])
    print(f"energy drift over 1 s with zero torque: {abs(e1 - e0):.2e} J (of {e0:.3f} J)")


if __name__ == "__main__":
    main()
