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
