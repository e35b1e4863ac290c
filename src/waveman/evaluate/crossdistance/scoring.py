"""Accuracies of a cross-distance run, from saved predictions only."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .data import key

#: The most frequent confusions a report lists.
CONFUSIONS = 6
#: The participant groups of a score: at the test distances, seen in training or never trained on;
#: at the training distances (the held-out repetitions), the same two.
GROUPS = ("seen_participants", "held_out_participants", "near_heldout", "near_held_out_participants")


def score(meta: dict[str, np.ndarray], pred: dict[str, np.ndarray], train_idx: np.ndarray,
          train_distances: Sequence[float], test_distances: Sequence[float]) -> dict[str, Any]:
    """Accuracies from saved predictions: all test-distance rows, per distance, per participant
    group (seen in training / never trained on) and the near held-out reference; per participant
    at the test distances, and the most frequent confusions ("true>answer": count) there of the
    participants never trained on."""
    idx = np.asarray(pred["index"], np.int64)
    true, answer = np.asarray(pred["true"]).astype(str), np.asarray(pred["pred"]).astype(str)
    ok = true == answer
    d = np.round(np.asarray(meta["distance_m"], float)[idx], 3)
    user = np.asarray(meta["participant"]).astype(str)
    seen_users = set(user[train_idx].tolist())
    u = user[idx]
    seen = np.isin(u, list(seen_users))
    far = np.isin(d, np.round(test_distances, 3))
    near = np.isin(d, np.round(train_distances, 3)) & ~far

    def acc(mask):
        return float(ok[mask].mean()) if mask.any() else None

    def block(mask):
        return {"test_mean": acc(mask), "num": int(mask.sum()),
                "per_distance": {key(v): acc(mask & (d == v)) for v in sorted(set(d[mask].tolist()))},
                "participants": sorted(set(u[mask].tolist()))}

    wrong = far & ~seen & ~ok
    pairs, counts = np.unique(np.char.add(np.char.add(true[wrong], ">"), answer[wrong]), return_counts=True)
    top = np.argsort(-counts, kind="stable")[:CONFUSIONS]
    return {"test_mean": acc(far), "num": int(far.sum()),
            "per_distance": {key(v): acc(far & (d == v)) for v in sorted(set(d[far].tolist()))},
            "per_participant": {p: acc(far & (u == p)) for p in sorted(set(u[far].tolist()))},
            "confusions": {str(pairs[i]): int(counts[i]) for i in top},
            "seen_participants": block(far & seen), "held_out_participants": block(far & ~seen),
            "near_heldout": block(near & seen), "near_held_out_participants": block(near & ~seen)}


def _mean_std(vals):
    v = [x for x in vals if x is not None]
    return (float(np.mean(v)), float(np.std(v))) if v else (None, None)


def aggregate(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean over seeds of every number of :func:`score`, std beside it."""
    def agg(blocks):
        out: dict[str, Any] = {}
        m, s = _mean_std([b["test_mean"] for b in blocks])
        out["test_mean"], out["test_std"] = m, s
        ds = sorted({k for b in blocks for k in b["per_distance"]}, key=float)
        out["per_distance"] = {k: _mean_std([b["per_distance"].get(k) for b in blocks])[0] for k in ds}
        out["per_distance_std"] = {k: _mean_std([b["per_distance"].get(k) for b in blocks])[1] for k in ds}
        out["num"] = blocks[0]["num"]
        if "participants" in blocks[0]:
            out["participants"] = blocks[0]["participants"]
        return out

    res = agg(runs)
    for g in GROUPS:
        if g in runs[0]:
            res[g] = agg([r[g] for r in runs])
    ps = sorted({p for r in runs for p in r.get("per_participant", {})})
    res["per_participant"] = {p: _mean_std([r["per_participant"].get(p) for r in runs])[0] for p in ps}
    pairs = {k for r in runs for k in r.get("confusions", {})}
    mean_count = {k: float(np.mean([r.get("confusions", {}).get(k, 0) for r in runs])) for k in pairs}
    res["confusions"] = dict(sorted(mean_count.items(), key=lambda kv: (-kv[1], kv[0]))[:CONFUSIONS])
    res["per_seed"] = runs
    return res
