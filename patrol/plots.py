"""Plots (matplotlib, written as PNG files); kept apart from the planning core."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def convergence(curves: dict, path: Path, budget: float) -> None:
    """Figure 9: for each instance, makespan over time of each method (step plot, log time axis)."""
    fig, axes = plt.subplots(1, len(curves), figsize=(6 * len(curves), 4.2), squeeze=False)
    for ax, (name, runs) in zip(axes[0], curves.items()):
        for label, run in runs.items():
            times = [max(t, 1e-4) for t, _ in run.trace]
            values = [m for _, m in run.trace]
            end = max(budget if label == "LNS" else run.runtime, times[-1])
            ax.step(times + [end], values + [values[-1]], where="post", label=label, linewidth=1.8)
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
