"""The impacts of a simulation run: :class:`Events`.

One entry per impact (touchdown), in time order. ``Events`` is a frozen
record with named fields; it also reads like the mapping it replaces
(``events["t"]``, ``keys()``, ``items()``, ``get()``), so code written for a
dict of arrays keeps working.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

__all__ = ["EVENT_FIELDS", "DomainEvents", "DomainRecord", "Events", "ImpactRecord"]


@dataclass(frozen=True)
class ImpactRecord:
    """One impact, as the simulator records it (see :class:`Events` for the fields)."""

    t: float
    x_minus: np.ndarray
    x_plus: np.ndarray
    z_plus: np.ndarray
    impulse: np.ndarray
    step_length: float
    duration: float
    energy_lost: float


@dataclass(frozen=True, eq=False)
class Events:
    """The impacts of a run, ``k`` of them.

    Attributes
    ----------
    t : (k,) array
        Impact times, s.
    x_minus, x_plus : (2 nq, k) arrays
        Robot states just before and just after each impact (the latter
        relabelled: the new stance leg is ``feet[0]``'s).
    z_plus : (nz, k) array
        Controller states after each impact (after the controller's reset).
    impulse : (2, k) array
        Impulse on the new stance foot, N s.
    step_length : (k,) array
        Distance between the feet along the ground at touchdown, m.
    duration : (k,) array
        Time since the previous impact (the start of the run for the first), s.
    speed : (k,) array
        ``step_length / duration``, m/s.
    energy_lost : (k,) array
        Kinetic energy lost at the impact, J.
    """

    t: np.ndarray
    x_minus: np.ndarray
    x_plus: np.ndarray
    z_plus: np.ndarray
    impulse: np.ndarray
    step_length: np.ndarray
    duration: np.ndarray
    speed: np.ndarray
    energy_lost: np.ndarray

    @classmethod
    def empty(cls, nx: int, nz: int) -> Events:
        """No impacts, for ``nx`` robot and ``nz`` controller states."""
        return cls(
            t=np.zeros(0),
            x_minus=np.zeros((nx, 0)),
            x_plus=np.zeros((nx, 0)),
            z_plus=np.zeros((nz, 0)),
            impulse=np.zeros((2, 0)),
            step_length=np.zeros(0),
            duration=np.zeros(0),
            speed=np.zeros(0),
            energy_lost=np.zeros(0),
        )

    @classmethod
    def from_records(cls, records: list[ImpactRecord], nx: int, nz: int) -> Events:
        """Stack the simulator's impact records."""
        if not records:
            return cls.empty(nx, nz)
        step_length = np.array([r.step_length for r in records])
        duration = np.array([r.duration for r in records])
        return cls(
            t=np.array([r.t for r in records]),
            x_minus=np.stack([r.x_minus for r in records], axis=1),
            x_plus=np.stack([r.x_plus for r in records], axis=1),
            z_plus=np.stack([r.z_plus for r in records], axis=1),
            impulse=np.stack([r.impulse for r in records], axis=1),
            step_length=step_length,
            duration=duration,
            speed=step_length / duration,
            energy_lost=np.array([r.energy_lost for r in records]),
        )

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], where: str = "events") -> Events:
        """From a mapping with every field (a stored result's ``events`` group)."""
        missing = [k for k in EVENT_FIELDS if k not in data]
        if missing:
            raise ValueError(f"{where}: missing {', '.join(missing)}")
        return cls(**{k: np.asarray(data[k]) for k in EVENT_FIELDS})

    @property
    def n(self) -> int:
        """Number of impacts."""
        return int(np.asarray(self.t).size)

    # ------------------------------------------------------ mapping view
    def __getitem__(self, key: str) -> np.ndarray:
        if key not in EVENT_FIELDS:
            raise KeyError(key)
        return getattr(self, key)

    def get(self, key: str, default: Any = None) -> Any:
        return getattr(self, key) if key in EVENT_FIELDS else default

    def keys(self) -> tuple[str, ...]:
        return EVENT_FIELDS

    def values(self) -> list[np.ndarray]:
        return [getattr(self, k) for k in EVENT_FIELDS]

    def items(self) -> list[tuple[str, np.ndarray]]:
        return [(k, getattr(self, k)) for k in EVENT_FIELDS]

    def __iter__(self) -> Iterator[str]:
        return iter(EVENT_FIELDS)

    def __len__(self) -> int:
        return len(EVENT_FIELDS)

    def __contains__(self, key: object) -> bool:
        return key in EVENT_FIELDS


EVENT_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(Events))


@dataclass
class DomainRecord:
    """One visit of a contact domain, as the simulator records it (see :class:`DomainEvents`)."""

    index: int
    t: float
    anchor: np.ndarray
    impulse: np.ndarray
    duration: float = 0.0
    force: np.ndarray | None = None
    exit: str = ""
    planned: bool = True


@dataclass(frozen=True, eq=False)
class DomainEvents:
    """The contact domains a hybrid gait's run went through, ``k`` visits in time order.

    Attributes
    ----------
    names : tuple of str
        The names of the modes (:attr:`gaitopt.sim.domains.Cycle.modes`), by index.
    contacts : tuple of str
        The watched contact points: the rows of ``impulse`` and ``force`` are
        ``(t, n)`` for each of them in this order.
    domain : (k,) int array
        The mode of each visit (an index into ``names``).
    t : (k,) array
        When the visit began, s.
    duration : (k,) array
        How long it lasted, s (the last one: until the run ended).
    anchor : (2, k) array
        The world position of the anchor (the domain's first contact) during
        the visit, m (the run starts with the anchor at the origin).
    impulse : (2 n_c, k) array
        The impulse of the reset that began the visit on each contact, ``(t, n)``,
        N s, in the contacts' names at the impact (before a relabelling);
        zeros for a release and the run's start.
    force : (2 n_c, k) array
        The contact wrench just before the visit ended, ``(t, n)`` per contact,
        N (zeros off the ground; the last visit: at the run's last sample).
    exit : tuple of str
        What ended each visit: ``"liftoff <contact>"``, ``"touchdown
        <contact>"``, or ``""`` (the run ended).
    planned : (k,) bool array
        Whether the switch that ended the visit is the hybrid gait's planned one
        (False: the foot rolled or struck where the cycle did not say).
    """

    names: tuple[str, ...]
    contacts: tuple[str, ...]
    domain: np.ndarray
    t: np.ndarray
    duration: np.ndarray
    anchor: np.ndarray
    impulse: np.ndarray
    force: np.ndarray
    exit: tuple[str, ...]
    planned: np.ndarray

    @property
    def n(self) -> int:
        """Number of visits."""
        return int(np.asarray(self.t).size)

    @property
    def name(self) -> tuple[str, ...]:
        """The name of each visit's domain."""
        return tuple(self.names[int(i)] for i in self.domain)

    @classmethod
    def from_records(
        cls, records: list[DomainRecord], names: tuple[str, ...], contacts: tuple[str, ...]
    ) -> DomainEvents:
        """Stack the simulator's records."""
        nc = 2 * len(contacts)
        zeros = np.zeros(nc)
        return cls(
            names=tuple(names),
            contacts=tuple(contacts),
            domain=np.array([r.index for r in records], int),
            t=np.array([r.t for r in records], float),
            duration=np.array([r.duration for r in records], float),
            anchor=np.array([r.anchor for r in records], float).reshape(-1, 2).T,
            impulse=np.array([r.impulse for r in records], float).reshape(-1, nc).T,
            force=np.array([zeros if r.force is None else r.force for r in records], float)
            .reshape(-1, nc)
            .T,
            exit=tuple(r.exit for r in records),
            planned=np.array([r.planned for r in records], bool),
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain data (lists), for JSON."""
        return {
            "names": list(self.names),
            "contacts": list(self.contacts),
            "domain": self.domain.tolist(),
            "t": self.t.tolist(),
            "duration": self.duration.tolist(),
            "anchor": self.anchor.tolist(),
            "impulse": self.impulse.tolist(),
            "force": self.force.tolist(),
            "exit": list(self.exit),
            "planned": self.planned.tolist(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "domains") -> DomainEvents:
        """From :meth:`to_dict`'s data (a stored result's), checked."""
        if not isinstance(data, Mapping):
            raise ValueError(f"{where}: must be an object, got {type(data).__name__}")
        keys = ("names", "contacts", "domain", "t", "duration", "anchor", "impulse", "force")
        missing = [k for k in (*keys, "exit", "planned") if k not in data]
        if missing:
            raise ValueError(f"{where}: missing {', '.join(missing)}")
        names, contacts, exits = data["names"], data["contacts"], data["exit"]
        for key, v in (("names", names), ("contacts", contacts), ("exit", exits)):
            if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
                raise ValueError(f"{where}.{key}: must be a list of strings")
        try:
            arrays = {k: np.asarray(data[k], float) for k in keys[2:]}
            planned = np.asarray(data["planned"], bool)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: the arrays must hold numbers") from None
        k = arrays["t"].size
        nc = 2 * len(contacts)
        shapes = {
            "domain": (k,),
            "duration": (k,),
            "anchor": (2, k),
            "impulse": (nc, k),
            "force": (nc, k),
        }
        for key, shape in shapes.items():
            a = arrays[key]
            if k == 0:
                arrays[key] = a.reshape(shape)
            elif a.shape != shape:
                raise ValueError(f"{where}.{key}: has shape {a.shape}, expected {shape}")
        if len(exits) != k or planned.shape != (k,):
            raise ValueError(f"{where}: exit and planned need {k} entries")
        dom = arrays["domain"]
        if k and (np.any(dom < 0) or np.any(dom >= len(names)) or np.any(dom != np.round(dom))):
            raise ValueError(f"{where}.domain: must be indices into names")
        return cls(
            names=tuple(names),
            contacts=tuple(contacts),
            domain=dom.astype(int),
            t=arrays["t"],
            duration=arrays["duration"],
            anchor=arrays["anchor"],
            impulse=arrays["impulse"],
            force=arrays["force"],
            exit=tuple(exits),
            planned=planned,
        )
