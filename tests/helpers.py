"""Helpers shared by the test modules (plain functions; the fixtures are in conftest.py).

Importable as ``from helpers import arr`` because pytest puts this folder on
``sys.path`` (its default ``prepend`` import mode: ``tests/`` has no
``__init__.py``, so each test module's folder is its import root).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

import gaitopt
from gaitopt import problems
from gaitopt.problems import seven_link

__all__ = [
    "CYCLE_BASE",
    "FLAT",
    "SEVEN_LINK_JOINT_LIMITS",
    "arr",
    "check_demo_outputs",
    "cli_ok",
    "cli_refused",
    "domain_steps",
    "flat_compass_gait",
    "free_five_link",
    "made_up_heel_toe",
    "random_states",
    "seven_link_cycle",
    "seven_link_heel_toe",
    "sole_limits",
    "two_point_foot_steps",
    "write_v1_library",
]


def random_states(
    model: gaitopt.BipedModel, n: int, seed: int = 0, q_span: float = 0.6, dq_span: float = 2.0
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` random ``(q, dq)`` pairs, uniform in ``[-q_span, q_span]`` rad and
    ``[-dq_span, dq_span]`` rad/s (reproducible by ``seed``)."""
    rng = np.random.default_rng(seed)
    return [
        (rng.uniform(-q_span, q_span, model.nq), rng.uniform(-dq_span, dq_span, model.nq))
        for _ in range(n)
    ]


def arr(x: Any) -> np.ndarray:
    """A CasADi DM (or anything array-like) as a squeezed float array."""
    return np.asarray(x, dtype=float).squeeze()


def cli_ok(capsys: Any, argv: list[str]) -> str:
    """Run the command line ``gaitopt <argv>`` (``capsys``: pytest's fixture), assert it
    exits 0 and return its standard output."""
    from gaitopt.apps.cli import main

    assert main(argv) == 0, capsys.readouterr().err
    return capsys.readouterr().out


def cli_refused(capsys: Any, argv: list[str], *needles: str) -> str:
    """Run ``gaitopt <argv>``, assert it is refused as a user error (exit 2, one line
    ``gaitopt: error: ...`` on standard error holding each of ``needles``, no
    traceback, nothing on standard output) and return that line."""
    from gaitopt.apps.cli import main

    assert main(argv) == 2
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gaitopt: error: "), cap.err
    assert "Traceback" not in cap.err and cap.out == ""
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def process_group(pgid: int) -> list[int]:
    """Live processes of a process group, from /proc."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
            except OSError:
                continue
            fields = stat[stat.rindex(")") + 2 :].split()
            if fields[0] not in ("Z", "X") and int(fields[2]) == pgid:
                out.append(int(d))
    return out


def check_demo_outputs(out: Path, text: str) -> None:
    """Assert what ``gaitopt demo --quick`` promises: its five stages in ``text`` (what
    it printed), every figure, the animation, the summary tables (two configurations x
    scenarios A, B (+30 %), C x five controllers), the gait and the speed change's
    per-step table, plot, animation and five-gait library in the folder ``out``."""
    from PIL import Image

    from gaitopt.apps.demo import FIGURES

    for stage in ("[1/5]", "[2/5]", "[3/5]", "[4/5]", "[5/5]"):
        assert stage in text
    for name in FIGURES:
        with Image.open(out / f"{name}.png") as im:
            assert im.format == "PNG"
    with Image.open(out / "walk.gif") as im:
        assert im.n_frames > 10
    csv = (out / "summary.csv").read_text().splitlines()
    assert len(csv) == 1 + 2 * 3 * 5
    assert {line.split(",")[0] for line in csv[1:]} == {"as published", "tuned"}
    md = (out / "summary.md").read_text()
    assert "adaptive-smc+rnn" in md and "Tuned gains" in md
    gait = gaitopt.load_gait(out / "gait.h5")
    assert gait.success
    assert "stable" in text and "adaptive-smc+rnn" in text
    md = (out / "speed_change.md").read_text()
    assert md.splitlines()[0].startswith("| step |") and md.split("\n\n")[0] in text
    assert "steps to within 5%" in md and "run: max_steps" in md
    with Image.open(out / "speed_profile.png") as im:
        assert im.format == "PNG"
    with Image.open(out / "speed_change.gif") as im:
        assert im.n_frames > 10
    assert len(gaitopt.GaitLibrary(out / "speed_library")) == 5


def free_five_link(**changes: Any) -> tuple[Any, gaitopt.GaitSpec]:
    """The five_link robot and its free-trajectory problem: the default gait without
    its virtual constraints and mid-step clearance (the default before they were
    added), for the tests of free trajectories."""
    return problems.default_problem("five_link", hzd=None, mid_step_clearance=None, **changes)


def flat_compass_gait(**changes: Any) -> tuple[Any, gaitopt.GaitSpec]:
    """The hip-actuated compass gait on flat ground with a 0.5 m step (its default
    problem before the default moved to the passive gait's slope and step)."""
    robot = problems.get("compass_gait", actuated=True, slope=0.0)
    return robot, problems.default_gait("compass_gait", step_length=0.5, **changes)


#: The joint ranges of seven_link's walkable cycles, rad: knees without hyperextension,
#: ankles within 0.4 rad.
SEVEN_LINK_JOINT_LIMITS = seven_link.JOINT_LIMITS


#: The bounds the seven_link cycle tests were measured on (those of seven_link's earlier
#: pivot-gait default, not of its flat-foot default with margins): the tests' numbers
#: (durations, fixed points, iterations) are of these problems.
CYCLE_BASE: dict[str, Any] = {
    "speed": 1.0,
    "duration_bounds": (0.2, 2.0),
    "torque_limit": 250.0,
    "velocity_limit": 10.0,
    "joint_limits": {"stance_knee": (0.0, 2.5), "swing_knee": (0.0, 2.5)},
    "intervals": 16,
}


def seven_link_cycle(
    kind: str,
    *,
    walkable: bool = True,
    hybrid_options: dict[str, Any] | None = None,
    model: gaitopt.BipedModel | None = None,
    **changes: Any,
) -> tuple[gaitopt.BipedModel, gaitopt.GaitSpec]:
    """seven_link and a gait problem over its cycle ``HybridGait.<kind>(robot,
    **hybrid_options)`` (``"flat_foot"``, ``"heel_toe"``): the default gait without its
    virtual constraints, mid-step clearance and step length, with :data:`CYCLE_BASE`'s
    bounds; ``walkable`` adds the
    bounds of the cycles the tests solve (0.4 m/s, the duration in [0.6, 1.2] s, rates
    within 3 rad/s, :data:`SEVEN_LINK_JOINT_LIMITS`); ``changes`` override any field.
    ``model``: seven_link's model when the caller has it (the session fixture
    ``seven``), else built. Returns ``(model, spec)``."""
    from gaitopt.hybrid import HybridGait

    robot = problems.get("seven_link")
    fields: dict[str, Any] = {
        "hzd": None,
        "mid_step_clearance": None,
        "step_length": None,
        "hybrid": getattr(HybridGait, kind)(robot, **(hybrid_options or {})),
        **CYCLE_BASE,
    }
    if walkable:
        fields.update(
            speed=0.4,
            duration_bounds=(0.6, 1.2),
            velocity_limit=3.0,
            joint_limits=SEVEN_LINK_JOINT_LIMITS,
        )
    fields.update(changes)
    if model is None:
        model = gaitopt.build_model(robot)
    return model, problems.default_gait("seven_link", **fields)


def seven_link_heel_toe() -> tuple[gaitopt.BipedModel, gaitopt.GaitSpec]:
    """seven_link's walkable heel-toe cycle (flat, toe, heel) on meshes of 12, 8 and 6
    intervals, each domain with a least duration (0.2, 0.1 and 0.05 s), Ipopt allowed
    1000 iterations: ``(model, spec)``."""
    import dataclasses

    model, spec = seven_link_cycle(
        "heel_toe",
        intervals=12,
        domain_intervals=(12, 8, 6),
        domain_durations=((0.2, 1.0), (0.1, 1.0), (0.05, 0.5)),
    )
    return model, spec.replace(solver=dataclasses.replace(spec.solver, max_iter=1000))


def made_up_heel_toe(seed: int) -> tuple[gaitopt.BipedModel, gaitopt.GaitSpec, list[Any]]:
    """A heel-toe cycle of made-up numbers (no solve): seven_link, its heel-toe problem
    on meshes of 4, 3 and 2 intervals, and one ``gaitopt.optim.cycle.Segment`` a domain
    (flat, toe, heel; 0.3, 0.5 and 0.1 s long), its states, accelerations, inputs and
    contact forces drawn from ``numpy.random.default_rng(seed)``:
    ``(model, spec, segments)``."""
    from gaitopt.optim.cycle import Segment

    model, spec = seven_link_cycle(
        "heel_toe", walkable=False, intervals=4, domain_intervals=(4, 3, 2)
    )
    assert spec.hybrid is not None
    rng = np.random.default_rng(seed)
    segments = []
    for dom, N, T in zip(spec.hybrid.domains, (4, 3, 2), (0.3, 0.5, 0.1), strict=True):
        n = 2 * N + 1
        q, dq, ddq = (0.1 * rng.standard_normal((model.nq, n)) for _ in range(3))
        lam = rng.standard_normal((model.domain(dom.contacts).n_rows, n))
        t = np.linspace(0.0, T, n)
        u = rng.standard_normal((model.nu, n))
        segments.append(Segment(dom.name, dom.contacts, T, t, q, dq, ddq, t, u, lam, ddq, N))
    return model, spec, segments


def two_point_foot_steps(
    spec: gaitopt.GaitSpec, intervals: tuple[int, int], robot: Any
) -> gaitopt.GaitSpec:
    """Two point-foot steps ``a``, ``b`` of ``spec`` as one cycle (each ended by the swing
    foot's touch-down, an impact and the relabelling), on meshes of ``intervals``, of
    twice the step and the duration."""
    from gaitopt.hybrid import Domain, Guard, HybridGait, Reset

    steps = tuple(
        Domain(name, (robot.feet[0].name,), clearance=spec.min_clearance) for name in "ab"
    )
    cycle = HybridGait(
        steps,
        (Guard.touchdown(robot.feet[1].name),) * 2,
        (Reset("impact", relabel=True),) * 2,
    )
    lo, hi = spec.duration_bounds
    assert spec.step_length is not None
    return spec.replace(
        hybrid=cycle,
        domain_intervals=intervals,
        step_length=2 * spec.step_length,
        duration_bounds=(2 * lo, 2 * hi),
    )


#: The root attributes of a version-1 library file, in the order it wrote them.
V1_HEADER = (
    "format",
    "version",
    "gaitopt_version",
    "model_hash",
    "robot_json",
    "spec_json",
    "grid_json",
    "stability",
    "created",
)


def write_v1_library(v2_path: str | os.PathLike[str], out_path: str | os.PathLike[str]) -> Path:
    """Write the version-2 library folder ``v2_path`` as a version-1 library file
    ``out_path`` (one HDF5 file, the schema of :mod:`gaitopt.library.store_v1`):
    the root attributes from the index's header (``version = 1``) and every stored
    point's group copied unchanged from its shard under ``/gaits``."""
    import json
    import sqlite3

    import h5py

    from gaitopt._util.h5io import open_h5, write_attrs

    src, out = Path(v2_path), Path(out_path)
    db = sqlite3.connect((src / "index.sqlite").absolute().as_uri() + "?mode=ro", uri=True)
    try:
        header = dict(db.execute("SELECT name, value FROM header").fetchall())
        rows = db.execute("SELECT key, shard, point_index FROM entries").fetchall()
    finally:
        db.close()
    attrs: dict[str, Any] = {k: header[k] for k in V1_HEADER}
    attrs["version"] = 1
    rows.sort(key=lambda r: (json.loads(r[2]), r[0]))
    with open_h5(out, "w") as fh:
        write_attrs(fh, attrs)
        gaits = fh.create_group("gaits")
        for key, shard, _ in rows:
            with h5py.File(src / "shards" / shard, "r") as sh:
                sh.copy(sh["gaits"][key], gaits, name=key)
    return out


#: A flat foot's contacts (the stance heel and toe of seven_link).
FLAT = ("st_heel", "st_toe")


def domain_steps(sim: Any) -> list[list[int]]:
    """The domain visits of each complete step of a hybrid run (a step ends at a
    relabelling, i.e. at the visits that begin at an impact time in ``sim.events``)."""
    d = sim.domains
    ends = list(np.asarray(sim.events["t"], float))
    out, cur = [], []
    for k in range(d.t.size):
        if ends and d.t[k] >= ends[0] - 1e-12 and cur:
            out.append(cur)
            cur = []
            ends.pop(0)
        cur.append(k)
    return out


def sole_limits(
    model: Any, sim: Any, friction: float, domain: str = "flat"
) -> tuple[float, float, float]:
    """Over every sample of a hybrid run in the flat-foot ``domain`` (on :data:`FLAT`):
    the least CoP margin inside the sole (m), the least normal force (N), the largest
    friction use ``|f_t| / (mu f_n)``."""
    d = sim.domains
    w = d.contacts
    cf, dom = sim.signals["contact_force"], sim.signals["domain"]
    k = np.flatnonzero(dom == d.names.index(domain))
    f = np.vstack([cf[2 * w.index(c) : 2 * w.index(c) + 2, k] for c in FLAT])
    out = model.domain(FLAT).functions["cop"].map(k.size)(q=sim.q[:, k], force=f)
    c, lo, hi = (np.asarray(out[n]).ravel() for n in ("cop", "lower", "upper"))
    margin = float(np.min(np.minimum(c - lo, hi - c)))
    least = float(np.min(np.minimum(f[1], f[3])))
    use = float(np.max(np.abs(f[0] + f[2]) / (friction * (f[1] + f[3]))))
    return margin, least, use
