"""The deployable gesture recogniser: FeatureSpec (alignment + spectrograms) + optional Enhancer
+ classifier + label names, saved as one ``.wvm`` file.

Bundle format (``FORMAT_VERSION`` 1): a ``torch.save`` of a plain dict holding only tensors,
strings and numbers — configs, labels and metadata as JSON strings, weights as state dicts —
read back with ``torch.load(weights_only=True)``, so loading never runs arbitrary pickle code::

    format            "waveman-bundle"
    format_version    1
    spec_json         FeatureSpec.to_dict()
    classes_json      ["wave", ..., "none"?]
    model_name        registry name;  model_kwargs_json; model_state
    enhancer_kwargs_json ("null" without enhancer); enhancer_state
    confidence_threshold
    metadata_json     training metadata: data hash, seed, git revision, metrics, configs
    session_prior_state (optional) a model trained on session-referenced inputs (``train.adapt="online"``):
                      ``mean_input`` (C, H, T), the mean referenced training input, and ``snr_histogram`` (H,)
                      with an ST channel, the mean raw SNR histogram, and ``class_means`` (K, C, H, T), the
                      class templates (:class:`~waveman.features.session.RunningSession`); optionally
                      ``anchor_inputs`` (N, C, H, T) float16 session-centred training rows and ``anchor_labels``
                      (N,), the labelled anchors of the runtime's self-training (:mod:`waveman.runtime.adapt`)
    calibration_state (optional) a personal recalibration of the answers (``waveman enroll``): ``weight`` (K, K)
                      and ``bias`` (K,), p' = softmax(weight @ log p + bias), and for an adaptive bundle
                      ``session_mean`` (C, H, T), the person's session mean; calibration_json says whose

``Pipeline.predict(frames)`` never raises for bad instances: too few frames, no points or an
unusable alignment give ``Prediction(label="none", usable=False, reason=...)``.
"""

from __future__ import annotations

import io
import json
import logging
import os
import warnings
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import onnx
import onnxruntime as ort
import torch

from . import __version__
from .features.featurize import Featurized, featurize
from .features.session import RunningSession
from .features.spec import FeatureSpec
from .io.bundle_info import FORMAT, BundleError, load_raw
from .labels import NONE
from .models.enhancer import Enhancer
from .models.registry import create

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
#: The arrays of a personal recalibration (``waveman enroll``; the rest of it is JSON).
CALIBRATION_ARRAYS = ("weight", "bias", "session_mean")
#: The bundles shipped in ``waveman/assets`` (``--model NAME``) and the command that makes each.
BUNDLED = {"default": "make model", "mhomeges": "make model-mhomeges MHOMEGES=PATH"}


@dataclass
class Prediction:
    """One answer. ``label`` is ``"none"`` for rejected or unusable input; ``user`` comes from the
    alignment (UserPosition: range_m, azimuth_deg, elevation_deg, x, y, z) or is None."""

    label: str
    confidence: float
    probabilities: dict[str, float] = field(default_factory=dict)
    user: Any = None
    usable: bool = True
    reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"label": self.label, "confidence": self.confidence, "probabilities": dict(self.probabilities),
                "user": self.user.to_dict() if self.user is not None else None, "usable": self.usable,
                "reason": self.reason}


class _Graph:
    """softmax(classifier(enhancer(x))) as one torch module (what ONNX export writes)."""

    @staticmethod
    def build(model, enhancer):
        class Graph(torch.nn.Module):
            def __init__(self):
                super().__init__()
                self.enhancer = enhancer if enhancer is not None else torch.nn.Identity()
                self.classifier = model

            def forward(self, x):
                return torch.softmax(self.classifier(self.enhancer(x)), dim=1)

        return Graph().eval()


#: Frame periods further apart than this fraction are another rate (serve refuses, evaluation
#: resamples or refuses).
FRAME_PERIOD_TOLERANCE = 0.10

class Pipeline:
    """Instance (list of PointCloud) -> :class:`Prediction`. ``backend`` ``"torch"`` or ``"onnx"``."""

    def __init__(self, spec, model, classes: Sequence[str], enhancer=None, *, model_name: str = "gesturenet",
                 model_kwargs: dict | None = None, enhancer_kwargs: dict | None = None,
                 confidence_threshold: float = 0.0, metadata: dict | None = None, backend: str = "torch",
                 num_threads: int | None = None, onnx_path: str | Path | None = None,
                 session_prior: dict[str, np.ndarray] | None = None,
                 calibration: dict[str, Any] | None = None):
        if backend not in ("torch", "onnx"):
            raise ValueError(f"backend: {backend!r} is not one of ['torch', 'onnx']")
        st = spec.kind == "spectrum" and spec.features.snr_reference != "none"
        if st and session_prior is None:
            raise ValueError(f"features.snr_reference={spec.features.snr_reference!r}: the model expects SNR "
                             "referenced to its session; the bundle holds no session statistics to start from")
        if session_prior is not None and enhancer is not None:
            raise ValueError("a model of session-referenced inputs goes without the enhancer")
        #: The training statistics a session starts from (None: a model of absolute inputs).
        self.session_prior = None
        if session_prior is not None:
            mean = np.asarray(session_prior["mean_input"], np.float32)
            hist = session_prior.get("snr_histogram")
            if mean.shape != tuple(spec.shape) or (st and (hist is None or np.shape(hist) != (spec.shape[1],))):
                raise ValueError(f"session prior: mean input {mean.shape} / SNR histogram "
                                 f"{None if hist is None else np.shape(hist)} do not fit the input {spec.shape}")
            cm = session_prior.get("class_means")
            if cm is not None and np.shape(cm) != (len(classes), *spec.shape):
                raise ValueError(f"session prior: class means of shape {np.shape(cm)}, expected "
                                 f"({len(classes)}, {', '.join(map(str, spec.shape))})")
            ax, ay = session_prior.get("anchor_inputs"), session_prior.get("anchor_labels")
            if (ax is None) != (ay is None) or (ax is not None and (
                    np.shape(ax)[1:] != tuple(spec.shape) or np.shape(ay) != (len(ax),)
                    or not ((0 <= np.asarray(ay)) & (np.asarray(ay) < len(classes))).all())):
                raise ValueError(f"session prior: anchors of shape {None if ax is None else np.shape(ax)} with labels "
                                 f"{None if ay is None else np.shape(ay)}, expected (N, {', '.join(map(str, spec.shape))})"
                                 f" and (N,) class indexes below {len(classes)}")
            self.session_prior = {"mean_input": mean,
                                  "snr_histogram": np.asarray(hist, np.float64) if st else None,
                                  "class_means": None if cm is None else np.asarray(cm, np.float32),
                                  "anchor_inputs": None if ax is None else np.asarray(ax, np.float16),
                                  "anchor_labels": None if ay is None else np.asarray(ay, np.int64)}
        self.calibration = None
        if calibration is not None:
            w, b = np.asarray(calibration["weight"], np.float64), np.asarray(calibration["bias"], np.float64)
            k = len(classes)
            if w.shape != (k, k) or b.shape != (k,):
                raise ValueError(f"calibration: weight {w.shape} and bias {b.shape}, expected ({k}, {k}) and ({k},)")
            self.calibration = {**calibration, "weight": w, "bias": b}
            if calibration.get("session_mean") is not None:
                m = np.asarray(calibration["session_mean"], np.float32)
                if m.shape != tuple(spec.shape):
                    raise ValueError(f"calibration: session mean of shape {m.shape}, the input is {spec.shape}")
                self.calibration["session_mean"] = m
        # inference runs on the CPU (edge hub); a GPU-trained model is moved here
        self.spec, self.model = spec, model.cpu().eval()
        self.enhancer = enhancer.cpu().eval() if enhancer is not None else None
        self.classes = [str(c) for c in classes]
        self.model_name, self.model_kwargs = model_name, dict(model_kwargs or {})
        self.enhancer_kwargs = dict(enhancer_kwargs) if enhancer_kwargs is not None else None
        self.confidence_threshold = float(confidence_threshold)
        self.metadata = dict(metadata or {})
        self.backend, self.num_threads = backend, num_threads
        self._graph = _Graph.build(self.model, self.enhancer)
        self._ort = None
        if backend == "onnx":
            self._ort = self._onnx_session(onnx_path)

    @property
    def labels(self) -> list[str]:
        """The gesture labels the model can answer (without ``"none"``)."""
        return [c for c in self.classes if c != NONE]

    @property
    def radar(self) -> str | None:
        """The radar preset the model was trained for (None when the bundle records none)."""
        radar = self.metadata.get("radar")
        return radar.get("name") if isinstance(radar, dict) else None

    @property
    def frame_period_s(self) -> float | None:
        """The frame period the model was trained for [s] (None when the bundle records none)."""
        radar = self.metadata.get("radar") if isinstance(self.metadata.get("radar"), dict) else {}
        for v in (self.metadata.get("frame_period_s"), radar.get("frame_period_s")):
            if isinstance(v, (int, float)) and v > 0:
                return float(v)
        return None

    def frame_period_differs(self, source_period_s: float) -> bool:
        """Whether frames at ``source_period_s`` come at another rate than the model was trained for
        (more than :data:`FRAME_PERIOD_TOLERANCE` apart; False when the bundle records none)."""
        mine = self.frame_period_s
        return mine is not None and abs(source_period_s - mine) / mine > FRAME_PERIOD_TOLERANCE

    def check_frame_period(self, source_period_s: float) -> None:
        """ValueError when :meth:`frame_period_differs`: the model's Doppler and time axes would not
        mean the same."""
        if self.frame_period_differs(source_period_s):
            raise ValueError(f"the model was trained for {self.radar or 'a radar'} at {self.frame_period_s:g} s frames; "
                             f"the source gives {source_period_s:g} s frames; use a model trained for this radar")

    @property
    def adaptive(self) -> bool:
        """Whether the model reads session-referenced inputs (``train.adapt="online"``): served with
        ``--adapt online`` it answers with each session's statistics, otherwise with the training set's."""
        return self.session_prior is not None

    def new_session(self, prior_rows: float, capacity: int) -> RunningSession:
        """Empty running statistics of one session, starting from the training set's (adaptive bundles)."""
        if self.session_prior is None:
            raise ValueError("this bundle's model reads absolute inputs; it has no session statistics to adapt")
        st = self.spec.features.channels.index("ST") if self.session_prior["snr_histogram"] is not None else None
        return RunningSession(self.session_prior["mean_input"], self.session_prior["snr_histogram"], st,
                              prior_rows, capacity, self.session_prior["class_means"])

    # -- inference ------------------------------------------------------------------------------
    def probabilities(self, x: np.ndarray, model=None, calibrate: bool = True) -> np.ndarray:
        """(N, K) class probabilities of model inputs ``x`` (N, *spec.shape), as prepared for the model
        (an adaptive bundle's inputs referenced to their session). ``model``: another classifier of the
        same shape (a session's AdaBN copy), run on torch, or :meth:`compile`'s runner of one.
        ``calibrate``: through the bundle's personal recalibration, if it has one."""
        x = np.ascontiguousarray(x, dtype=np.float32)
        if model is not None and not isinstance(model, torch.nn.Module):  # a compiled runner
            prob = model(x)
        elif model is not None:
            if self.num_threads:
                torch.set_num_threads(self.num_threads)
            with torch.inference_mode():
                prob = torch.softmax(model(torch.from_numpy(x)), dim=1).numpy()
        elif self._ort is not None:
            prob = self._ort.run(None, {"input": x})[0]
        else:
            if self.num_threads:
                torch.set_num_threads(self.num_threads)
            with torch.inference_mode():
                prob = self._graph(torch.from_numpy(x)).numpy()
        return self.recalibrate(prob) if calibrate else prob

    def compile(self, model: torch.nn.Module):
        """A runner of classifier ``model`` (a session's AdaBN copy of this bundle's) for
        :meth:`probabilities`: ``x -> softmax(model(x))`` on this pipeline's backend, onnxruntime
        (exported here, some 100 ms: off the decision path) or torch."""
        if self.backend != "onnx" or self.enhancer is not None:
            return model
        buf = io.BytesIO()
        graph = _Graph.build(model, None)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the exporter's tracing chatter
            torch.onnx.export(graph, (torch.zeros(1, *self.spec.shape),), buf, input_names=["input"],
                              output_names=["prob"], dynamic_axes={"input": {0: "batch"}, "prob": {0: "batch"}},
                              opset_version=17, dynamo=False)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(self.num_threads or 1)
        opts.inter_op_num_threads = 1
        session = ort.InferenceSession(buf.getvalue(), opts, providers=["CPUExecutionProvider"])
        session.run(None, {"input": np.zeros((1, *self.spec.shape), np.float32)})  # its first run allocates
        return lambda x: session.run(None, {"input": x})[0]

    def recalibrate(self, prob: np.ndarray) -> np.ndarray:
        """``prob`` (N, K) through the bundle's personal recalibration, if it has one."""
        if self.calibration is None:
            return prob
        z = np.log(np.clip(np.asarray(prob, np.float64), 1e-6, None)) @ self.calibration["weight"].T \
            + self.calibration["bias"]
        z = np.exp(z - z.max(axis=1, keepdims=True))
        return (z / z.sum(axis=1, keepdims=True)).astype(np.float32)

    def featurize(self, frames) -> Featurized:
        """The model input of one instance, before any session reference."""
        return featurize(frames, self.spec)

    def answer(self, prob: np.ndarray, f: Featurized) -> Prediction:
        """The :class:`Prediction` of probabilities ``prob`` (K,) of featurised instance ``f``."""
        if not np.isfinite(prob).all():
            return Prediction(NONE, 0.0, {}, f.user, False, "model output not finite")
        return self._answer(prob, f)

    def _answer(self, prob: np.ndarray, f) -> Prediction:
        k = int(prob.argmax())
        conf = float(prob[k])
        label = self.classes[k]
        reason = ""
        if conf < self.confidence_threshold:
            label, reason = NONE, f"confidence {conf:.2f} below {self.confidence_threshold:.2f}"
        elif label == NONE:
            reason = "reject class"
        return Prediction(label, conf, {c: float(p) for c, p in zip(self.classes, prob)}, f.user, True, reason)

    def predict(self, frames) -> Prediction:
        return self.predict_batch([frames])[0]

    def predict_batch(self, instances: Sequence) -> list[Prediction]:
        """Answers of instances one by one; an adaptive bundle answers each with the training set's
        session statistics (no session adaptation: that is :mod:`waveman.runtime.adapt`)."""
        feats = [featurize(frames, self.spec) for frames in instances]
        ok = [i for i, f in enumerate(feats) if f.usable]
        out: list[Prediction | None] = [None] * len(feats)
        if ok:
            x = np.stack([feats[i].x for i in ok])
            if self.session_prior is not None:
                x = self.new_session(1.0, 1).prepare(x)
            prob = self.probabilities(x)
            for j, i in enumerate(ok):
                out[i] = self.answer(prob[j], feats[i])
        for i, f in enumerate(feats):
            if out[i] is None:
                out[i] = Prediction(NONE, 0.0, {}, f.user, False, f.reason)
        return out  # type: ignore[return-value]

    # -- ONNX -------------------------------------------------------------------------------------
    def export_onnx(self, path: str | Path | None = None, opset: int = 17) -> bytes:
        """Enhancer + classifier + softmax as one ONNX graph (input ``input`` (N, *shape), output ``prob``).

        The model's ``metadata_props`` say what it is to any ONNX tool: ``classes`` (JSON list,
        the order of ``prob``), ``input_spec`` (the FeatureSpec as JSON), ``input_shape`` (JSON,
        ``"batch"`` first), ``model_name``, ``confidence_threshold`` and ``provenance`` (JSON:
        the WaveMan version and the bundle's training metadata).
        """
        buf = io.BytesIO()
        dummy = torch.zeros(1, *self.spec.shape)
        torch.onnx.export(self._graph, (dummy,), buf, input_names=["input"], output_names=["prob"],
                          dynamic_axes={"input": {0: "batch"}, "prob": {0: "batch"}}, opset_version=opset,
                          dynamo=False)
        graph = onnx.load_from_string(buf.getvalue())
        onnx.helper.set_model_props(graph, {
            "classes": json.dumps(list(self.classes)),
            "input_spec": json.dumps(self.spec.to_dict()),
            "input_shape": json.dumps(["batch", *[int(n) for n in self.spec.shape]]),
            "model_name": self.model_name,
            "confidence_threshold": repr(float(self.confidence_threshold)),
            "provenance": json.dumps({"producer": f"waveman {__version__}", "metadata": self.metadata},
                                     default=_json_default),
        })
        data = graph.SerializeToString()
        if path is not None:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            Path(path).write_bytes(data)
        return data

    def _onnx_session(self, onnx_path):
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(self.num_threads or 1)
        opts.inter_op_num_threads = 1
        src = str(onnx_path) if onnx_path is not None else self.export_onnx()
        return ort.InferenceSession(src, opts, providers=["CPUExecutionProvider"])

    # -- bundle -----------------------------------------------------------------------------------
    def to_bundle(self) -> dict[str, Any]:
        return {"format": FORMAT, "format_version": FORMAT_VERSION, "spec_json": json.dumps(self.spec.to_dict()),
                "classes_json": json.dumps(self.classes), "model_name": self.model_name,
                "model_kwargs_json": json.dumps(self.model_kwargs), "model_state": self.model.state_dict(),
                "enhancer_kwargs_json": json.dumps(self.enhancer_kwargs),
                "enhancer_state": self.enhancer.state_dict() if self.enhancer is not None else {},
                "confidence_threshold": self.confidence_threshold,
                "metadata_json": json.dumps(self.metadata, default=_json_default),
                **({"session_prior_state": {k: torch.from_numpy(np.asarray(v)) for k, v in self.session_prior.items()
                                            if v is not None}} if self.session_prior is not None else {}),
                **({"calibration_state": {k: torch.from_numpy(np.asarray(self.calibration[k]))
                                          for k in CALIBRATION_ARRAYS if self.calibration.get(k) is not None},
                    "calibration_json": json.dumps({k: v for k, v in self.calibration.items()
                                                    if k not in CALIBRATION_ARRAYS}, default=_json_default)}
                   if self.calibration is not None else {})}

    def save(self, path: str | Path) -> Path:
        """Write the one-file bundle atomically."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        try:
            torch.save(self.to_bundle(), tmp)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        return path

    @classmethod
    def load(cls, path: str | Path, backend: str = "torch", num_threads: int | None = None,
             onnx_path: str | Path | None = None) -> "Pipeline":
        """Read a ``.wvm`` bundle; BundleError if it is missing, corrupt or of a newer format."""
        path = Path(path)
        b = load_raw(path)
        version = b.get("format_version")
        if not isinstance(version, int):
            raise BundleError(f"{path}: bundle has no format_version")
        if version > FORMAT_VERSION:
            raise BundleError(f"{path}: bundle format {version} was written by a newer WaveMan; "
                              f"this version reads format <= {FORMAT_VERSION}")
        try:
            spec = FeatureSpec.from_dict(json.loads(b["spec_json"]))
            classes = json.loads(b["classes_json"])
            mkw = json.loads(b["model_kwargs_json"])
            model = create(b["model_name"], **mkw)
            model.load_state_dict(b["model_state"])
            ekw = json.loads(b["enhancer_kwargs_json"])
            enhancer = None
            if ekw is not None:
                enhancer = Enhancer(spec.shape[0], **ekw)
                enhancer.load_state_dict(b["enhancer_state"])
            meta = json.loads(b["metadata_json"])
            prior = {k: v.numpy() for k, v in b["session_prior_state"].items()} if "session_prior_state" in b else None
            calibration = None
            if "calibration_state" in b:
                calibration = {**json.loads(b["calibration_json"]),
                               **{k: v.numpy() for k, v in b["calibration_state"].items()}}
        except (KeyError, TypeError, AttributeError, json.JSONDecodeError, RuntimeError) as exc:
            raise BundleError(f"{path}: corrupt bundle ({type(exc).__name__}: {str(exc)[:200]})") from None
        try:
            return cls(spec, model, classes, enhancer, model_name=b["model_name"], model_kwargs=mkw,
                       enhancer_kwargs=ekw, confidence_threshold=float(b["confidence_threshold"]), metadata=meta,
                       backend=backend, num_threads=num_threads, onnx_path=onnx_path, session_prior=prior,
                       calibration=calibration)
        except ValueError as exc:
            raise BundleError(f"{path}: {exc}") from None

    @classmethod
    def default(cls, backend: str = "torch", num_threads: int | None = None) -> "Pipeline":
        """The bundle shipped in ``waveman/assets/default.wvm`` (made by ``make model``)."""
        return cls.bundled("default", backend=backend, num_threads=num_threads)

    @classmethod
    def bundled(cls, name: str, backend: str = "torch", num_threads: int | None = None) -> "Pipeline":
        """A bundle shipped in ``waveman/assets`` by name (:data:`BUNDLED`)."""
        if name not in BUNDLED:
            raise FileNotFoundError(f"{name}: no such bundle file, nor one of the bundled models {list(BUNDLED)}")
        ref = resources.files("waveman") / "assets" / f"{name}.wvm"
        with resources.as_file(ref) as p:
            if not Path(p).is_file():
                raise FileNotFoundError(f"no {name} model bundled at {p}; build it with `{BUNDLED[name]}` "
                                        "or pass --model PATH")
            return cls.load(p, backend=backend, num_threads=num_threads)

    def __repr__(self) -> str:
        return (f"Pipeline(model={self.model_name!r}, classes={self.classes}, enhancer={self.enhancer is not None}, "
                f"input={self.spec.shape}, backend={self.backend!r})")


def _json_default(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, Path):
        return str(v)
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")


def load_pipeline(model: str | Path | None, threads: int = 1, backend: str = "onnx") -> Pipeline:
    """The model bundle ``model`` (a path, or the name of a bundled one, :data:`BUNDLED`; default:
    the bundled default model) for the runtime. ``onnx`` runs the same
    graph through onnxruntime, several times faster per segment than torch on a CPU; if the export
    fails the torch backend is used and a warning says so."""
    def load(b: str) -> Pipeline:
        if not model:
            return Pipeline.default(num_threads=threads, backend=b)
        if str(model) in BUNDLED and not Path(model).exists():  # a bundled model by name
            return Pipeline.bundled(str(model), num_threads=threads, backend=b)
        return Pipeline.load(model, num_threads=threads, backend=b)

    if backend == "torch":
        return load("torch")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the exporter's tracing chatter
            return load(backend)
    except (BundleError, FileNotFoundError):
        raise
    except Exception as exc:  # an export the ONNX converter cannot handle: same model on torch
        log.warning("waveman: onnx backend unavailable (%s: %s); using torch", type(exc).__name__, str(exc)[:120])
        return load("torch")
