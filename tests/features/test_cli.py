import json

from .synth import samples
from waveman.cli import main
from waveman.io.dataset import write_dataset


def test_features_command_writes_figures_and_numbers(tmp_path):
    data = write_dataset(tmp_path / "synth.h5", samples(per_group=3))
    out = tmp_path / "out"
    rc = main(["features", "--data", str(data), "--out", str(out), "--method", "rigid", "--select-channels",
               "--gesture", "swipe_left"])
    assert rc == 0
    for name in ("fig4_spectrograms.png", "manifold.png", "features.json", "features.md"):
        assert (out / name).stat().st_size > 0
    s = json.loads((out / "features.json").read_text())
    assert s["samples"] == 5 * 6 * 3 and s["usable_fraction"] == 1.0
    # the synthetic positions are rigid copies: alignment must raise correlation and cut the metrics
    for g, per in s["correlation_vs_P1"]["aligned"].items():
        for p, v in per.items():
            assert v > s["correlation_vs_P1"]["raw"][g][p], (g, p)
    for k in ("IGD", "CentroidSpread", "CSI"):
        assert s["metrics"]["aligned"][k] < s["metrics"]["raw"][k]
        # the same on the plotted t-SNE manifold
        assert 0 <= s["metrics_manifold"]["aligned"][k] < s["metrics_manifold"]["raw"][k] <= 1
    for p, e in s["position_error"].items():
        assert e["range_m"] < 0.05 and e["azimuth_deg"] < 2 and e["elevation_deg"] < 2, (p, e)
    assert len(s["channel_triples"]) == 35
    assert s["correlation_within_P1"]["aligned"] > s["correlation_within_P1"]["raw"] - 0.5  # defined, finite
    for g, per in s["lateral_travel_m"].items():  # synthetic swipes: +-0.5 m, sign kept by alignment
        sign = -1 if g == "swipe_left" else 1
        assert all(sign * v["aligned"] > 0.4 and sign * v["raw"] > 0 for v in per.values()), (g, per)


def test_features_sweep(tmp_path):
    data = write_dataset(tmp_path / "synth.h5", samples(per_group=2, gestures=("push", "swipe_left")))
    out = tmp_path / "out"
    assert main(["features", "--data", str(data), "--out", str(out), "--sweep", "--no-figures",
                 "--weight", "amplitude"]) == 0
    s = json.loads((out / "features.json").read_text())
    assert s["weight"] == "amplitude" and len(s["sweep"]) >= 15
    assert sum(r["default"] for r in s["sweep"]) == 8  # one default row per swept parameter


def test_features_command_bad_input(tmp_path, capsys):
    assert main(["features", "--data", str(tmp_path / "missing.h5"), "--out", str(tmp_path / "o")]) == 2
    data = write_dataset(tmp_path / "s.h5", samples(per_group=1, gestures=("push", "wave")))
    assert main(["features", "--data", str(data), "--out", str(tmp_path / "o"), "--channels", "RT,QQ"]) == 2
    assert "QQ" in capsys.readouterr().err
    assert main(["features", "--data", str(data), "--out", str(tmp_path / "o"), "--train", "P9"]) == 2
    assert "P9" in capsys.readouterr().err


def _write_mhomeges(root, rng):
    """A tiny folder in the mHomeGes layout: 2 distances x 2 gestures x 1 user, 3 repetitions each."""
    import gzip

    from .synth import canonical_instance, place

    for d in (1.2, 2.55):
        folder = root / f"longGes_{d:g}m" / "801"
        folder.mkdir(parents=True)
        for g, src in (("push", "push"), ("up", "swipe_left")):
            lines = ["Frame #,# Obj,X,Y,Z,Doppler,Intensity"]
            frame = 0
            for rep in range(3):
                for f in place(canonical_instance(src, num_frames=12, points_per_frame=15, rng=rng), d, 0.0, 0.0):
                    frame += 1
                    for k in range(len(f)):
                        lines.append(f"{frame},{len(f)},{f.x[k]:.4f},{f.y[k]:.4f},{f.z[k]:.4f},"
                                     f"{f.velocity[k]:.4f},{100 * f.amplitude[k]:.1f}")
                frame += 20  # the volunteer holds still: a gap of missing frames
            with gzip.open(folder / f"point_801_{d:g}m_{g}.csv.gz", "wt") as fh:
                fh.write("\n".join(lines) + "\n")


def test_features_command_reads_mhomeges(tmp_path):
    import numpy as np

    _write_mhomeges(tmp_path / "mhg", np.random.default_rng(0))
    out = tmp_path / "out"
    assert main(["features", "--mhomeges", str(tmp_path / "mhg"), "--distances", "1.2,2.55", "--out", str(out),
                 "--train", "1.2m", "--no-figures"]) == 0
    s = json.loads((out / "features.json").read_text())
    # 2 distances x 2 gestures x 3 repetitions, less the last segment of each file (the loader takes it
    # for the volunteer stopping the recording)
    assert s["samples"] == 2 * 2 * (3 - 1) and s["usable_fraction"] == 1.0
    assert s["dataset"]["distances"] == [1.2, 2.55] and s["reference_position"] == "1.2m"
    assert set(s["correlation_vs_P1"]["raw"]["push"]) == {"2.55m"}
    ue = s["user_estimators"]
    assert set(ue) == {"user", "fastest", "centre"} and "motion" not in ue["user"]
    bias = {e: {p: ue[e]["hand"][p]["range_bias_m"] for p in ("1.2m", "2.55m")} for e in ue}
    for e, b in bias.items():  # every estimate tracks the folder distance
        assert abs(b["2.55m"] - b["1.2m"]) < 0.05, (e, b)
    # the synthetic gestures are blobs centred on the folder distance: the centroid finds it, the
    # default "front" estimate the blob's near edge, in front of it
    assert all(abs(v) < 0.05 for v in bias["centre"].values()), bias
    assert all(-0.15 < v < 0 for v in bias["user"].values()), bias
    assert s["position_error"]["1.2m"] == ue["user"]["hand"]["1.2m"]
    assert "1.2m" in (out / "features.md").read_text()
