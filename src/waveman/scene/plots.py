"""Pictures of samples and of the room (matplotlib figures drawn without pyplot, so no global backend)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..io.dataset import Sample
from ..radar.config import RadarConfig
from ..radar.pointcloud import concatenate
from .room import DEFAULT_CLUTTER
from .scenario import Scenario


def draw_sample(sample: Sample, out: str | Path, title: str = "") -> Path:
    """3-D point cloud of all frames coloured by time, the per-frame centroid trajectory, and
    range / Doppler over time."""
    frames = sample.frames
    cloud = concatenate(frames)
    t = np.concatenate([np.full(len(f), f.timestamp) for f in frames]) if len(cloud) else np.zeros(0)
    fig = Figure(figsize=(11, 4.2))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    if len(cloud):
        sc = ax.scatter(cloud.x, cloud.y, cloud.z, c=t, cmap="viridis", s=6)
        cents = np.array([f.xyz.mean(axis=0) for f in frames if len(f)])
        ax.plot(cents[:, 0], cents[:, 1], cents[:, 2], color="red", lw=1.5, label="centroid per frame")
        fig.colorbar(sc, ax=ax, shrink=0.6, pad=0.15, label="time [s]")
        ax.legend(loc="upper left", fontsize=7)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title("point cloud (radar frame)", fontsize=9)
    ax2 = fig.add_subplot(1, 3, 2)
    ax3 = fig.add_subplot(1, 3, 3)
    if len(cloud):
        ax2.scatter(t, cloud.range, s=4, c=cloud.snr, cmap="magma")
        ax3.scatter(t, cloud.velocity, s=4, c=cloud.snr, cmap="magma")
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("range [m]")
    ax3.set_xlabel("time [s]")
    ax3.set_ylabel("radial velocity [m/s] (+ away)")
    m = sample.meta
    head = (f"{m.get('gesture', '?')} at {m.get('position', '?')} ({m.get('distance_m', float('nan')):.2f} m, "
            f"{m.get('azimuth_deg', float('nan')):.0f} deg az, {m.get('elevation_deg', float('nan')):.0f} deg el), "
            f"{m.get('participant', '?')}, {m.get('fidelity', '?')}; "
            f"{len(cloud) / max(len(frames), 1):.1f} points/frame")
    fig.suptitle((title + "\n" if title else "") + head, fontsize=9)
    return _save(fig, out)


def draw_room(scenario: Scenario, out: str | Path) -> Path:
    """Top view of the room: the radar, its field of view and range, clutter, positions P1-P6
    (and the free-position area)."""
    cfg = RadarConfig.preset(scenario.radar.preset)
    fig = Figure(figsize=(6.5, 6))
    ax = fig.subplots()
    fov = math.radians(cfg.element_beamwidth_deg / 2)
    rmax = cfg.max_range
    a = np.linspace(-fov, fov, 100)
    ax.fill(np.r_[0, rmax * np.sin(a), 0], np.r_[0, rmax * np.cos(a), 0], color="tab:blue", alpha=0.08,
            label=f"field of view +-{math.degrees(fov):.0f} deg, {rmax:.1f} m")
    fp = scenario.free_positions
    if fp.count:
        lo, hi = map(math.radians, fp.azimuth_deg)
        aa = np.linspace(lo, hi, 60)
        d0, d1 = fp.distance_m
        ax.fill(np.r_[d0 * np.sin(aa), d1 * np.sin(aa[::-1])], np.r_[d0 * np.cos(aa), d1 * np.cos(aa[::-1])],
                color="tab:green", alpha=0.10, label="free positions")
    cl = np.asarray(DEFAULT_CLUTTER)
    ax.scatter(cl[:, 0], cl[:, 1], marker="s", color="grey", s=25, label="static clutter")
    for p in scenario.positions:
        az = math.radians(p.azimuth_deg)
        x, y = p.distance_m * math.sin(az), p.distance_m * math.cos(az)
        ax.scatter([x], [y], s=80, marker="o" if p.posture == "standing" else "^",
                   color="tab:red" if p.posture == "standing" else "tab:orange")
        ax.annotate(f"{p.name}\n{p.distance_m:g} m, {p.azimuth_deg:+g} deg\n{p.posture}", (x, y),
                    textcoords="offset points", xytext=(8, -4), fontsize=7)
        ax.arrow(x, y, -0.3 * x / max(math.hypot(x, y), 1e-9), -0.3 * y / max(math.hypot(x, y), 1e-9),
                 head_width=0.08, color="k", lw=0.5)
    ax.scatter([0], [0], marker="*", s=200, color="k", label=f"radar ({scenario.radar.height_m} m high)")
    ax.annotate("+x = user's left (user faces the radar)", (0.2, 0.15), fontsize=7)
    ax.set_xlim(-4.3, 4.3)
    ax.set_ylim(-0.3, 6.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (radar's right)")
    ax.set_ylabel("y [m] (boresight)")
    ax.set_title(f"scenario {scenario.name!r}: top view (circles standing, triangles seated)", fontsize=9)
    ax.legend(loc="upper right", fontsize=7)
    return _save(fig, out)


def position_stats(ds) -> str:
    """Markdown table per position of a dataset: samples, points per frame (active frames),
    median SNR, hand-centroid truth and the median |velocity| of moving points."""
    rows = ["| position | samples | points/frame | median SNR dB | hand range m | hand az deg | hand el deg |",
            "|---|---|---|---|---|---|---|"]
    pos = ds.meta["position"]
    names = [p for p in dict.fromkeys(pos)]
    for name in names:
        idx = np.flatnonzero((pos == name) & (ds.meta["kind"] == "gesture"))
        if not len(idx):
            continue
        pts, frames, snr = 0, 0, []
        for i in idx[:: max(1, len(idx) // 200)]:
            s = ds[int(i)]
            a, b = int(s.meta.get("onset_frame", 0)), int(s.meta.get("offset_frame", len(s.frames) - 1))
            act = s.frames[a:b + 1]
            pts += sum(len(f) for f in act)
            frames += len(act)
            snr.extend(float(v) for f in act for v in f.snr)
        rows.append(f"| {name} | {len(idx)} | {pts / max(frames, 1):.2f} | {np.median(snr) if snr else float('nan'):.1f} | "
                    f"{np.median(ds.meta['distance_m'][idx]):.2f} | {np.median(ds.meta['azimuth_deg'][idx]):.1f} | "
                    f"{np.median(ds.meta['elevation_deg'][idx]):.1f} |")
    return "\n".join(rows)


def _save(fig, out) -> Path:
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    return out
