"""Figures of the evaluation: Fig. 7 (seen/unseen vs number of training positions), confusion
matrices, random-position bars (Fig. 9b), 3-D scatter raw vs aligned (Fig. 9a) and the Fig. 4
spectrogram/manifold panels (drawn by :mod:`waveman.features.figures`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import matplotlib
import numpy as np

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)

from ..features import figures as ff  # noqa: E402
from ..features import report as fr  # noqa: E402
from ..features.align import AlignConfig, align  # noqa: E402


def _plt():
    return plt


def _v(x):
    return np.nan if x is None else 100.0 * x


def fig7(res: dict[str, Any], path: str | Path) -> Path:
    """Seen-mean and unseen-mean accuracy vs |P_train|, baseline vs ours, error bars = std over seeds."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for method, colour in (("baseline", "tab:grey"), ("ours", "tab:red")):
        rows = sorted((r for r in res["tables"]["cross_position"] if r["method"] == method), key=lambda r: len(r["train"]))
        if not rows:
            continue
        n = [len(r["train"]) for r in rows]
        for key, ls in (("seen_mean", "--"), ("unseen_mean", "-")):
            y = [_v(r[key]) for r in rows]
            e = [_v(r["std"][key]) if r["std"][key] is not None else 0 for r in rows]
            ax.errorbar(n, y, yerr=e, ls=ls, marker="o", color=colour, capsize=3,
                        label=f"{method} {key.split('_')[0]}")
    ax.set_xlabel("number of training positions")
    ax.set_ylabel("accuracy (%)")
    ax.set_ylim(0, 102)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Fig. 7: seen / unseen accuracy")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def confusion(results: Sequence, title: str, path: str | Path) -> Path:
    """Confusion matrix summed over the given JobResults (rows: truth, columns: prediction)."""
    plt = _plt()
    classes: list[str] = sorted({c for r in results for c in r.confusion["classes"]})
    m = np.zeros((len(classes), len(classes)))
    for r in results:
        ci = [classes.index(c) for c in r.confusion["classes"]]
        m[np.ix_(ci, ci)] += np.asarray(r.confusion["matrix"])
    norm = m / np.maximum(m.sum(1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(1 + 0.7 * len(classes), 0.8 + 0.6 * len(classes)))
    ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    for i in range(len(classes)):
        for j in range(len(classes)):
            if m[i, j]:
                ax.text(j, i, f"{100 * norm[i, j]:.0f}", ha="center", va="center", fontsize=7,
                        color="white" if norm[i, j] > 0.5 else "black")
    ax.set_xticks(range(len(classes)), classes, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(len(classes)), classes, fontsize=8)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    rows = results[0].confusion.get("rows", "") if results else ""
    ax.set_title(f"{title}\n({rows}, %)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def random_bars(res: dict[str, Any], path: str | Path) -> Path:
    """Random free-position accuracy of every compared method (Fig. 9b)."""
    plt = _plt()
    rows = res["tables"]["comparison"]
    fig, ax = plt.subplots(figsize=(6, 3.6))
    x = np.arange(len(rows))
    y = [_v(r["random_mean"]) for r in rows]
    e = [_v(r["std"]["random_mean"]) if r["std"]["random_mean"] is not None else 0 for r in rows]
    ax.bar(x, y, yerr=e, capsize=3, color=["tab:red" if r["method"] == "ours" else "tab:grey" for r in rows])
    ax.set_xticks(x, [r["row"] for r in rows], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("random-position accuracy (%)")
    ax.set_ylim(0, 102)
    ax.set_title("Fig. 9b: free-position accuracy (train P1, P3, P5)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def scatter_raw_vs_aligned(dataset, path: str | Path, gesture: str | None = None, align_config=None,
                           method: str = "paper", max_points: int = 4000) -> Path:
    """Fig. 9a-like: the points of one instance of a gesture at every position (and a few free
    positions), raw (left) and after alignment (right), colour = position."""
    plt = _plt()
    meta = dataset.meta
    kind = np.asarray(meta.get("kind", np.array(["gesture"] * len(dataset))))
    g = np.asarray(meta["gesture"]).astype(str)
    pos = np.asarray(meta["position"]).astype(str)
    gest = kind == "gesture"
    gesture = gesture or sorted(set(g[gest]))[0]
    picks = []
    for p in sorted(set(pos[gest])):
        rows = np.flatnonzero(gest & (g == gesture) & (pos == p))
        picks += [(p, int(r)) for r in rows[: (3 if p == "free" else 1)]]
    cfg = align_config or AlignConfig()
    fig = plt.figure(figsize=(11, 5))
    axes = [fig.add_subplot(1, 2, i + 1, projection="3d") for i in range(2)]
    cmap = plt.get_cmap("tab10")
    names = sorted({p for p, _ in picks})
    labelled: set[str] = set()
    for p, r in picks:
        frames = dataset[r].frames
        raw = align(frames, cfg, method="none")
        al = align(frames, cfg, method=method)
        for ax, a in zip(axes, (raw, al)):
            pts = a.points
            if len(pts) > max_points // max(len(picks), 1):
                pts = pts[:: int(np.ceil(len(pts) / (max_points // max(len(picks), 1))))]
            first = a is raw and p not in labelled
            ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=2, color=cmap(names.index(p) % 10), alpha=0.5,
                       label=p if first else None)
            if first:
                labelled.add(p)
    for ax, t in zip(axes, ("raw point clouds", f"aligned ({method})")):
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_title(t)
    axes[0].legend(fontsize=7, markerscale=4)
    fig.suptitle(f"Fig. 9a: '{gesture}' at every position, raw vs aligned")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def fig4(dataset, out_dir: str | Path, max_per_group: int = 12, seed: int = 0,
         channels: Sequence[str] = ("DT", "XT", "ZT")) -> tuple[list[Path], dict[str, dict[str, float]]]:
    """Fig. 4-like panels: spectrograms of one gesture at every position raw vs aligned, and the
    t-SNE manifold raw vs aligned with IGD / CentroidSpread / CSI. Returns (paths, metrics)."""
    out = Path(out_dir)
    rows = fr.select(dataset.meta, max_per_group, seed=seed)
    c = fr.compute(dataset, rows, progress=False, other_users=False)
    emb = fr.manifold_embeddings(c, channels, seed=seed)
    m = fr.consistency(c, channels, emb)
    metrics = {"spectrograms": m["metrics"], "manifold": m["metrics_manifold"]}
    gesture = sorted(set(c.gesture))[0]
    a = ff.spectrogram_panels(c, gesture, list(channels), out / "fig4_spectrograms.png")
    b = ff.manifold(c, list(channels), emb, metrics["manifold"], out / "fig4_manifold.png")
    return [a, b], metrics
