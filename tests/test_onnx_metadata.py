"""An exported ONNX model says what it is (classes, input spec, provenance), read by `onnx` alone."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest


@pytest.fixture(scope="module")
def onnx_file(tmp_path_factory):
    from waveman.pipeline import Pipeline

    pipe = Pipeline.default()
    path = tmp_path_factory.mktemp("onnx") / "model.onnx"
    pipe.export_onnx(path)
    return pipe, path


def test_metadata_props_read_back_with_onnx_alone(onnx_file):
    pipe, path = onnx_file
    code = ("import json, sys, onnx\n"
            "m = onnx.load(sys.argv[1])\n"
            "dims = [d.dim_param or d.dim_value for d in m.graph.input[0].type.tensor_type.shape.dim]\n"
            "print(json.dumps({'props': {p.key: p.value for p in m.metadata_props}, 'dims': dims,\n"
            "                  'out': m.graph.output[0].name,\n"
            "                  'modules': sorted(k for k in sys.modules if k.startswith('waveman'))}))\n")
    out = json.loads(subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True,
                                    check=True, timeout=120).stdout)
    props = out["props"]
    assert out["modules"] == []
    assert json.loads(props["classes"]) == list(pipe.classes) == ["wave", "beckon", "push", "swipe_left",
                                                                  "swipe_right", "none"]
    spec = json.loads(props["input_spec"])
    assert spec == pipe.spec.to_dict()
    shape = json.loads(props["input_shape"])
    assert shape == ["batch", *pipe.spec.shape] and shape[1] == len(spec["features"]["channels"])
    assert out["dims"][1:] == shape[1:]  # the graph's own input agrees with the declared spec
    assert props["model_name"] == "gesturenet" and float(props["confidence_threshold"]) == pipe.confidence_threshold
    prov = json.loads(props["provenance"])
    assert prov["producer"].startswith("waveman ") and prov["metadata"] == json.loads(json.dumps(pipe.metadata))


def test_the_labelled_graph_still_runs(onnx_file):
    import onnxruntime as ort

    pipe, path = onnx_file
    x = np.random.default_rng(0).random((2, *pipe.spec.shape), dtype=np.float32)
    prob = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(["prob"], {"input": x})[0]
    assert prob.shape == (2, len(pipe.classes))
    np.testing.assert_allclose(prob.sum(axis=1), 1.0, atol=1e-5)
