"""The demo's evaluation plot: conflict pairs of named cells over time, evolutions of all events."""

from __future__ import annotations

import io
from collections.abc import Mapping

import numpy as np

from evgrid.viz._backend import _mpl, _pyplot
from evgrid.viz.images import _write
from evgrid.viz.palette import RECENTLY_FREE

__all__ = ["plot_conflict_pairs"]


def plot_conflict_pairs(
    path,
    cell_traces: Mapping[str, np.ndarray],
    evolution_samples: Mapping[str, np.ndarray],
    thresholds,
    *,
    dt: float = 1.0,
    key_steps: Mapping[str, int] | None = None,
    title: str = "",
) -> None:
    """Plot the conflict pairs of named cells over time and the evolution of all scored events.

    Left (if ``cell_traces`` is not empty), one panel per named cell: the perception pair (eq. 7,
    dotted), the temporal pair (eq. 10, dashed) and their evolution (eq. 11, solid), both
    components, with delta. Right: the evolution pairs of decided cells in the scored region,
    grouped by ground truth (entered, left, no event), each distinct value drawn once with a size
    and a label for how many cells had it, and the box ``Evol <= delta`` that flags a cell.

    Parameters
    ----------
    path : str or Path
        PNG output.
    cell_traces : mapping of str to (T, 3, 2) ndarray
        From :class:`evgrid.evaluation.Evaluation`.
    evolution_samples : mapping of str to (M, 2) ndarray
    thresholds : Thresholds
    dt : float
        Seconds per step (for the time axis).
    key_steps : mapping of str to int, optional
        Steps marked with a vertical line.
    title : str
    """
    plt = _pyplot()
    n_cells = min(len(cell_traces), 6)
    fig = plt.figure(figsize=(12 if n_cells else 6, 5.5), dpi=100)
    delta = thresholds.delta
    comp_colour = ("tab:blue", "tab:red")
    comp_name = ("m(∅)", "DifBetP")
    if n_cells:
        left = fig.add_gridspec(
            n_cells, 1, left=0.07, right=0.52, top=0.9, bottom=0.15, hspace=0.15
        )
        for i, (name, trace) in enumerate(list(cell_traces.items())[:n_cells]):
            ax = fig.add_subplot(left[i, 0])
            t = np.arange(len(trace)) * dt
            for comp in range(2):
                c = comp_colour[comp]
                ax.plot(t, trace[:, 0, comp], color=c, lw=0.8, ls=":")
                ax.plot(t, trace[:, 1, comp], color=c, lw=0.8, ls="--")
                ax.plot(t, trace[:, 2, comp], color=c, lw=1.5)
                ax.axhline(delta[comp], color=c, lw=0.6, alpha=0.6)
            for j, (key, step) in enumerate((key_steps or {}).items()):
                ax.axvline(step * dt, color="0.5", lw=0.6)
                if i == 0:
                    ax.text(
                        step * dt,
                        1.02,
                        f" {key} ",
                        fontsize=7,
                        va="bottom",
                        ha="right" if j % 2 == 0 else "left",
                        transform=ax.get_xaxis_transform(),
                    )
            ax.set_ylim(-1.05, 1.05)
            ax.set_ylabel(f"cell {name}", fontsize=8)
            ax.tick_params(labelsize=7)
            if i < n_cells - 1:
                ax.set_xticklabels([])
        ax.set_xlabel("time (s)", fontsize=8)
        from matplotlib.lines import Line2D

        handles = [
            Line2D([], [], color="k", ls=":", lw=0.8, label="perception pair (7)"),
            Line2D([], [], color="k", ls="--", lw=0.8, label="temporal pair (10)"),
            Line2D([], [], color="k", lw=1.5, label="evolution (11)"),
        ]
        handles += [
            Line2D(
                [],
                [],
                color=comp_colour[c],
                lw=1.5,
                label=f"{comp_name[c]}; δ{c + 1} = {delta[c]:.3f}",
            )
            for c in range(2)
        ]
        fig.legend(
            handles=handles,
            loc="lower left",
            ncol=5,
            fontsize=7,
            frameon=False,
            bbox_to_anchor=(0.05, 0.0),
        )
        ax_scatter = fig.add_axes((0.6, 0.15, 0.37, 0.75))
    else:
        ax_scatter = fig.add_axes((0.13, 0.12, 0.8, 0.76))
    ax = ax_scatter
    style = {
        "other": ("0.55", "no event"),
        "left": (_mpl(RECENTLY_FREE), "left"),
        "entered": ("tab:cyan", "entered"),
    }
    ax.fill_between([-1.1, delta[0]], -1.1, delta[1], color="tab:cyan", alpha=0.1, lw=0)
    for g, group in enumerate(("other", "left", "entered")):
        values = np.asarray(evolution_samples.get(group, np.zeros((0, 2)))).reshape(-1, 2)
        colour, label = style[group]
        if len(values) == 0:
            ax.scatter([], [], color=colour, label=f"{label} (0)")
            continue
        points, counts = np.unique(np.round(values, 2), axis=0, return_counts=True)
        sizes = 12 + 60 * np.sqrt(counts / counts.max())
        ax.scatter(
            points[:, 0],
            points[:, 1],
            s=sizes,
            color=colour,
            alpha=0.7,
            lw=0,
            label=f"{label} ({len(values)} cells)",
        )
        for (x, y), n in sorted(zip(points.tolist(), counts.tolist()), key=lambda v: -v[1])[:4]:
            ax.annotate(
                str(n),
                (x, y),
                xytext=(4, 3 + 8 * g),
                textcoords="offset points",
                fontsize=7,
                color=colour,
            )
    ax.axvline(delta[0], color="k", lw=0.8)
    ax.axhline(delta[1], color="k", lw=0.8)
    ax.set_xlim(-1.1, 1.1)
    ax.set_ylim(-1.1, 1.1)
    ax.set_xlabel("Evol m(∅)", fontsize=8)
    ax.set_ylabel("Evol DifBetP", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.set_title(
        "evolution (eq. 11) of decided scored cells; flagged in the shaded box", fontsize=8
    )
    ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(title, fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    _write(path, buf.getvalue())

