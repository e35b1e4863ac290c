"""What a ``.wvm`` model bundle holds, read with ``torch.load(weights_only=True)`` alone.

A bundle is a ``torch.save`` of one flat dict of strings, numbers and state dicts of tensors
(the layout is documented in the reference page "Model bundles"); this module reads it
without building any WaveMan model, so it also describes bundles of models this version
does not know.
"""

from __future__ import annotations

import json
import pickle
import zipfile
from pathlib import Path
from typing import Any

import torch

FORMAT = "waveman-bundle"


class BundleError(ValueError):
    """A .wvm file is missing, corrupt, not a WaveMan bundle, or from a newer WaveMan."""


def load_raw(path: str | Path) -> dict[str, Any]:
    """The bundle's dict as ``torch.load(weights_only=True)`` reads it (tensors, strings, numbers);
    BundleError (one line) for a folder, a missing file or a file that is not a WaveMan bundle."""
    p = Path(path)
    if p.is_dir():
        raise BundleError(f"{p}: is a folder, not a model bundle (.wvm)")
    if not p.is_file():
        raise BundleError(f"{p}: no such model bundle")
    try:
        b = torch.load(p, weights_only=True, map_location="cpu")
    except (pickle.UnpicklingError, RuntimeError, EOFError, KeyError, zipfile.BadZipFile, OSError, ValueError) as exc:
        # torch's message advises weights_only=False, which would run the file's pickle code: not repeated
        raise BundleError(f"{p}: not a WaveMan model bundle (torch.load with weights_only=True refuses it: "
                          f"{type(exc).__name__})") from None
    if not isinstance(b, dict) or b.get("format") != FORMAT:
        raise BundleError(f"{p}: not a WaveMan model bundle (no format {FORMAT!r})")
    return b


#: The bundle's keys: those holding JSON text, those holding state dicts.
JSON_KEYS = ("spec_json", "classes_json", "model_kwargs_json", "enhancer_kwargs_json", "metadata_json")
STATE_KEYS = ("model_state", "enhancer_state")


def _state_summary(state: Any) -> dict[str, Any]:
    """Tensors, parameters and bytes of one state dict, with each tensor's shape and dtype."""
    if not isinstance(state, dict):
        return {"tensors": 0, "parameters": 0, "bytes": 0, "shapes": {}}
    shapes = {k: {"shape": list(v.shape), "dtype": str(v.dtype).replace("torch.", "")}
              for k, v in state.items() if hasattr(v, "shape")}
    return {"tensors": len(shapes), "parameters": int(sum(v.numel() for v in state.values() if hasattr(v, "numel"))),
            "bytes": int(sum(v.numel() * v.element_size() for v in state.values() if hasattr(v, "element_size"))),
            "shapes": shapes}


def inspect_bundle(path: str | Path) -> dict[str, Any]:
    """The bundle's content as one JSON-able dict.

    Parameters
    ----------
    path : the ``.wvm`` file.

    Returns
    -------
    ``file`` and ``file_bytes``, ``format``, ``format_version``, ``classes``, ``spec``,
    ``model_name``, ``model_kwargs``, ``enhancer_kwargs`` (None without an enhancer),
    ``confidence_threshold``, ``metadata``, and ``states``: for each state dict its number
    of tensors, parameters and bytes and each tensor's shape and dtype.

    Raises ValueError (one line) for a folder, a file that is not a bundle, or a corrupt one.
    """
    p = Path(path)
    b = load_raw(p)
    decoded: dict[str, Any] = {}
    for key in JSON_KEYS:
        try:
            decoded[key] = json.loads(b[key]) if key in b else None
        except (TypeError, json.JSONDecodeError) as exc:
            raise BundleError(f"{p}: corrupt bundle ({key} is not JSON: {exc})") from None
    return {"file": str(p), "file_bytes": p.stat().st_size, "format": b["format"],
            "format_version": b.get("format_version"), "classes": decoded["classes_json"],
            "spec": decoded["spec_json"], "model_name": b.get("model_name"),
            "model_kwargs": decoded["model_kwargs_json"],
            "enhancer_kwargs": decoded["enhancer_kwargs_json"], "confidence_threshold": b.get("confidence_threshold"),
            "metadata": decoded["metadata_json"], "states": {k: _state_summary(b.get(k)) for k in STATE_KEYS},
            "other_keys": sorted(set(b) - set(JSON_KEYS) - set(STATE_KEYS) - {
                "format", "format_version", "model_name", "confidence_threshold"})}


def format_bundle(info: dict[str, Any]) -> str:
    """A few lines for a terminal (``waveman inspect``; ``--json`` prints ``info`` itself)."""
    lines = [f"{info['file']}: {info['format']} format {info['format_version']} ({info['file_bytes']} bytes)",
             f"classes:    {', '.join(info['classes'] or [])}",
             f"model:      {info['model_name']} {json.dumps(info['model_kwargs'])}",
             f"enhancer:   {'none' if info['enhancer_kwargs'] is None else json.dumps(info['enhancer_kwargs'])}",
             f"threshold:  {info['confidence_threshold']}",
             f"spec:       {json.dumps(info['spec'])}"]
    for key, s in info["states"].items():
        lines.append(f"{key}: {s['tensors']} tensors, {s['parameters']} parameters, {s['bytes']} bytes")
    meta = info["metadata"] or {}
    lines.append(f"metadata:   {json.dumps(meta, sort_keys=True)[:2000]}")
    return "\n".join(lines)
