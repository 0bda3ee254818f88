"""PNG figures of a study's distributions (montecarlo): a histogram and an empirical CDF per
quantity, with the study's limits drawn in. ``hist_<column>.png``, ``cdf_<column>.png``.
Written through :class:`~crane_brake_sim.cli.common.Outputs` (complete files only)."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from crane_brake_sim.studies.table import unit_of

DPI = 110


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _finish(ax, lines, title: str) -> None:
    """The limits as vertical lines (with their legend), the title and the grid."""
    for v, kind in lines:
        ax.axvline(v, color="tab:red", lw=1.5, label=f"limit ({kind}) {v:g}")
    if lines:
        ax.legend()
    ax.set_title(title)
    ax.grid(alpha=0.3)


def _save(fig, path: Path, outputs) -> Path:
    tmp = outputs.file(path)
    try:
        fig.savefig(tmp, format="png", dpi=DPI)
    finally:
        _plt().close(fig)
    return path


def _label(column: str) -> str:
    unit = unit_of(column)
    return f"{column} [{unit}]" if unit else column


def distribution_plots(columns: dict[str, np.ndarray], limits: Sequence, outdir: Path, outputs,
                       *, title: str = "") -> list[Path]:
    """``columns``: {column: finite values}; ``limits``: studies.sampling.Limit objects."""
    plt = _plt()
    files = []
    for column, x in columns.items():
        if x.size == 0:
            continue
        lines = [(v, kind) for lim in limits if lim.column == column
                 for v, kind in ((lim.maximum, "max"), (lim.minimum, "min")) if v is not None]
        fig, ax = plt.subplots(figsize=(7, 4.2))
        ax.hist(x, bins=min(60, max(10, int(np.sqrt(x.size)))), color="tab:blue", alpha=0.8)
        ax.set_xlabel(_label(column))
        ax.set_ylabel("runs")
        _finish(ax, lines, (title + ": " if title else "") + f"{column}, {x.size} runs")
        files.append(_save(fig, outdir / f"hist_{column}.png", outputs))

        fig, ax = plt.subplots(figsize=(7, 4.2))
        xs = np.sort(x)
        ax.step(xs, np.arange(1, xs.size + 1) / xs.size, where="post", color="tab:blue")
        ax.set_xlabel(_label(column))
        ax.set_ylabel("fraction of runs <= x")
        ax.set_ylim(0, 1.02)
        _finish(ax, lines, (title + ": " if title else "") + f"empirical CDF of {column}")
        files.append(_save(fig, outdir / f"cdf_{column}.png", outputs))
    return files
