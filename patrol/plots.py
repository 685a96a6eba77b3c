"""Plots (matplotlib, written as PNG files); kept apart from the planning core."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .agents.vocabulary import Event, Order  # noqa: E402

if TYPE_CHECKING:
    from .agents.mission import Mission
    from .outcome import Bar


def convergence(curves: dict, path: Path, budget: float) -> None:
    """Figure 9: for each instance, makespan over time of each method (step plot, log time axis)."""
    fig, axes = plt.subplots(1, len(curves), figsize=(6 * len(curves), 4.2), squeeze=False)
    for ax, (name, runs) in zip(axes[0], curves.items()):
        for label, run in runs.items():
            times = [max(t, 1e-4) for t, _ in run.trace]
            values = [m for _, m in run.trace]
            end = max(budget if label == "LNS" else run.runtime, times[-1])
            ax.step(times + [end], values + [values[-1]], where="post", label=label, linewidth=1.8)
            if run.optimal:
                ax.axhline(run.makespan, color="0.4", linestyle=":", linewidth=1.0,
                           label=f"proved optimum {run.makespan:.1f} s")
        ax.set_xscale("log")
        ax.set_title(name)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("makespan (s)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.suptitle("Convergence of the exact method and the LNS (cf. the paper's Figure 9)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


KIND_COLOURS: dict[str, str] = {Order.EIGHT: "tab:blue", Order.DROP: "tab:red", Order.SCAN: "tab:green",
                                 Order.TOFF: "0.6", Order.LAND: "0.3"}
LOST_COLOUR = "crimson"


def mission_map(mission: Mission, planned: dict, flown: dict, path: Path, title: str = "",
                lost: dict[int, float] | None = None) -> None:
    """Targets, each drone's planned route (dashed: legs and task paths) and flown track (solid); a
    cross where each lost drone (``lost``: drone -> mission time it was counted lost) was last seen."""
    from matplotlib.patches import Rectangle

    from .agents.mission import Kind

    lost = lost or {}
    fig, ax = plt.subplots(figsize=(8, 7))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for t in mission.targets:
        c = t.center
        if t.kind is Kind.SCAN:
            assert t.sw is not None and t.ne is not None  # a scan has both corners (Target checks)
            ax.add_patch(Rectangle((t.sw.x, t.sw.y), t.ne.x - t.sw.x, t.ne.y - t.sw.y, fill=False,
                                   edgecolor="0.3", linewidth=1.2, linestyle=":"))
        marker = {"identify": "o", "drop": "v", "scan": "s"}[t.kind.value]
        ax.plot(c.x, c.y, marker, color="k", markersize=6)
        ax.annotate(t.id, (c.x, c.y), textcoords="offset points", xytext=(5, 5), fontsize=8)
    ax.plot(mission.home.x, mission.home.y, "*", color="gold", markersize=16, markeredgecolor="k", label="HOME")
    for i, drone in enumerate(sorted(set(planned) | set(flown))):
        colour = colours[i % len(colours)]
        for seg_x, seg_y in planned.get(drone, []):
            ax.plot(seg_x, seg_y, "--", color=colour, linewidth=0.9, alpha=0.8)
        xs, ys = flown.get(drone, ([], []))
        if len(xs):
            ax.plot(xs, ys, "-", color=colour, linewidth=1.6, label=f"drone {drone}")
            if drone in lost:
                ax.plot(xs[-1], ys[-1], "X", color=LOST_COLOUR, markersize=14, markeredgecolor="k")
                ax.annotate(f"drone {drone} lost at {lost[drone]:.0f} s", (xs[-1], ys[-1]), textcoords="offset points",
                            xytext=(-6, -20), ha="right", fontsize=8, color=LOST_COLOUR, fontweight="bold",
                            bbox={"boxstyle": "round", "facecolor": "w", "edgecolor": LOST_COLOUR, "alpha": 0.9})
    if any(len(flown.get(d, ([], []))[0]) for d in lost):
        ax.plot([], [], "X", color=LOST_COLOUR, markersize=10, markeredgecolor="k", linestyle="none",
                label="lost (last seen)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m east)")
    ax.set_ylabel("y (m north)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title or "targets, planned routes (dashed) and flown tracks")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def gantt(rows: dict[int, list[Bar]], path: Path, title: str = "", lost: dict[int, float] | None = None) -> None:
    """One row per drone, a bar per task; a failed task hatched, the task a lost drone was cut in crossed,
    and where it was lost (``lost``: drone -> mission time) marked."""
    from matplotlib.artist import Artist
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    lost = lost or {}
    drones = sorted(rows)
    fig, ax = plt.subplots(figsize=(10, 1.6 + 0.6 * len(drones)), layout="constrained")
    for y, drone in enumerate(drones):
        for bar in rows[drone]:
            colour = KIND_COLOURS.get(bar.order, "0.8")
            if bar.outcome == Event.LOST_AC:
                ax.barh(y, bar.end - bar.start, left=bar.start, height=0.6, color=colour, alpha=0.35, hatch="xx",
                        edgecolor=LOST_COLOUR, linewidth=1.0)
            else:
                ax.barh(y, bar.end - bar.start, left=bar.start, height=0.6, color=colour,
                        hatch="//" if bar.outcome == Event.FAIL else None, edgecolor="k", linewidth=0.5)
            if bar.target and bar.end - bar.start > 15:
                ax.text((bar.start + bar.end) / 2, y, bar.target, ha="center", va="center", fontsize=7,
                        color="k" if bar.outcome == Event.LOST_AC else "w")
        if drone in lost:
            ax.plot(lost[drone], y, "X", color=LOST_COLOUR, markersize=11, markeredgecolor="k")
            ax.text(lost[drone], y - 0.42, f"  lost at {lost[drone]:.0f} s", ha="left", va="bottom", fontsize=8,
                    color=LOST_COLOUR, fontweight="bold")
    ax.set_yticks(range(len(drones)), [f"drone {d}" for d in drones])
    ax.set_ylim(len(drones) - 0.4, -0.8)
    ax.set_xlim(left=0)
    ax.set_xlabel("mission time (s)")
    ax.grid(True, axis="x", alpha=0.3)
    handles: list[Artist] = [Patch(color=c, label=k) for k, c in KIND_COLOURS.items()]
    handles.append(Patch(facecolor="w", edgecolor="k", hatch="//", label="failed"))
    if lost:
        handles += [Patch(facecolor="w", edgecolor=LOST_COLOUR, hatch="xx", label="cut (drone lost)"),
                    Line2D([], [], marker="X", color=LOST_COLOUR, markeredgecolor="k", linestyle="none",
                           markersize=9, label="lost")]
    fig.legend(handles=handles, loc="outside lower center", fontsize=7, ncol=len(handles), frameon=False)
    ax.set_title(title or "tasks per drone (a task's bar runs from its order to its outcome)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def table2_bars(results: dict, paper: dict, path: Path) -> None:
    """Makespan per scenario and mode, ours beside the paper's."""
    import numpy as np

    scenarios = sorted(results)
    modes = ["reactive", "offline", "online"]
    fig, ax = plt.subplots(figsize=(10, 4.5))
    width = 0.13
    x = np.arange(len(scenarios))
    colours = {"reactive": "tab:blue", "offline": "tab:green", "online": "tab:purple"}
    for i, mode in enumerate(modes):
        ours = [results[s][mode] for s in scenarios]
        theirs = [paper[s][mode] for s in scenarios]
        ax.bar(x + (2 * i - 2.5) * width, [max([t for t in o if t is not None], default=0) for o in ours], width,
               label=f"{mode} (patrol)", color=colours[mode])
        ax.bar(x + (2 * i - 1.5) * width, [max([t for t in p if t is not None], default=0) for p in theirs], width,
               label=f"{mode} (paper)", color=colours[mode], alpha=0.35, hatch="//", edgecolor="white")
    ax.set_xticks(x, [f"scenario {s}" for s in scenarios])
    ax.set_ylabel("makespan (s)")
    ax.legend(fontsize=7, ncol=3)
    ax.grid(True, axis="y", alpha=0.3)
    ax.set_title("Table 2: mission time of the last drone, per scenario and approach")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
