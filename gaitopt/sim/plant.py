"""Non-ideal plant options of the closed loop: actuators, sensors, friction, timing.

A :class:`Plant` makes the simulated robot less flattering than the
controller's model. Every option is off by default, and ``Plant()`` (all
off) is the same closed loop as no plant at all.

Actuators
    ``torque_limit``: the applied torque is ``clip(u_command, -limit,
    limit)`` (saturation; the controller does not model it).
Sensors (sampled controllers only)
    at every controller sample the true state goes through
    sensor -> quantise (``quantization``, q only) -> noise (``noise_q``,
    ``noise_dq``, white Gaussian, seeded) -> delay (``delay`` samples); the
    controller's law sees only the result, the plant integrates the true
    state.
Friction
    ``viscous`` and ``coulomb`` joint friction on the actuated joints,
    ``tau_f = -viscous w - coulomb tanh(w / coulomb_width)`` with the joint
    rates ``w = B^T dq``, entering as the generalised force ``B tau_f``.
Timing (sampled controllers only)
    ``late_impact``: the controller learns of an impact this many samples
    late, and meanwhile keeps its held torques on the same physical motors.

Per-actuator numbers (``torque_limit``, ``viscous``, ``coulomb``) are given
in the model's input order (``model.input_names``, e.g. ``stance_knee,
stance_hip, swing_hip, swing_knee``): they belong to the *roles*, which the
physical motors exchange at every impact. Give numbers symmetric under the
leg relabelling (or one number) for identical left and right motors.

The options that are on (and the delay and late-impact counts) are the
plant's :meth:`Plant.structure`, part of the compiled loop's structure key;
every other number is the compiled functions' ``plant`` input
(:meth:`Plant.pack`), so one compiled loop serves a whole sweep of noise
levels, limits or seeds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._util.validate import WrongType, integer, is_number, number, show

__all__ = ["LCG_MODULUS", "LCG_MULTIPLIER", "Plant", "input_relabelling", "seed_state"]

#: Park-Miller minimal standard generator: ``x <- 16807 x mod (2^31 - 1)``.
LCG_MULTIPLIER = 16807.0
LCG_MODULUS = 2147483647.0

_Vector = float | Sequence[float]


def _ndim(value: Any) -> int:
    """``value``'s number of dimensions (-1 for ragged nesting)."""
    try:
        return int(np.ndim(np.asarray(value, dtype=object)))
    except ValueError:
        return -1


def _coefficients(name: str, value: Any, *, positive: bool) -> float | tuple[float, ...]:
    """A number or a sequence of numbers, all >= 0 (> 0 if ``positive``); never coerced."""
    bound = "> 0" if positive else ">= 0"
    if is_number(value):
        return number(name, value, lo=0.0, lo_open=positive)
    if (
        isinstance(value, (str, bytes))
        or not isinstance(value, (Sequence, np.ndarray))
        or _ndim(value) != 1
    ):
        raise WrongType(
            f"{name}: must be a number {bound} or one per actuator, got {type(value).__name__}"
        )
    values = (
        list(np.asarray(value, dtype=object).ravel())
        if isinstance(value, np.ndarray)
        else list(value)
    )
    if not values:
        raise ValueError(f"{name}: must be a number {bound} or one per actuator, got none")
    out = []
    for i, v in enumerate(values):
        if not is_number(v):
            raise WrongType(f"{name}[{i}]: must be a number {bound}, got {show(v)}")
        out.append(number(f"{name}[{i}]", v, lo=0.0, lo_open=positive))
    return tuple(out)


def _flag_number(name: str, value: Any, *, lo: float, lo_open: bool = False) -> float:
    """A number >= ``lo`` (> if ``lo_open``): a wrong type (a bool, a string) is a TypeError."""
    if not is_number(value):
        raise WrongType(
            f"{name}: must be a number {'>' if lo_open else '>='} {lo}, got {show(value)}"
        )
    return number(name, value, lo=lo, lo_open=lo_open)


def _flag_integer(name: str, value: Any, lo: int, hi: int | None = None) -> int:
    if not isinstance(value, (int, np.integer)) or isinstance(value, (bool, np.bool_)):
        raise WrongType(f"{name}: must be an integer >= {lo}, got {show(value)}")
    return integer(name, value, lo=lo, hi=hi)


#: Most samples of measurement delay or late impact (each a buffer of the generated code).
MAX_SAMPLES = 1000


def input_relabelling(model: Any) -> np.ndarray:
    """The inputs' relabelling at an impact: ``u_plus = P u_minus`` (``nu x nu``).

    Derived from the configuration's relabelling ``q_plus = R q_minus`` and
    the input matrix: the same physical torques give ``B u_plus = R B
    u_minus``, so ``P = pinv(B) R B``. For the preset walkers ``P`` swaps
    the legs' motors (a permutation).

    Raises
    ------
    ValueError
        If no such ``P`` exists (``B P != R B``).
    """
    B = np.asarray(model.B, float).reshape(model.nq, model.nu)
    R = np.asarray(model.R, float)
    if model.nu == 0:
        return np.zeros((0, 0))
    P = np.linalg.pinv(B) @ R @ B
    if not np.allclose(B @ P, R @ B, atol=1e-12):
        raise ValueError(
            "model: the leg relabelling does not map the actuated inputs onto each other "
            "(no P with B P = R B)"
        )
    # Exact integers where they are meant (a permutation, up to pinv's rounding).
    snapped = np.round(P)
    return np.where(np.abs(P - snapped) < 1e-9, snapped, P) + 0.0


def seed_state(seed: int) -> float:
    """The generator's first state for ``seed``: a SplitMix64 hash of the seed
    mapped into ``[1, 2^31 - 2]`` (nearby seeds give unrelated streams)."""
    z = (int(seed) + 0x9E3779B97F4A7C15) & 0xFFFFFFFFFFFFFFFF
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & 0xFFFFFFFFFFFFFFFF
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & 0xFFFFFFFFFFFFFFFF
    z ^= z >> 31
    return float(z % (int(LCG_MODULUS) - 1) + 1)


@dataclass(frozen=True)
class Plant:
    """Non-ideal actuators, sensors, friction and timing (see the module docstring).

    Every option is off by default; ``Plant()`` is the ideal plant.

    Parameters
    ----------
    torque_limit : float or sequence of float, optional
        Actuator saturation, N m (> 0; one for all or one per actuator, in
        ``model.input_names`` order). The applied
        torque is ``clip(u_command, -limit, limit)``; the result's ``u`` is
        the applied torque and ``signals["u_command"]`` the commanded one.
        ``None``: no limit. Applies to continuous and sampled controllers.
    noise_q : float
        Standard deviation of the additive white Gaussian noise on the
        measured ``q``, rad (>= 0), drawn once per controller sample.
    noise_dq : float
        The same for the measured ``dq``, rad/s (>= 0).
    seed : int
        Seed of the noise (>= 0). The generator (Park-Miller minimal
        standard, ``x <- 16807 x mod (2^31 - 1)``, with Box-Muller for the
        Gaussians) runs inside the compiled loop: the same seed gives the
        same run, and the seed is a number of the run, not of the compiled
        structure.
    delay : int
        Measurement delay in controller samples (>= 0): at sample ``k`` the
        controller sees the measurement taken at sample ``k - delay`` (until
        ``delay`` samples have been taken, the initial state). At an impact
        the buffered measurements are relabelled with the model's leg
        relabelling: the controller's software knows the legs swapped.
    quantization : float
        Encoder resolution of ``q``, rad (>= 0; 0: none): the measured ``q``
        is ``resolution * floor(q / resolution + 0.5)``. ``dq`` is not
        quantised (a separate velocity measurement).
    viscous : float or sequence of float
        Viscous joint friction on each actuated joint, N m s/rad (>= 0; one
        for all or one per actuator).
    coulomb : float or sequence of float
        Coulomb joint friction, N m (>= 0; one for all or one per actuator),
        smoothed by ``tanh(w / coulomb_width)``.
    coulomb_width : float
        Joint rate of the Coulomb friction's smoothing, rad/s (> 0, default
        0.01).
    late_impact : int
        The controller learns of an impact this many controller samples late
        (>= 0; 0: at once, the ideal). Meanwhile it does not sample and keeps
        applying its held torques to the same physical motors (mapped
        through :func:`input_relabelling`); it samples ``late_impact``
        sample periods after the impact.

    Notes
    -----
    Measurement noise, delay, quantisation and late impact need a sampled
    controller (``controller.sample_time`` set): :meth:`check` says so.
    """

    torque_limit: _Vector | None = None
    noise_q: float = 0.0
    noise_dq: float = 0.0
    seed: int = 0
    delay: int = 0
    quantization: float = 0.0
    viscous: _Vector = 0.0
    coulomb: _Vector = 0.0
    coulomb_width: float = 0.01
    late_impact: int = 0

    def __post_init__(self) -> None:
        s = object.__setattr__
        if self.torque_limit is not None:
            s(
                self,
                "torque_limit",
                _coefficients("Plant.torque_limit", self.torque_limit, positive=True),
            )
        s(self, "noise_q", _flag_number("Plant.noise_q", self.noise_q, lo=0.0))
        s(self, "noise_dq", _flag_number("Plant.noise_dq", self.noise_dq, lo=0.0))
        s(self, "seed", _flag_integer("Plant.seed", self.seed, lo=0))
        s(self, "delay", _flag_integer("Plant.delay", self.delay, lo=0, hi=MAX_SAMPLES))
        s(self, "quantization", _flag_number("Plant.quantization", self.quantization, lo=0.0))
        s(self, "viscous", _coefficients("Plant.viscous", self.viscous, positive=False))
        s(self, "coulomb", _coefficients("Plant.coulomb", self.coulomb, positive=False))
        s(
            self,
            "coulomb_width",
            _flag_number("Plant.coulomb_width", self.coulomb_width, lo=0.0, lo_open=True),
        )
        s(
            self,
            "late_impact",
            _flag_integer("Plant.late_impact", self.late_impact, lo=0, hi=MAX_SAMPLES),
        )

    # ------------------------------------------------------------ options
    @property
    def saturates(self) -> bool:
        """Whether the actuators saturate."""
        return self.torque_limit is not None

    @property
    def noisy(self) -> bool:
        """Whether the measurements are noisy."""
        return self.noise_q > 0 or self.noise_dq > 0

    @property
    def quantized(self) -> bool:
        return self.quantization > 0

    @property
    def friction(self) -> bool:
        """Whether the joints have friction."""
        return bool(np.any(np.asarray(self.viscous) > 0) or np.any(np.asarray(self.coulomb) > 0))

    @property
    def measures(self) -> bool:
        """Whether the controller sees a measured state other than the true one."""
        return self.noisy or self.quantized or self.delay > 0

    @property
    def is_ideal(self) -> bool:
        """Whether every option is off (the closed loop of no plant)."""
        return not (self.saturates or self.friction or self.measures or self.late_impact)

    def structure(self) -> str:
        """What the generated code depends on: which options are on, the delay and
        late-impact counts (no other number)."""
        return (
            f"Plant:sat={self.saturates}:noise={self.noisy}:quant={self.quantized}"
            f":delay={self.delay}:friction={self.friction}:late={self.late_impact}"
        )

    # ------------------------------------------------------------ numbers
    def _per_actuator(self, name: str, value: Any, nu: int) -> np.ndarray:
        arr = np.atleast_1d(np.asarray(value, float))
        if arr.size == 1:
            return np.full(nu, float(arr[0]))
        if arr.size != nu:
            raise ValueError(
                f"Plant.{name}: must be one number or one per actuator ({nu}), got {arr.size}"
            )
        return arr

    def check(self, model: Any, controller: Any = None) -> None:
        """Raise :class:`ValueError` if the plant does not fit ``model`` and ``controller``.

        Per-actuator arrays must have ``model.nu`` entries; the measurement
        options and late impact need a sampled controller.
        """
        nu = int(model.nu)
        if self.saturates:
            self._per_actuator("torque_limit", self.torque_limit, nu)
        self._per_actuator("viscous", self.viscous, nu)
        self._per_actuator("coulomb", self.coulomb, nu)
        if (self.saturates or self.friction) and nu == 0:
            raise ValueError(
                "Plant: torque_limit and friction act on actuated joints; the model has none"
            )
        sampled = controller is not None and getattr(controller, "sample_time", None) is not None
        if not sampled:
            for name, on in (
                ("noise_q", self.noise_q > 0),
                ("noise_dq", self.noise_dq > 0),
                ("delay", self.delay > 0),
                ("quantization", self.quantized),
                ("late_impact", self.late_impact > 0),
            ):
                if on:
                    raise ValueError(
                        f"Plant.{name}: needs a sampled controller (sample_time); "
                        f"the controller is {'none' if controller is None else 'continuous'}"
                    )
        if self.late_impact and nu:
            input_relabelling(model)

    def pack(self, model: Any) -> np.ndarray:
        """The plant's numbers, the compiled loop's ``plant`` input (the options that
        are on, in the order: torque limits (nu), noise std of q and dq, the
        generator's first state, resolution, viscous and Coulomb coefficients (nu
        each), Coulomb width)."""
        nu = int(model.nu)
        out: list[float] = []
        if self.saturates:
            out += list(self._per_actuator("torque_limit", self.torque_limit, nu))
        if self.noisy:
            out += [self.noise_q, self.noise_dq, seed_state(self.seed)]
        if self.quantized:
            out.append(self.quantization)
        if self.friction:
            out += list(self._per_actuator("viscous", self.viscous, nu))
            out += list(self._per_actuator("coulomb", self.coulomb, nu))
            out.append(self.coulomb_width)
        return np.asarray(out, float)
