"""A .wvm bundle read without WaveMan's code: torch.load(weights_only=True) alone, and `waveman inspect`."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from importlib import resources

import pytest

from waveman import cli
from waveman.io import inspect_cli
from waveman.io.bundle_info import inspect_bundle

BUNDLE = resources.files("waveman") / "assets" / "default.wvm"


@pytest.fixture(scope="module")
def bundle():
    if not BUNDLE.is_file():
        pytest.fail("the bundled default model is missing (make model)")
    return str(BUNDLE)


def test_torch_load_alone_reads_the_documented_layout(bundle):
    code = ("import json, sys, torch\n"
            "b = torch.load(sys.argv[1], weights_only=True, map_location='cpu')\n"
            "print(json.dumps({'keys': sorted(b), 'format': b['format'], 'version': b['format_version'],\n"
            "                  'classes': json.loads(b['classes_json']), 'model': b['model_name'],\n"
            "                  'spec_shape': [len(json.loads(b['spec_json'])['features']['channels'])],\n"
            "                  'params': sum(v.numel() for v in b['model_state'].values()),\n"
            "                  'modules': sorted(m for m in sys.modules if m.startswith('waveman'))}))\n")
    out = json.loads(subprocess.run([sys.executable, "-c", code, bundle], capture_output=True, text=True,
                                    check=True, timeout=120).stdout)
    assert out["modules"] == []  # not one WaveMan module was imported to read it
    assert out["keys"] == sorted(["format", "format_version", "spec_json", "classes_json", "model_name",
                                  "model_kwargs_json", "model_state", "enhancer_kwargs_json", "enhancer_state",
                                  "confidence_threshold", "metadata_json"])
    assert (out["format"], out["version"]) == ("waveman-bundle", 1)
    assert out["classes"] == ["wave", "beckon", "push", "swipe_left", "swipe_right", "none"]
    info = inspect_bundle(bundle)
    assert info["states"]["model_state"]["parameters"] == out["params"] > 0


def test_inspect_prints_format_classes_spec_sizes_and_metadata(bundle, capsys, monkeypatch):
    monkeypatch.setattr(cli, "STAGES", (inspect_cli,))  # only the stage under test
    assert cli.main(["inspect", bundle]) == 0
    text = capsys.readouterr().out
    assert "waveman-bundle format 1" in text
    assert "classes:    wave, beckon, push, swipe_left, swipe_right, none" in text
    info = inspect_bundle(bundle)
    s = info["states"]["model_state"]
    assert f"model_state: {s['tensors']} tensors, {s['parameters']} parameters, {s['bytes']} bytes" in text
    # float32 weights take 4 bytes a value, the batch-norm counters (int64) 8
    size = {"float32": 4, "int64": 8}
    assert s["bytes"] == sum(size[t["dtype"]] * math.prod(t["shape"]) for t in s["shapes"].values())
    assert any(t["dtype"] == "int64" for t in s["shapes"].values())
    assert cli.main(["inspect", "--json", bundle]) == 0
    as_json = json.loads(capsys.readouterr().out)
    assert as_json["spec"] == info["spec"] and as_json["metadata"] == info["metadata"]
    assert as_json["model_name"] == "gesturenet"


@pytest.mark.parametrize("make, message", [
    (lambda d: d, "is a folder"),
    (lambda d: d / "missing.wvm", "no such model bundle"),
    (lambda d: (d / "x.wvm").write_bytes(b"\x89HDF\r\n\x1a\n...") and d / "x.wvm", "not a WaveMan model bundle"),
])
def test_inspect_bad_input_is_one_line(tmp_path, capsys, monkeypatch, make, message):
    monkeypatch.setattr(cli, "STAGES", (inspect_cli,))
    path = make(tmp_path)
    assert cli.main(["inspect", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("waveman inspect: error: ") and message in err[0], err
    assert "weights_only=False" not in err[0]
