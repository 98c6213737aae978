"""Runs as a Rerun recording (``.rrd``) to scrub through: map on the left, time series on the right.

Everything is logged on one timeline: ``bag_time`` (the recording's clock, an
absolute timestamp) when the recording knows a calendar start time, and
``time_s`` (seconds from the start) otherwise — also for sim-time stamps near
the epoch, which would read as 1970-01-01, whole columns at a time with ``send_columns``. Every
function takes an explicit :class:`rerun.RecordingStream`; nothing here
touches Rerun's global recording.

Entity tree (``<run>`` is the run's name: ``logged``, ``closure``, ``mpc-cbf`` …):

- ``map/reference`` and ``map/tube/{left,right}``: the reference path and the
  CBF tube boundaries (static line strips);
- ``map/<run>/path``: the run's whole trajectory (static line strip);
- ``map/<run>/vessel``: the pose over time (a transform: translation x, y and
  a rotation by ψ about the down axis), with ``hull`` (an oriented box of the
  hull's size), ``heading`` (an arrow along the surge axis) and ``thrusters``
  (four arrows at the thruster positions, length ∝ force) in its body frame;
- ``series/error/<run>``, ``series/cross_track/<run>``: position and signed
  cross-track error [m];
- ``series/thrust/<run>/f1`` … ``f4`` [N];
- ``series/disturbance/{X,Y,N}/{reconstructed,true}`` [N, N·m];
- ``map/north`` (an arrow pointing north, labelled N) and ``map/scale`` (a
  scale bar labelled with its length);
- ``geo/<run>/track`` and ``geo/<run>/fix``: where the recording has GPS fixes
  (a ``gps`` table with ``lat, lon``), the track (static) and the fix over time
  as ``GeoLineStrings`` / ``GeoPoints``, so Rerun's map view places the run
  on the globe.

The map is drawn in chart orientation, as the report's figures are: east to
the right, north up. The internal frame is x north, y east (DESIGN §2) and
Rerun's 2-D view has x right, y down, so a point (x, y) is logged at
(east, −north) = (y, −x) and a heading ψ (from north towards east) turns the
body frame by ψ − 90° in the view: a rotation, not a mirror, so hull,
thrusters, headings and turns read the right way round. The view opens on
the run's extent; ``map/north`` is an arrow pointing north and
``map/scale`` a bar of a round length. Colours and line widths come from
:mod:`fieldkit.viz.palette` (the figures' colours).

The recording is named after its source and carries the properties
``fieldkit`` (version, source, command), so the viewer says what it shows.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fieldkit.metrics import cross_track_error
from fieldkit.recording.recording import THRUST_COLUMNS, Recording
from fieldkit.viz.palette import REFERENCE, THRUSTER_COLORS, hex_to_rgb, run_style

if TYPE_CHECKING:
    import rerun as rr

__all__ = ["TIMELINE", "RELATIVE_TIMELINE", "timeline_name", "log_reference", "log_run", "log_disturbance", "log_fixes", "has_fixes", "blueprint", "write_rrd",
           "thruster_positions", "to_view", "map_bounds", "HULL_HALF_SIZE_M", "ARROW_M_PER_N"]

#: The timeline of a recording with a calendar start: timestamps of the recording's clock.
TIMELINE = "bag_time"
#: The timeline of a recording without a calendar start (sim time, simulations): seconds from its start.
RELATIVE_TIMELINE = "time_s"
#: Half length and half beam of the hull box (the paper's 0.90 × 0.45 m boat).
HULL_HALF_SIZE_M = (0.45, 0.225)
#: Length of a thrust arrow per newton.
ARROW_M_PER_N = 0.05
_THRUST_DIR = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])


def thruster_positions(a_d: float = 0.45, b_d: float = 0.90) -> np.ndarray:
    """Body-frame positions of f1 (left), f2 (right), f3 (anterior), f4 (rear), as the thrust matrix B implies.

    N = a_d/2 (f1 − f2) + b_d/2 (f3 − f4) with N = x F_y − y F_x: the surge
    thrusters sit at y = ∓a_d/2, the sway thrusters at x = ±b_d/2.
    """
    return np.array([[0.0, -a_d / 2], [0.0, a_d / 2], [b_d / 2, 0.0], [-b_d / 2, 0.0]])


#: Start times before this (1990-01-01) are sim time counted from the epoch, not a calendar date: such a
#: recording gets a relative timeline (seconds from its start) instead of a "1970-01-01" one.
CALENDAR_T0_NS = 631_152_000 * 10**9


def _times(t_s: np.ndarray, t0_ns: int) -> rr.TimeColumn:
    import rerun as rr

    if t0_ns >= CALENDAR_T0_NS:
        return rr.TimeColumn(TIMELINE, timestamp=(np.int64(t0_ns) + np.round(t_s * 1e9).astype(np.int64))
                             .astype("datetime64[ns]"))
    return rr.TimeColumn(RELATIVE_TIMELINE, duration=np.asarray(t_s, float))


def timeline_name(t0_ns: int) -> str:
    """The timeline a recording starting at ``t0_ns`` is logged on: ``bag_time`` (a calendar date) or ``time_s``."""
    return TIMELINE if t0_ns >= CALENDAR_T0_NS else RELATIVE_TIMELINE


def _scalars(stream: Any, path: str, t_s: np.ndarray, values: np.ndarray, t0_ns: int) -> None:
    import rerun as rr

    values = np.asarray(values, float)
    keep = np.isfinite(values)
    if keep.any():
        stream.send_columns(path, indexes=[_times(t_s[keep], t0_ns)], columns=rr.Scalars.columns(scalars=values[keep]))


def to_view(x: Any, y: Any) -> np.ndarray:
    """Internal (x north, y east) → Rerun 2-D view (east right, y down): ``(y, −x)`` as an (n, 2) array."""
    return np.c_[np.asarray(y, float), -np.asarray(x, float)]


def map_bounds(runs: Mapping[str, Recording], reference: Recording | None = None,
               pad_m: float = 1.0) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """The view's x (east) and y (−north) range holding every run's path and the reference, padded."""
    pts = []
    for rec in [*runs.values(), *([reference] if reference is not None else [])]:
        for role in ("state", "reference"):
            if rec.has(role):
                t = rec.table(role)
                pts.append(to_view(t["x"].to_numpy(float), t["y"].to_numpy(float)))
    if not pts:
        return None
    p = np.concatenate(pts)
    p = p[np.all(np.isfinite(p), axis=1)]
    if not len(p):
        return None
    lo, hi = p.min(axis=0) - pad_m, p.max(axis=0) + pad_m
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))


def _nice_length(span: float) -> float:
    """A round scale-bar length near a fifth of ``span`` (1, 2 or 5 × 10^k)."""
    target = max(span / 5.0, 1e-3)
    k = 10.0 ** np.floor(np.log10(target))
    return float(min((m * k for m in (1.0, 2.0, 5.0, 10.0)), key=lambda v: abs(v - target)))


def log_compass(stream: Any, bounds: tuple[tuple[float, float], tuple[float, float]]) -> None:
    """A north arrow and a scale bar in the top-right and bottom-right corners of ``bounds`` (static)."""
    import rerun as rr

    (x0, x1), (y0, y1) = bounds
    bar = _nice_length(x1 - x0)
    arrow = 0.12 * (y1 - y0)
    stream.log("map/north", rr.Arrows2D(origins=[(x1 - 0.06 * (x1 - x0), y0 + 0.04 * (y1 - y0) + arrow)],
                                        vectors=[(0.0, -arrow)], colors=[(40, 40, 40)], labels=["N"]), static=True)
    yb = y1 - 0.04 * (y1 - y0)
    stream.log("map/scale", rr.LineStrips2D([[(x1 - 0.06 * (x1 - x0) - bar, yb), (x1 - 0.06 * (x1 - x0), yb)]],
                                            colors=[(40, 40, 40)], radii=[0.02], labels=[f"{bar:g} m"]), static=True)


def log_reference(stream: Any, reference: Recording | Any, c: float | None = 0.2) -> None:
    """The reference path and, with ``c``, the tube boundaries at ±c along the path's normal (static)."""
    import rerun as rr

    ref = reference.table("reference") if isinstance(reference, Recording) else reference
    x, y = ref["x"].to_numpy(float), ref["y"].to_numpy(float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    stream.log("map/reference", rr.LineStrips2D([to_view(x, y)], colors=[REFERENCE.rgb], radii=[0.01],
                                                labels=["reference"]), static=True)
    if c and len(x) > 1:
        tx, ty = np.gradient(x), np.gradient(y)
        norm = np.hypot(tx, ty)
        norm[norm == 0] = 1.0
        nx, ny = -ty / norm, tx / norm  # +y side of a path along +x (the sign of the cross-track error)
        for name, s in (("left", -1.0), ("right", 1.0)):
            stream.log(f"map/tube/{name}", rr.LineStrips2D([to_view(x + s * c * nx, y + s * c * ny)],
                                                           colors=[(150, 150, 150)], radii=[0.005]), static=True)


def log_run(stream: Any, name: str, rec: Recording, *, t0_ns: int = 0,
            vessel: Mapping[str, float] | None = None) -> int:
    """Log one run: path, moving vessel with thrust arrows, error and thrust series. Returns its state rows.

    The run's colour and line width are :func:`~fieldkit.viz.palette.run_style` of ``name``.
    """
    import rerun as rr

    style = run_style(name)
    color = style.rgb
    st = rec.table("state")
    t = st.index.to_numpy(float)
    x, y, psi = (st[c].to_numpy(float) for c in ("x", "y", "psi"))
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(psi)
    base = f"map/{name}"
    stream.log(f"{base}/path", rr.LineStrips2D([to_view(x[ok], y[ok])], colors=[color],
                                               radii=[style.rerun_radius_m], labels=[name]), static=True)
    tt = t[ok]
    stream.send_columns(f"{base}/vessel", indexes=[_times(tt, t0_ns)], columns=rr.Transform3D.columns(
        translation=np.c_[to_view(x[ok], y[ok]), np.zeros(ok.sum())],
        rotation_axis_angle=[rr.RotationAxisAngle(axis=(0, 0, 1), radians=float(p) - np.pi / 2) for p in psi[ok]]))
    stream.log(f"{base}/vessel/hull", rr.Boxes2D(half_sizes=[HULL_HALF_SIZE_M], colors=[color], labels=[name]),
               static=True)
    stream.log(f"{base}/vessel/heading", rr.Arrows2D(origins=[(0.0, 0.0)], vectors=[(0.7, 0.0)], colors=[color]),
               static=True)
    geometry = dict(vessel or rec.meta.get("params") or {})
    pos = thruster_positions(float(geometry.get("a_d", 0.45)), float(geometry.get("b_d", 0.90)))
    if rec.has("thrust"):
        th = rec.table("thrust")
        tf = th.index.to_numpy(float)
        f = th[list(THRUST_COLUMNS)].to_numpy(float)
        fin = np.all(np.isfinite(f), axis=1)
        if fin.any():
            n = int(fin.sum())
            vectors = (f[fin, :, None] * _THRUST_DIR[None] * ARROW_M_PER_N).reshape(-1, 2)
            stream.send_columns(f"{base}/vessel/thrusters", indexes=[_times(tf[fin], t0_ns)],
                                columns=rr.Arrows2D.columns(vectors=vectors, origins=np.tile(pos, (n, 1)))
                                .partition([4] * n))
            stream.log(f"{base}/vessel/thrusters", rr.Arrows2D.from_fields(
                colors=[hex_to_rgb(c) for c in THRUSTER_COLORS], labels=list(THRUST_COLUMNS)), static=True)
        for i, col in enumerate(THRUST_COLUMNS):
            _scalars(stream, f"series/thrust/{name}/{col}", tf, f[:, i], t0_ns)
            stream.log(f"series/thrust/{name}/{col}", rr.SeriesLines.from_fields(
                colors=[hex_to_rgb(THRUSTER_COLORS[i])], names=[f"{name} {col}"]), static=True)
    if rec.has("reference"):
        ref = rec.table("reference")
        rx = np.interp(t, ref.index.to_numpy(float), ref["x"].to_numpy(float))
        ry = np.interp(t, ref.index.to_numpy(float), ref["y"].to_numpy(float))
        _scalars(stream, f"series/error/{name}", t, np.hypot(x - rx, y - ry), t0_ns)
        if ok.sum() > 0 and len(ref) > 1:
            xte = np.full(t.shape, np.nan)
            xte[ok] = cross_track_error(x[ok], y[ok], ref["x"], ref["y"])
            _scalars(stream, f"series/cross_track/{name}", t, xte, t0_ns)
        stream.log(f"series/error/{name}", rr.SeriesLines.from_fields(colors=[color], names=[name]), static=True)
        stream.log(f"series/cross_track/{name}", rr.SeriesLines.from_fields(colors=[color], names=[name]),
                   static=True)
    return int(ok.sum())


def has_fixes(rec: Recording) -> bool:
    """Whether ``rec`` holds GPS fixes (a ``gps`` table with finite ``lat, lon``)."""
    if not rec.has("gps") or not {"lat", "lon"} <= set(rec.table("gps").columns):
        return False
    g = rec.table("gps")
    return bool(np.any(np.isfinite(g["lat"].to_numpy(float)) & np.isfinite(g["lon"].to_numpy(float))))


def log_fixes(stream: Any, name: str, rec: Recording, t0_ns: int = 0) -> int:
    """The run's GPS track (static) and fix over time on the globe (``geo/<name>``). Returns the fixes logged."""
    import rerun as rr

    if not has_fixes(rec):
        return 0
    g = rec.table("gps")
    lat, lon = g["lat"].to_numpy(float), g["lon"].to_numpy(float)
    ok = np.isfinite(lat) & np.isfinite(lon)
    latlon = np.c_[lat[ok], lon[ok]]
    color = run_style(name).rgb  # radii below are negative: UI points (rr.Radius.ui_points), whatever the zoom
    stream.log(f"geo/{name}/track", rr.GeoLineStrings(lat_lon=[latlon], colors=[color], radii=[-2.0]),
               static=True)
    stream.send_columns(f"geo/{name}/fix", indexes=[_times(g.index.to_numpy(float)[ok], t0_ns)],
                        columns=rr.GeoPoints.columns(positions=latlon))
    stream.log(f"geo/{name}/fix", rr.GeoPoints.from_fields(colors=[color], radii=[-6.0]),
               static=True)
    return int(ok.sum())


def log_disturbance(stream: Any, table: Any, t0_ns: int = 0) -> None:
    """Series of a disturbance table (index ``t_s``): columns X, Y, N and, when known, X_true, Y_true, N_true."""
    t = table.index.to_numpy(float)
    for axis in ("X", "Y", "N"):
        if axis in table:
            _scalars(stream, f"series/disturbance/{axis}/reconstructed", t, table[axis].to_numpy(float), t0_ns)
        if f"{axis}_true" in table:
            _scalars(stream, f"series/disturbance/{axis}/true", t, table[f"{axis}_true"].to_numpy(float), t0_ns)


def blueprint(disturbance: bool = False, *, error: bool = True, thrust: bool = True,
              disturbance_frame: str = "inertial frame", bounds: tuple[tuple[float, float], tuple[float, float]] | None = None,
              globe: bool = False) -> Any:
    """The layout the file opens on: the map (chart orientation, on the runs' extent) on the left, with ``globe``
    Rerun's map view of the GPS track below it, and the plots that have data on the right (error and cross-track
    with a reference, thrust with thrust, the disturbance); a panel without data is left out."""
    import rerun.blueprint as rrb

    plots = []
    if error:
        plots += [rrb.TimeSeriesView(origin="series/error", name="position error [m]"),
                  rrb.TimeSeriesView(origin="series/cross_track", name="cross-track error [m]")]
    if thrust:
        plots.append(rrb.TimeSeriesView(origin="series/thrust", name="thrust, body frame [N]"))
    if disturbance:
        plots.append(rrb.TimeSeriesView(origin="series/disturbance", name=f"disturbance, {disturbance_frame} [N, N·m]"))
    visual = None if bounds is None else rrb.VisualBounds2D(x_range=list(bounds[0]), y_range=list(bounds[1]))
    chart: Any = rrb.Spatial2DView(origin="map", name="map (east right, north up) [m]", visual_bounds=visual)
    if globe:
        chart = rrb.Vertical(chart, rrb.MapView(origin="geo", name="GPS track on the globe"), row_shares=[3, 2])
    if not plots:
        return rrb.Blueprint(chart, collapse_panels=False)
    return rrb.Blueprint(rrb.Horizontal(chart, rrb.Vertical(*plots), column_shares=[3, 2]), collapse_panels=False)


def write_rrd(path: str | Path, runs: Mapping[str, Recording], *, reference: Recording | None = None,
              disturbance: Any = None, c: float | None = 0.2, application_id: str = "fieldkit",
              t0_ns: int | None = None, name: str | None = None, source: str | None = None,
              command: str | None = None, disturbance_frame: str = "inertial frame") -> Path:
    """Write ``runs`` (name → recording) as one ``.rrd`` file, atomically.

    Args:
        path: Output file; an interrupted write leaves a previous file intact.
        runs: The runs to show; their names label the map and the series.
        reference: Recording whose reference table is drawn (default: the first run with one).
        disturbance: Optional table of reconstructed (and true) disturbance.
        c: Tube half-width to draw [m]; None draws no tube.
        application_id: Rerun application id.
        t0_ns: Start of the timeline (default: the first run's ``meta["t0_ns"]``).
        name: The recording's name in the viewer (default: the source's file name, else the file's).
        source: What the runs come from (default: the first run's ``meta["paths"]``, else ``meta["source"]``).
        command: The command that made the file, kept as a property (default: not recorded).
        disturbance_frame: The frame the disturbance table is in, as the plot's title names it.
    """
    import rerun as rr

    from fieldkit import __version__
    from fieldkit.atomic.owner import check_file
    from fieldkit.atomic.store import atomic_write_bytes
    from fieldkit.errors import RecordingError
    from fieldkit.viz.rrdfile import MARK_PROPERTY, is_fieldkit_rrd

    runs = dict(runs)
    first = next(iter(runs.values()), None)
    if t0_ns is None:
        t0_ns = int((first.meta.get("t0_ns") if first is not None else 0) or 0)
    if reference is None:
        reference = next((r for r in runs.values() if r.has("reference")), None)
    path = Path(path)
    check_file(path, "rrd", is_fieldkit_rrd)  # before the work; the store checks again at the rename
    if source is None:
        meta = first.meta if first is not None else {}
        source = ", ".join(str(p) for p in meta.get("paths") or []) or str(meta.get("source") or path)
    bounds = map_bounds(runs, reference)
    layout = blueprint(disturbance is not None and len(disturbance) > 0,
                       error=any(r.has("reference") for r in runs.values()),
                       thrust=any(r.has("thrust") for r in runs.values()), disturbance_frame=disturbance_frame,
                       bounds=bounds, globe=any(has_fixes(r) for r in runs.values()))
    # encoded in memory and written by the store: a full disk is an error (not a truncated file with exit 0),
    # the write is atomic, and an existing file is replaced only if it is an .rrd fieldkit wrote
    stream = rr.RecordingStream(application_id, send_properties=False)
    stream.set_log_time_enabled(False)
    stream.set_log_tick_enabled(False)
    encoded = rr.binary_stream(stream)
    # active as well as default: sent only as the default, the web viewer often opened on its own grid first
    stream.send_blueprint(layout, make_active=True, make_default=True)
    stream.send_property(MARK_PROPERTY, rr.AnyValues(written_by="fieldkit", fieldkit_version=__version__))
    stream.send_recording_name(name or Path(source.split(",")[0].strip()).name or path.stem)
    stream.send_property("fieldkit", rr.AnyValues(version=__version__, source=source,
                                                  command=command or "(library call)"))
    if reference is not None:
        log_reference(stream, reference, c)
    if bounds is not None:
        log_compass(stream, bounds)
    for run_name, rec in runs.items():
        log_run(stream, run_name, rec, t0_ns=t0_ns)
        log_fixes(stream, run_name, rec, t0_ns)
    if disturbance is not None:
        log_disturbance(stream, disturbance, t0_ns)
    data = encoded.read(flush=True)
    stream.disconnect()
    if not data:
        raise RecordingError(f"cannot write {path}: Rerun encoded no data")
    atomic_write_bytes(path, data, kind="rrd", is_own=is_fieldkit_rrd)
    return path
