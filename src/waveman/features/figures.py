"""Figures of `waveman features`: the paper's Fig. 4 panels (spectrograms of one gesture at every
position, raw vs aligned) and the t-SNE manifold, raw vs aligned, with the consistency metrics."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib
import numpy as np

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)

from .report import Computed  # noqa: E402


def _positions(c: Computed) -> list[str]:
    return sorted(np.unique(c.position), key=lambda p: (len(p), p))


def spectrogram_panels(c: Computed, gesture: str, channels: Sequence[str], path: str | Path) -> Path:
    """Rows: each channel raw, then aligned; columns: positions. One sample per position (the
    first of the participant seen at most positions)."""
    positions = _positions(c)
    g = c.gesture == gesture
    if not g.any():
        raise ValueError(f"features: gesture {gesture!r} is not in the selection")
    parts = [p for p in np.unique(c.participant[g])]
    best = max(parts, key=lambda s: len(np.unique(c.position[g & (c.participant == s)])))
    rows = 2 * len(channels)
    fig, axes = plt.subplots(rows, len(positions), figsize=(1.9 * len(positions), 1.6 * rows), squeeze=False)
    for j, p in enumerate(positions):
        cand = np.flatnonzero(g & (c.position == p) & (c.participant == best))
        if not len(cand):
            cand = np.flatnonzero(g & (c.position == p))
        for i in range(rows):
            ax = axes[i, j]
            ax.set_xticks([])
            ax.set_yticks([])
            if not len(cand):
                continue
            which = "raw" if i < len(channels) else "aligned"
            ch = channels[i % len(channels)]
            img = c.channels(which, [ch])[cand[0], 0]
            ax.imshow(img, origin="lower", aspect="auto", cmap="viridis", vmin=0, vmax=1)
            if i == 0:
                ax.set_title(p)
            if j == 0:
                ax.set_ylabel(f"{which}\n{ch}", fontsize=8)
    fig.suptitle(f"{gesture}: time-spectrograms at each position, raw (top) vs aligned (bottom)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def manifold(c: Computed, channels: Sequence[str], embeddings: dict[str, np.ndarray],
             metrics: dict[str, dict[str, float]], path: str | Path) -> Path:
    """The t-SNE manifold of :func:`~waveman.features.report.manifold_embeddings`; colour =
    gesture, marker = position; ``metrics`` (per raw/aligned) in the titles."""
    gestures = sorted(np.unique(c.gesture))
    positions = _positions(c)
    markers = "os^Dv<>P*X"
    colours = plt.get_cmap("tab10")
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.5))
    for ax, which in zip(axes, ("raw", "aligned")):
        ok = np.ones(len(c.index), bool) if which == "raw" else c.usable
        emb = embeddings[which]
        for gi, gname in enumerate(gestures):
            for pi, p in enumerate(positions):
                m = (c.gesture[ok] == gname) & (c.position[ok] == p)
                if m.any():
                    ax.scatter(emb[m, 0], emb[m, 1], s=12, color=colours(gi % 10), marker=markers[pi % len(markers)],
                               alpha=0.75, label=f"{gname} {p}" if False else None)
        mt = metrics[which]
        ax.set_title(f"{which}: IGD {mt['IGD']:.2f}, CentroidSpread {mt['CentroidSpread']:.2f}, CSI {mt['CSI']:.2f}",
                     fontsize=10)
        ax.set_xticks([])
        ax.set_yticks([])
    handles = [plt.Line2D([], [], color=colours(i % 10), marker="o", ls="", label=g) for i, g in enumerate(gestures)]
    handles += [plt.Line2D([], [], color="grey", marker=markers[i % len(markers)], ls="", label=p)
                for i, p in enumerate(positions)]
    fig.legend(handles=handles, loc="center right", fontsize=8)
    fig.suptitle(f"t-SNE of {'/'.join(channels)} spectrograms: colour = gesture, marker = position")
    fig.tight_layout(rect=(0, 0, 0.9, 1))
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
