"""The alignment consistency report (``waveman features``) as Markdown tables."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def sweep_markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["| AlignConfig | usable | range err [cm] | worst position [cm] | azimuth err [deg] | elevation err [deg] | "
             "rt_centroid range err [cm] | NC unseen acc | CSI |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        name = f"{r['key']} = {r['value']}" + (" (default)" if r["default"] else "")
        lines.append(f"| {name} | {100 * r['usable']:.0f}% | {r['range_cm']:.1f} | "
                     f"{r.get('worst_range_cm', float('nan')):.1f} | {r['azimuth_deg']:.2f} | "
                     f"{r['elevation_deg']:.2f} | {r.get('centre_range_cm', float('nan')):.1f} | "
                     f"{100 * r['unseen_accuracy']:.1f}% | {r.get('CSI', float('nan')):.3f} |")
    return "\n".join(lines) + "\n"


def markdown(summary: dict[str, Any], title: str = "") -> str:
    """The summary as Markdown tables."""
    lines = [f"### {title}" if title else "", ""]
    lines.append(f"Samples: {summary['samples']}, usable after alignment: {100 * summary['usable_fraction']:.1f}%, "
                 f"channels {', '.join(summary['channels'])}, align + spectrograms "
                 f"{summary['align_ms_per_instance']:.2f} ms per instance (wall clock of this run; "
                 "benchmarks/bench_features.py measures it properly).\n")
    corr = summary["correlation_vs_P1"]
    positions = sorted({p for g in corr["raw"].values() for p in g})
    ref = summary.get("reference_position", "P1")
    lines.append(f"Mean correlation with the same gesture at {ref} (raw -> aligned):\n")
    lines.append("| gesture | " + " | ".join(positions) + " | mean |")
    lines.append("|---" * (len(positions) + 2) + "|")
    for g in sorted(corr["raw"]):
        cells, r_all, a_all = [], [], []
        for p in positions:
            r = corr["raw"][g].get(p, math.nan)
            a = corr["aligned"].get(g, {}).get(p, math.nan)
            r_all.append(r)
            a_all.append(a)
            cells.append(f"{r:.2f} -> {a:.2f}")
        lines.append(f"| {g} | " + " | ".join(cells) + f" | {np.nanmean(r_all):.2f} -> {np.nanmean(a_all):.2f} |")
    w = summary["correlation_within_P1"]
    mean_raw = np.nanmean([v for g in corr["raw"].values() for v in g.values()])
    mean_al = np.nanmean([v for g in corr["aligned"].values() for v in g.values()])
    lines.append(f"\nMean correlation across positions / between two samples at {ref}: raw {mean_raw:.2f} / {w['raw']:.2f} "
                 f"(ratio {mean_raw / w['raw']:.2f}), aligned {mean_al:.2f} / {w['aligned']:.2f} "
                 f"(ratio {mean_al / w['aligned']:.2f}).")
    if "aligned_raw_windows" in corr:
        arw = corr["aligned_raw_windows"]
        lines.append(f"\nThe same at equal bin widths (every picture in the raw preset's room-scale windows), mean "
                     f"over gestures of the correlation with {ref}:\n")
        lines.append("| position | raw | aligned, raw windows | aligned, canonical windows |\n|---|---|---|---|")
        for p in positions:
            vals = [np.nanmean([corr[k].get(g, {}).get(p, math.nan) for g in corr["raw"]])
                    for k in ("raw", "aligned_raw_windows", "aligned")]
            lines.append(f"| {p} | " + " | ".join(f"{v:.2f}" for v in vals) + " |")
        m_arw = np.nanmean([v for g in arw.values() for v in g.values()])
        lines.append(f"| mean | {mean_raw:.2f} | {m_arw:.2f} | {mean_al:.2f} |")
        lines.append(f"| within {ref} | {w['raw']:.2f} | {w['aligned_raw_windows']:.2f} | {w['aligned']:.2f} |")
    m, mm = summary["metrics"], summary.get("metrics_manifold")
    lines.append("\nConsistency metrics on the z-scored spectrograms" + (" and on the 2-D t-SNE manifold" if mm else "")
                 + ":\n\n| metric | raw | aligned |" + (" manifold raw | manifold aligned |" if mm else "")
                 + "\n|---|---|---|" + ("---|---|" if mm else ""))
    for k in ("IGD", "CentroidSpread", "CSI"):
        lines.append(f"| {k} | {m['raw'][k]:.3f} | {m['aligned'][k]:.3f} |"
                     + (f" {mm['raw'][k]:.3f} | {mm['aligned'][k]:.3f} |" if mm else ""))
    ue = summary.get("user_estimators") or {"user": {"hand": summary["position_error"]}}
    if any(pe for per_truth in ue.values() for pe in per_truth.values()):
        user_name = summary.get("align_config", {}).get("user_estimator", "user")
        names = {"user": f"{user_name} (Aligned.user)", "centre": "rt_centroid (Aligned.centre)"}
        lines.append("\nMedian user-position error |estimate - truth| per position; bias = median signed range "
                     "error. Truth `hand` = the dataset's distance_m/azimuth_deg/elevation_deg (simulator: "
                     "the hand centroid; mHomeGes: the folder's nominal distance and 0 deg), `motion` = the "
                     "simulator's motion_* power centroid of the moving body:\n")
        lines.append("| position | n | estimator | truth | range [cm] | range bias [cm] | azimuth [deg] | elevation [deg] |\n"
                     "|---|---|---|---|---|---|---|---|")
        for p in sorted({p for per_truth in ue.values() for pe in per_truth.values() for p in pe}):
            for est, per_truth in ue.items():
                if est == "centre" and user_name == "rt_centroid":
                    continue
                for t, pe in per_truth.items():
                    if p in pe:
                        e = pe[p]
                        lines.append(f"| {p} | {e['n']} | {names.get(est, est)} | {t} | {100 * e['range_m']:.1f} | "
                                     f"{100 * e.get('range_bias_m', math.nan):+.1f} | {e['azimuth_deg']:.2f} | "
                                     f"{e['elevation_deg']:.2f} |")
    tr = summary.get("lateral_travel_m", {})
    if tr:
        lines.append("\nMedian lateral travel of the swipes [m] (raw -> aligned); the sign must not flip:\n")
        lines.append("| gesture | " + " | ".join(positions_all := sorted({p for g in tr.values() for p in g})) + " |")
        lines.append("|---" * (len(positions_all) + 1) + "|")
        for g in sorted(tr):
            lines.append(f"| {g} | " + " | ".join(f"{tr[g][p]['raw']:+.2f} -> {tr[g][p]['aligned']:+.2f}"
                                                  for p in positions_all) + " |")
    nc = summary["nearest_centroid"]
    lines.append(f"\nNearest-centroid accuracy, trained at {', '.join(nc['train'])}, unseen-position mean: "
                 f"raw {100 * nc['raw']['unseen_accuracy']:.1f}%, aligned {100 * nc['aligned']['unseen_accuracy']:.1f}%"
                 + (f" (aligned in the raw preset's windows: {100 * nc['aligned_raw_windows']['unseen_accuracy']:.1f}%)"
                    if "aligned_raw_windows" in nc else "") + ".")
    return "\n".join(lines) + "\n"
