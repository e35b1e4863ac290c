import json


from waveman.cli import main


def test_train_then_export(dataset_path, tmp_path, capsys):
    out = tmp_path / "runs" / "q"
    rc = main(["train", "--data", str(dataset_path), "--train-positions", "P1,P3,P5", "--method", "baseline",
               "--out", str(out), "--preset", "quick", "--epochs", "2", "--threads", "1", "--quiet"])
    assert rc == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["train"]["method"] == "baseline" and cfg["train"]["epochs"] == 2
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["per_position"]) == {"P2", "P4", "P6"}
    rc = main(["export", str(out / "model.wvm"), "--onnx", str(tmp_path / "m.onnx")])
    assert rc == 0 and (tmp_path / "m.onnx").stat().st_size > 1000
    assert "max |dp|" in capsys.readouterr().out


def test_train_rejects_unknown_positions(dataset_path, tmp_path, capsys):
    rc = main(["train", "--data", str(dataset_path), "--train-positions", "P9", "--out", str(tmp_path / "x")])
    assert rc == 2 and "P9" in capsys.readouterr().err


def test_train_on_twin_and_recordings_uses_the_iwr1443_spec(tmp_path, capsys):
    """A twin and an imported recording of the same radar train together; the bundle featurises
    with the IWR1443 windows and records the radar; another radar's file is refused."""
    from pathlib import Path

    from waveman.io.dataset import open_dataset
    from waveman.methods import mhomeges_spec
    from waveman.pipeline import Pipeline
    from waveman.train.config import REAL_RECIPE

    fix = Path(__file__).parents[1] / "fixtures" / "mhomeges"
    twin, real = tmp_path / "twin.h5", tmp_path / "real.h5"
    assert main(["simulate", "--preset", "mhomeges-twin-tiny", "--out", str(twin), "--workers", "1", "--quiet"]) == 0
    assert main(["import", "mhomeges", str(fix), "--out", str(real), "--no-reject"]) == 0
    out = tmp_path / "runs" / "tr"
    rc = main(["train", "--data", str(twin), "--data", str(real), "--out", str(out), "--preset", "quick",
               "--epochs", "1", "--threads", "1", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    joined = open_dataset(out / "data.h5", in_memory=False)
    assert len(joined) == len(open_dataset(twin, in_memory=False)) + len(open_dataset(real, in_memory=False))
    assert "handedness" not in joined.meta                 # a twin-only column is left out
    pipe = Pipeline.load(out / "model.wvm")
    # an IWR1443 dataset trains the real-data recipe: five channels with the session SNR, session statistics
    assert pipe.spec.key() == mhomeges_spec("alignment", REAL_RECIPE["channels"]).key()
    assert pipe.adaptive and pipe.session_prior["snr_histogram"] is not None and pipe.enhancer is None
    assert pipe.metadata["train"]["adapt"] == "online" and pipe.metadata["train"]["augment"]["keep"] == [0.1, 1.0]
    assert pipe.radar == "iwr1443" and abs(pipe.frame_period_s - 0.1) < 1e-9
    rc = main(["train", "--data", str(real), "--recipe", "method", "--method", "ours", "--out", str(tmp_path / "m"),
               "--preset", "quick", "--epochs", "1", "--no-enhance", "--threads", "1", "--quiet"])
    pipe = Pipeline.load(tmp_path / "m" / "model.wvm")
    assert rc == 0 and pipe.spec.key() == mhomeges_spec("ours").key() and not pipe.adaptive
    other = tmp_path / "paper.h5"
    assert main(["simulate", "--preset", "tiny", "--out", str(other), "--workers", "1", "--quiet"]) == 0
    capsys.readouterr()
    rc = main(["train", "--data", str(twin), "--data", str(other), "--out", str(tmp_path / "x"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "different radars" in err[0]


def test_reject_only_positions_and_sessions():
    """Daily motions recorded at no gesture position train the reject class whatever the training
    positions; a session is a participant at a position."""
    import numpy as np

    from waveman.train.cli import reject_only_positions, sessions

    meta = {"position": np.array(["1.2m", "1.2m", "dailyRandom", "3m", "3m"]),
            "label": np.array(["push", "none", "none", "none", "none"]),
            "participant": np.array(["U1", "U1", "U1", "U2", "U2"])}
    assert reject_only_positions(meta) == ["3m", "dailyRandom"]
    assert list(sessions(meta)) == ["U1@1.2m", "U1@1.2m", "U1@dailyRandom", "U2@3m", "U2@3m"]
    del meta["participant"]
    assert list(sessions(meta)) == ["1.2m", "1.2m", "dailyRandom", "3m", "3m"]
