"""``patrol report LOG``: the PNGs a pilot looks at after a real flight, from its Paparazzi log
(or a MAVLink ``.tlog``, read by :mod:`.tlog` into the same :class:`~.flight.Flight`).

Ground track on the flight plan's waypoints, blocks and modes over time, altitude, ground speed and
airspeed, battery; times are the log's (s from its start), positions metres east/north of the
navigation reference (see :mod:`.flight`), of home for a tlog. A :class:`Style` says what the
plots call things: Paparazzi's words, or MAVLink's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import tlog  # noqa: E402
from .flight import Flight, Series, open_flight  # noqa: E402

MODE_COLOURS = {"MANUAL": "0.75", "AUTO1": "tab:orange", "AUTO2": "tab:green", "HOME": "tab:red",
                "NOGPS": "tab:purple", "FAIL": "crimson"}
HORIZ_COLOURS = {"CIRCLE": "tab:blue", "ROUTE": "tab:red", "WAYPOINT": "0.75", "ATTITUDE": "tab:purple"}


@dataclass(frozen=True)
class Style:
    """The words and colours of a log's kind: the plots draw any :class:`Flight` the same way."""

    mode_colours: dict[str, str]
    second_colours: dict[str, str]
    rows: tuple[str, str, str]
    """Timeline rows, top down: blocks, modes, second modes (the horizontal mode, or armed)."""
    bands: str
    """What the altitude plot's title says of its bands."""
    frame: str
    gps_altitude: str | None
    """Label of the GPS altitude dots (None: not drawn, the track's altitude being the estimator's)."""
    estimator: str
    ground: str
    height: str
    ground_speed: str
    airspeed: str
    wind: str
    waypoints: str
    block: str
    """What the timeline's top row shows one of (its legend names them all)."""
    no_battery: str
    unshaded: str = "MANUAL"


PAPARAZZI = Style(MODE_COLOURS, HORIZ_COLOURS, ("flight-plan block", "autopilot mode", "horizontal mode"),
                  "green bands: AUTO2, orange: AUTO1", "the navigation reference", "GPS altitude",
                  "estimator altitude", "ground", "height above ground (m)", "ground speed (GPS)",
                  "airspeed (pitot)", "wind speed (ground station's estimate)", "flight plan waypoints",
                  "block", "no battery readings in the log")
ARDUPLANE_COLOURS = {"MANUAL": "0.75", "AUTO": "tab:green", "RTL": "tab:red", "CIRCLE": "tab:blue",
                     "LOITER": "tab:cyan", "GUIDED": "tab:olive", "TAKEOFF": "tab:brown", "FBWA": "tab:orange",
                     "FBWB": "gold", "CRUISE": "yellowgreen", "QSTABILIZE": "plum", "QHOVER": "violet",
                     "QLOITER": "tab:purple", "QLAND": "tab:pink", "QRTL": "crimson"}
MAVLINK = Style(ARDUPLANE_COLOURS, {"armed": "tab:red", "disarmed": "0.85"},
                ("mission item (current)", "mode (HEARTBEAT)", "armed"),
                "bands: the modes, coloured as in timeline.png", "home", None,
                "altitude (GLOBAL_POSITION_INT)", "home", "height above home (m, HOME_POSITION's altitude)",
                "ground speed (GLOBAL_POSITION_INT)", "airspeed (VFR_HUD)", "", "mission items",
                "mission item", "no battery readings in the log (voltage 0, current -1: the vehicle has "
                                 "no battery monitor)")


@dataclass
class LogReport:
    flight: Flight
    pngs: list[Path]


def default_folder(path: Path) -> Path:
    """``<log>.report/`` beside the log."""
    return path.with_name(path.with_suffix("").name + ".report")


def make_log_report(path: str | Path, out: str | Path | None = None, messages: str | Path | None = None,
                    ac_id: str | None = None) -> LogReport:
    """Write the flight's PNGs into ``out`` (default ``<log>.report/`` beside it); ValueError if the
    log cannot be read. A ``.tlog`` takes no ``messages``; ``ac_id`` is then its MAVLink system id."""
    path = Path(path)
    if tlog.is_tlog(path):
        if messages is not None:
            raise ValueError("--messages is for a Paparazzi .data; a .tlog's messages are MAVLink's")
        mavlink = tlog.open_flight(path, ac_id)
        flight: Flight = mavlink
        style = MAVLINK
        marks, relative = [(t, f"reached {seq}") for t, seq in mavlink.reached], mavlink.relative_alt
    else:
        flight, style, marks, relative = open_flight(path, messages, ac_id), PAPARAZZI, [], None
    folder = Path(out) if out is not None else default_folder(path)
    folder.mkdir(parents=True, exist_ok=True)
    title = f"{flight.name or 'aircraft'} ({flight.ac_id}), {path.stem}"
    pngs = [track(flight, folder / "track.png", title, style),
            timeline(flight, folder / "timeline.png", title, style, marks),
            altitude(flight, folder / "altitude.png", title, style, relative),
            speeds(flight, folder / "speeds.png", title, style),
            battery(flight, folder / "battery.png", title, style)]
    return LogReport(flight, pngs)


def _spans(changes: list[tuple], end: float) -> list[tuple[float, float, tuple]]:
    """(from, to, what) of each span between changes (what: the change's fields after its time)."""
    return [(c[0], (changes[i + 1][0] if i + 1 < len(changes) else end), tuple(c[1:])) for i, c in enumerate(changes)]


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _shade_modes(ax, flight: Flight, style: Style) -> None:
    """AUTO2 (and other automatic modes) as light bands behind a time plot."""
    for t0, t1, (ap, _) in _spans(flight.modes, flight.end):
        if ap != style.unshaded:
            ax.axvspan(t0, t1, color=style.mode_colours.get(ap, "0.9"), alpha=0.08, linewidth=0)


def track(flight: Flight, path: Path, title: str, style: Style = PAPARAZZI) -> Path:
    """Ground track, coloured by time, on the plan's waypoints and the circles and segments flown."""
    fig, ax = plt.subplots(figsize=(8.5, 7.5), layout="constrained")
    g = flight.gps
    if len(g):
        points = ax.scatter(g["x"], g["y"], c=g.t, s=3, cmap="viridis", zorder=2)
        ax.plot(g["x"], g["y"], "-", color="0.6", linewidth=0.5, zorder=1)
        fig.colorbar(points, ax=ax, label="time from log start (s)", shrink=0.8)
    drawn = set()
    for _, cx, cy, radius in flight.circles:
        if (cx, cy, radius) in drawn:
            continue
        drawn.add((cx, cy, radius))
        ax.add_patch(plt.Circle((cx, cy), radius, fill=False, linestyle="--", color="tab:blue", linewidth=1.0,
                                label="circle held (CIRCLE)" if len(drawn) == 1 else None))
    legs = {s[1:] for s in flight.segments}
    for i, (x1, y1, x2, y2) in enumerate(sorted(legs)):
        ax.annotate("", (x2, y2), (x1, y1), arrowprops={"arrowstyle": "->", "color": "tab:red", "linewidth": 1.2})
        if i == 0:
            ax.plot([], [], "-", color="tab:red", label="route segment (SEGMENT)")
    if flight.waypoints:
        far = 3 * max(np.ptp(g["x"]) if len(g) else 500.0, np.ptp(g["y"]) if len(g) else 500.0, 200.0)
        shown = {n: p for n, p in flight.waypoints.items() if np.hypot(*p) < far}
        xs, ys = zip(*shown.values())
        ax.plot(xs, ys, "k^", markersize=6, label=style.waypoints, zorder=3)
        for name, (x, y) in shown.items():
            ax.annotate(name, (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)
    ax.set_aspect("equal")
    ax.set_xlabel(f"x (m east of {style.frame})")
    ax.set_ylabel("y (m north)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    plan = f"\nflight plan \u201c{flight.plan.name}\u201d" if flight.plan else ""
    ax.set_title(f"{title}: ground track{plan}", fontsize=10)
    return _save(fig, path)


def _runs(spans: list[tuple[float, float, Any]]) -> list[tuple[float, float, Any]]:
    """Consecutive spans of the same value merged."""
    out: list[tuple[float, float, Any]] = []
    for t0, t1, v in spans:
        if out and out[-1][2] == v:
            out[-1] = (out[-1][0], t1, v)
        else:
            out.append((t0, t1, v))
    return out


def timeline(flight: Flight, path: Path, title: str, style: Style = PAPARAZZI,
             marks: list[tuple[float, str]] | None = None) -> Path:
    """Flight-plan blocks and autopilot / horizontal modes over time, one row each; ``marks``, events
    (a mission item reached), as ticks on the top row."""
    from matplotlib.patches import Patch

    fig, ax = plt.subplots(figsize=(13, 4.5), layout="constrained")
    total = max(flight.end - flight.start, 1.0)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    blocks = _runs([(t0, t1, b) for t0, t1, (b,) in _spans([(t, b) for t, b, _ in flight.blocks], flight.end)])
    names = sorted({b for *_, b in blocks})
    rows = [
        (2, [(t0, t1, flight.block_name(b), colours[names.index(b) % len(colours)]) for t0, t1, b in blocks]),
        (1, [(t0, t1, m, style.mode_colours.get(m, "0.5")) for t0, t1, m in
             _runs([(t0, t1, w[0]) for t0, t1, w in _spans(flight.modes, flight.end)])]),
        (0, [(t0, t1, m, style.second_colours.get(m, "0.5")) for t0, t1, m in
             _runs([(t0, t1, w[1]) for t0, t1, w in _spans(flight.modes, flight.end)])]),
    ]
    for y, bars in rows:
        for t0, t1, label, colour in bars:
            ax.barh(y, t1 - t0, left=t0, height=0.6, color=colour, edgecolor="k", linewidth=0.4)
            if (t1 - t0) / total > 0.009 * len(label):
                ax.text((t0 + t1) / 2, y, label, ha="center", va="center", fontsize=7, clip_on=True)
    handles = [Patch(color=colours[names.index(b) % len(colours)], label=f"{b}: {flight.block_name(b)}")
               for b in names]
    for i, (t, label) in enumerate(marks or []):
        ax.plot([t, t], [1.7, 2.3], "-", color="k", linewidth=1.5)
        ax.annotate(label, (t, 2.3), textcoords="offset points", xytext=(2, 2 + 9 * (i % 2)), fontsize=7)
    fig.legend(handles=handles, loc="outside right center", fontsize=7, title=f"{style.block}s", title_fontsize=8)
    ax.set_yticks([0, 1, 2], list(reversed(style.rows)))
    ax.set_xlim(flight.start, flight.end)
    ax.set_xlabel("time from log start (s)")
    ax.grid(True, axis="x", alpha=0.3)
    ax.set_title(f"{title}: {style.block}s and modes (labels where they fit; the legend names every {style.block})")
    return _save(fig, path)


def altitude(flight: Flight, path: Path, title: str, style: Style = PAPARAZZI, relative: Series | None = None) -> Path:
    """Altitude (estimator and GPS) above sea level, and above the ground altitude when known;
    ``relative``, a height above ground the aircraft reported itself (MAVLink's relative_alt), drawn on
    the right axis: its own reference shows where it departs from the ground altitude's."""
    fig, ax = plt.subplots(figsize=(12, 4.5), layout="constrained")
    _shade_modes(ax, flight, style)
    e, g = flight.estimator, flight.gps
    if len(g) and style.gps_altitude:
        ax.plot(g.t, g["alt"], ".", color="0.6", markersize=2, label=style.gps_altitude)
    if len(e):
        ax.plot(e.t, e["z"], "-", color="tab:blue", linewidth=1.2, label=style.estimator)
    if flight.ground_alt is not None:
        ax.axhline(flight.ground_alt, color="saddlebrown", linestyle=":",
                   label=f"{style.ground} {flight.ground_alt:.0f} m")
        ground = float(flight.ground_alt)

        def height(z: Any) -> Any:
            return z - ground

        def alt(h: Any) -> Any:
            return h + ground

        if relative is not None and len(relative):
            ax.plot(relative.t, relative["alt"] + ground, "--", color="tab:orange", linewidth=1.0,
                    label="height as reported (relative_alt, right axis)")
        above = ax.secondary_yaxis("right", functions=(height, alt))
        above.set_ylabel(style.height)
    ax.set_xlim(flight.start, flight.end)
    ax.set_xlabel("time from log start (s)")
    ax.set_ylabel("altitude (m above sea level)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"{title}: altitude ({style.bands})")
    return _save(fig, path)


def speeds(flight: Flight, path: Path, title: str, style: Style = PAPARAZZI) -> Path:
    """GPS ground speed and the pitot airspeed (and its setpoint), with the ground's wind estimate."""
    fig, ax = plt.subplots(figsize=(12, 4.5), layout="constrained")
    _shade_modes(ax, flight, style)
    g, a = flight.gps, flight.airspeed
    if len(g):
        ax.plot(g.t, g["speed"], "-", color="0.5", linewidth=0.8, label=style.ground_speed)
    if len(a):
        ax.plot(a.t, a["airspeed"], "-", color="tab:blue", linewidth=1.0, label=style.airspeed)
        if np.any(np.isfinite(a["airspeed_sp"])):
            ax.plot(a.t, a["airspeed_sp"], "--", color="tab:green", linewidth=1.0, label="airspeed setpoint")
    if flight.winds:
        ax.plot([t for t, _ in flight.winds], [w.speed for _, w in flight.winds], "-", color="tab:red",
                linewidth=1.2, label=style.wind)
    ax.set_xlim(flight.start, flight.end)
    ax.set_ylim(bottom=0)
    ax.set_xlabel("time from log start (s)")
    ax.set_ylabel("speed (m/s)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8, ncol=2)
    ax.set_title(f"{title}: ground speed and airspeed")
    return _save(fig, path)


def battery(flight: Flight, path: Path, title: str, style: Style = PAPARAZZI) -> Path:
    """Battery voltage, current and charge used."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(12, 6), sharex=True, layout="constrained")
    p = flight.power
    for ax in (top, bottom):
        _shade_modes(ax, flight, style)
        ax.grid(True, alpha=0.3)
    if len(p):
        top.plot(p.t, p["voltage"], "-", color="tab:blue", linewidth=1.0, label="voltage")
        current = top.twinx()
        current.plot(p.t, p["current"], "-", color="tab:orange", linewidth=0.8, alpha=0.8, label="current")
        current.set_ylabel("current (A)", color="tab:orange")
        top.plot([], [], "-", color="tab:orange", label="current (right axis)")
        energy = p["energy"]
        if np.any(np.isfinite(energy)):
            bottom.plot(p.t, energy, "-", color="tab:green", linewidth=1.2, label="charge used")
    if not len(p) or not np.any(np.isfinite(p["voltage"]) | np.isfinite(p["current"])):
        top.text(0.5, 0.5, style.no_battery, transform=top.transAxes, ha="center", va="center")
    top.set_ylabel("voltage (V)", color="tab:blue")
    top.legend(loc="lower left", fontsize=8)
    bottom.set_ylabel("charge used (mAh)")
    bottom.set_xlabel("time from log start (s)")
    bottom.set_xlim(flight.start, flight.end)
    if bottom.get_legend_handles_labels()[0]:
        bottom.legend(loc="upper left", fontsize=8)
    top.set_title(f"{title}: battery")
    return _save(fig, path)
