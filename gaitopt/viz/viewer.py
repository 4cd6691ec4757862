"""A gait library in the browser: one self-contained HTML file.

>>> from gaitopt.viz.viewer import write_viewer
>>> write_viewer("lib", "lib.html")                 # doctest: +SKIP
>>> # or: gaitopt library view lib --out lib.html

The page needs no server and fetches nothing: its script and style are
inlined, the figures are SVG drawn by a few hundred lines of plain JavaScript
(no plotting library), and the library's data is one JSON blob in a
``<script type="application/json">`` element. It shows

* a slider per grid axis (and a table of every grid point) selecting a point;
  failed points, points whose solve produced no gait and points not generated
  yet are marked, with their status and message;
* the stick figure walking the selected gait: the link end points of one step,
  computed here by :func:`gaitopt.viz.animation.frames`, repeated with the
  stance foot advanced by the step (the swing foot's landing point), so the
  page only draws lines; a robot with contact points (heel, toe) also has its
  soles' polygons (the link's proximal joint, then its contacts heel to toe:
  ``animation.soles``, one ``{link, contacts, points}`` per link, ``link`` the
  index in ``links``, ``points`` per frame in figure units), drawn filled;
* the gait's joint angles (absolute link angles, by link name) and torques (by
  actuated joint name) against time, with a cursor at the animation's time;
* the gait's metrics (cost, cost of transport, speed, step length, peak
  torque, ...) and, where the library stored it, its stability (status, the
  eigenvalue moduli, stable or not).

**Sizes.** Each trajectory is downsampled to at most :data:`MAX_SAMPLES`
samples (evenly spaced sample indices, the first and the last kept; a gait of
the default 20 intervals has 41 samples and is kept whole) and rounded:
times and angles to :data:`DECIMALS_STATE` decimals (0.1 ms, 0.1 mrad),
torques to :data:`DECIMALS_TORQUE` (1 mN m); the torques' times are left out
where they are the states' times. The animation has :data:`ANIMATION_FPS`
frames per second of gait time, at most :data:`MAX_FRAMES` per step, its link
end points integers of :data:`FIGURE_UNIT` (1 mm: a fifth of a pixel at the
page's scale). Metrics and stability are stored unrounded. A compass-gait
point takes about 3 kB, so a 1000-point library makes a page of about 3 MB.

**Safety.** Every string from the library (robot and link names, messages)
is data: the JSON has ``<``, ``>``, ``&`` and U+2028/U+2029 escaped
(``\\u003c`` ...), so no string can close the script element, and the page's
script inserts text with ``textContent`` only. Non-finite numbers are
``null``.
"""

from __future__ import annotations

import html
import json
import math
import os
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .._util.atomic import check_writable, write_text
from .._util.text import valid_unicode as _text
from ..optim.gait import METRIC_UNITS

__all__ = [
    "ANIMATION_FPS",
    "DECIMALS_STATE",
    "DECIMALS_TORQUE",
    "FIGURE_UNIT",
    "MAX_FRAMES",
    "MAX_SAMPLES",
    "downsample_index",
    "library_data",
    "library_html",
    "write_viewer",
]

#: At most this many samples per trajectory in the page.
MAX_SAMPLES = 200
#: Decimals kept of times (s), angles (rad) and positions (m).
DECIMALS_STATE = 4
#: Decimals kept of torques (N m).
DECIMALS_TORQUE = 3
#: Animation frames per second of gait time ...
ANIMATION_FPS = 25.0
#: ... and at most this many per step.
MAX_FRAMES = 50
#: The animation's link end points are integers in units of this length (1 mm).
FIGURE_UNIT = 1e-3

#: Metrics listed first in the page's table (the others follow by name).
_FIRST_METRICS = (
    "cost",
    "cost_of_transport",
    "speed",
    "step_length",
    "duration",
    "peak_torque",
    "min_clearance",
    "mid_step_height",
    "impact_energy_loss",
    "min_normal_force",
    "max_friction_ratio",
    "periodicity_residual",
    "iterations",
    "elapsed",
)

#: Units of the metrics the page shows.
_UNITS = {**METRIC_UNITS, "elapsed": "s"}

_TEMPLATE = "viewer.html"
_DATA_MARK = "/*GAITOPT_DATA*/"
_TITLE_MARK = "<!--GAITOPT_TITLE-->"


def downsample_index(n: int, max_samples: int | None = None) -> np.ndarray:
    """The sample indices kept of a trajectory of ``n`` samples: all of them when
    ``n <= max_samples`` (default :data:`MAX_SAMPLES`), else ``max_samples``
    evenly spaced ones (the first and the last among them)."""
    if max_samples is None:
        max_samples = MAX_SAMPLES
    if n <= max_samples:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, max_samples)).astype(np.int64))


def _clean(value: Any) -> Any:
    """``value`` as JSON-ready Python: numpy scalars and arrays as numbers and lists,
    non-finite numbers as ``None``."""
    if isinstance(value, dict):
        return {_text(str(k)): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if value is None:
        return value
    return _text(value if isinstance(value, str) else str(value))


def _rounded(a: Any, decimals: int) -> list[Any]:
    return _clean(np.round(np.asarray(a, float), decimals))  # type: ignore[no-any-return]


def _metrics(row: dict[str, Any]) -> list[list[Any]]:
    """The metrics table of one point: ``[name, value, unit]`` rows."""
    values: dict[str, Any] = {
        "cost": row.get("cost"),
        "iterations": row.get("iterations"),
        "elapsed": row.get("elapsed"),
    }
    for k, v in (row.get("metrics") or {}).items():
        if not k.startswith("stability_"):  # shown in the stability table
            values[k] = v
    names = [m for m in _FIRST_METRICS if m in values]
    names += sorted(k for k in values if k not in names)
    return [[n, _clean(values[n]), _UNITS.get(n, "")] for n in names]


def _stability(lib: Any, key: str, row: dict[str, Any]) -> dict[str, Any] | None:
    if row.get("stability") is None:
        return None
    st = lib.stability(key)
    if st is None:
        return None
    eig = np.asarray(st.pop("eigenvalues", np.zeros(0)), complex).ravel()
    out = _clean(st)
    out["eigenvalues_abs"] = _clean(np.abs(eig))
    out["eigenvalues_re"] = _clean(eig.real)
    out["eigenvalues_im"] = _clean(eig.imag)
    return out  # type: ignore[no-any-return]


def _trajectories(gait: Any) -> dict[str, Any]:
    t, t_u = np.asarray(gait.t, float), np.asarray(gait.t_u, float)
    i = downsample_index(t.size)
    j = downsample_index(t_u.size)
    out = {
        "t": _rounded(t[i], DECIMALS_STATE),
        "q": _rounded(np.asarray(gait.q, float)[:, i], DECIMALS_STATE),
        # Omitted where the torques share the states' times (the page then uses t).
        "t_u": None if np.array_equal(t, t_u) else _rounded(t_u[j], DECIMALS_STATE),
        "u": _rounded(np.asarray(gait.u, float).reshape(-1, t_u.size)[:, j], DECIMALS_TORQUE),
    }
    return out


def _animation(gait: Any, model: Any) -> dict[str, Any] | None:
    """The stick figure's frames of one step, or None where the gait's states are not
    finite (a solve that diverged: its plots show the finite samples)."""
    from .animation import frames

    if not (np.all(np.isfinite(gait.q)) and np.all(np.isfinite(gait.x_minus))):
        return None
    duration = float(gait.t[-1] - gait.t[0])
    fps = min(ANIMATION_FPS, MAX_FRAMES / duration) if duration > 0 else ANIMATION_FPS
    f = frames(gait, model, fps=fps)
    segs = np.asarray(f["segments"], float)  # (frames, links, 2, 2)
    # Where the swing foot lands (the next step's stance foot), as the plots' world frame.
    nq = np.asarray(gait.q).shape[0]
    landed = np.asarray(model.functions["points"](np.asarray(gait.x_minus)[:nq])[1]).ravel()
    t = np.asarray(f["t"], float)
    out = {
        "dt": float(t[1] - t[0]) if t.size > 1 else 0.0,
        "unit": FIGURE_UNIT,
        "segments": _figure_units(segs.reshape(segs.shape[0], -1)),
        "advance": _figure_units(landed[:2]),
        "slope": _clean(float(gait.robot.slope)),
    }
    if f["soles"]:  # a robot with contact points (point feet: no key, the page unchanged)
        out["soles"] = [
            {
                "link": f["names"].index(sole["link"]),
                "contacts": list(sole["contacts"]),
                "points": _figure_units(sole["points"].reshape(t.size, -1)),
            }
            for sole in f["soles"]
        ]
    return out


def _figure_units(a: np.ndarray) -> list[Any]:
    """Positions (m) as integers of :data:`FIGURE_UNIT` (a third of the JSON's floats)."""
    return np.round(np.asarray(a, float) / FIGURE_UNIT).astype(np.int64).tolist()  # type: ignore[no-any-return]


def library_data(lib: Any) -> dict[str, Any]:
    """What the page shows of a library, as JSON-ready data (see the module docstring).

    Parameters
    ----------
    lib : GaitLibrary or path-like
        The library (a folder, or a version-1 file).

    Raises
    ------
    ValueError
        Not a library, a damaged one, or one with no stored point.
    """
    from ..library import GaitLibrary
    from ..library.grid import AXES
    from ..model.biped import build_model
    from .animation import link_roles

    if not isinstance(lib, GaitLibrary):
        lib = GaitLibrary(lib)
    entries = dict(lib.entries.items())
    if not entries:
        raise ValueError(f"{lib.path}: an empty library (no point stored yet); nothing to view")
    model = build_model(lib.robot)
    robot = lib.robot
    stored_by_index = {tuple(r["index"]): (k, r) for k, r in entries.items()}
    points = []
    for gp in lib.grid.points():
        found = stored_by_index.get(tuple(gp.index))
        point: dict[str, Any] = {
            "key": gp.key,
            "index": list(gp.index),
            "point": _clean(gp.as_dict()),
        }
        if found is None:
            point.update(
                entry_status="missing",
                status="not generated",
                message="this point has not been generated yet (resume the library to solve it)",
                gait=None,
            )
            points.append(point)
            continue
        key, row = found
        point.update(
            key=key,
            entry_status=str(row["entry_status"]),
            status=str(row.get("status", "")),
            message=str(row.get("message") or row.get("entry_message") or ""),
            success=bool(row.get("success", False)),
            metrics=_metrics(row),
            stability=_stability(lib, key, row),
            gait=None,
        )
        if row["entry_status"] != "error":
            try:
                gait = lib.gait(key)
            except ValueError as exc:
                point["gait_error"] = str(exc)
            else:
                point["gait"] = _trajectories(gait)
                point["animation"] = _animation(gait, model)
        points.append(point)
    first = next(
        (i for i, p in enumerate(points) if p["entry_status"] == "solved"),
        next((i for i, p in enumerate(points) if p.get("gait") is not None), 0),
    )
    links = [lk.name for lk in robot.links]
    return _clean(
        {
            "format": "gaitopt.viewer",
            "version": 1,
            "library": {
                "name": lib.path.name,
                "robot": robot.name,
                "version": lib.version,
                "created": lib.created,
                "stability_controller": lib.stability_controller,
                "model_hash": lib.model_hash,
                "stored": len(entries),
                "solved": len(lib),
                "grid_points": len(lib.grid),
            },
            "axes": [
                {"name": n, "unit": AXES[n][2] if n in AXES else "", "values": _clean(list(v))}
                for n, v in lib.grid.axes.items()
            ],
            "links": links,
            "roles": link_roles(robot),
            "inputs": list(model.input_names),
            "first": first,
            "points": points,
            "rounding": {"state": DECIMALS_STATE, "torque": DECIMALS_TORQUE},
        }
    )


def _json_for_script(data: Any) -> str:
    """``data`` as JSON that is safe inside ``<script type="application/json">``:
    ``<``, ``>`` and ``&`` (only ever inside strings) and U+2028/U+2029 escaped."""
    text = json.dumps(data, ensure_ascii=True, allow_nan=False, separators=(",", ":"))
    return (
        text.replace("<", "\\u003c")
        .replace(">", "\\u003e")
        .replace("&", "\\u0026")
        .replace("\u2028", "\\u2028")
        .replace("\u2029", "\\u2029")
    )


def render(data: dict[str, Any]) -> str:
    """The page of :func:`library_data`'s ``data``."""
    source = resources.files("gaitopt.viz").joinpath("data").joinpath(_TEMPLATE)
    template = source.read_text("utf-8")
    title = html.escape(f"gaitopt library: {data['library']['robot']} ({data['library']['name']})")
    return template.replace(_TITLE_MARK, title, 1).replace(_DATA_MARK, _json_for_script(data), 1)


def library_html(lib: Any) -> str:
    """The viewer page of a library (a :class:`~gaitopt.library.GaitLibrary` or its
    path), as one self-contained HTML document."""
    return render(library_data(lib))


def write_viewer(lib_or_path: Any, out: str | os.PathLike[str], *, overwrite: bool = False) -> Path:
    """Write the viewer page of a library to ``out`` (atomically, with the umask's
    permissions) and return its path.

    Raises
    ------
    FileExistsError
        ``out`` exists and ``overwrite`` is False.
    OSError
        ``out`` cannot be written.
    ValueError
        Not a library, a damaged or an empty one.
    """
    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out}: exists; pass overwrite=True to replace it")
    check_writable(out)
    page = library_html(lib_or_path)
    return write_text(out, page)
