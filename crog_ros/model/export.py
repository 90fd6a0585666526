"""`crog export --format onnx`: the CROG network of a checkpoint as an ONNX file, for the
onnxruntime and openvino backends (model/backends.py).

The graph takes ``image`` (1, 3, S, S) float32, CLIP-normalised and letterboxed as the predictor
prepares it, ``tokens`` (1, L) int64 (the model tokens, after the training vocabulary) and, for a
network with a language prior, ``prior`` (1, 384) float32 (the instruction's sentence vector,
language_prior.prior_for; the sentence encoder stays outside the graph). It returns the
activated maps by name (``CROG.activate``; each (1, 1, h, w) float32). Its metadata
(``crog.*``) records the network's fingerprint (weights + model config), the preset, the input
size, the token length, the export version and the checkpoint it came from; the backends refuse
a file whose fingerprint is not the checkpoint's. The object selector is not exported: it stays
in torch (model/backends.py says why).
"""
from __future__ import annotations

import argparse
import io
import json
import os
import warnings
from pathlib import Path

import numpy as np
import torch

from .backends import (
    EXPORT_VERSION,
    INPUTS,
    META_PREFIX,
    PRIOR_INPUT,
    BackendError,
    TorchNetwork,
    network_fingerprint,
)
from .language_prior import prior_for

FORMATS = ("onnx",)
OPSET = 17


class _Activated(torch.nn.Module):
    """CROG + its activation, outputs as a tuple in ``names`` order (traced)."""

    def __init__(self, model, names):
        super().__init__()
        self.model, self.names = model, names

    def forward(self, image, tokens, prior=None):
        act = self.model.activate(self.model(image, tokens, prior=prior))
        return tuple(act[k] for k in self.names)


def example_inputs(model, cfg) -> tuple[torch.Tensor, ...]:
    """A traced example: a random image, a sentence-shaped token row (start, words, end) and,
    for a network with a language prior, that sentence's vector."""
    from .tokenizer import tokenize_with_flags

    s = cfg.model.input_size
    gen = torch.Generator().manual_seed(0)
    sentence = "pick the red apple"
    toks, _ = tokenize_with_flags([sentence], cfg.model.word_len, warn=False)
    prior = prior_for(model, [sentence])
    inputs = (torch.randn(1, 3, s, s, generator=gen), toks.long())
    return inputs if prior is None else (*inputs, prior)


def export_onnx(model, ckpt: dict, out, fingerprint: str | None = None, source: str = "",
                opset: int = OPSET) -> Path:
    """Write ``model`` (loaded from ``ckpt``) to ``out`` as ONNX with its crog metadata
    (atomically: a reader never sees half a file). Needs the ``onnx`` package."""
    try:
        import onnx
    except ImportError as err:
        raise BackendError("exporting needs the Python package 'onnx': pip install onnx (or "
                           "the project's extra: pip install -e '.[fast]')") from err
    model = model.eval()
    cfg = ckpt["config_obj"]
    inputs = example_inputs(model, cfg)
    names = sorted(TorchNetwork(model)(*inputs))
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tracer notes on shape-dependent Python branches
        # the TorchScript exporter: the graph is static (batch 1, fixed S and L)
        torch.onnx.export(_Activated(model, names), inputs, buf,
                          input_names=[*INPUTS, PRIOR_INPUT][: len(inputs)],
                          output_names=names, opset_version=opset, dynamo=False)
    proto = onnx.load_from_string(buf.getvalue())
    meta = {"fingerprint": fingerprint or network_fingerprint(ckpt),
            "export_version": str(EXPORT_VERSION), "preset": str(ckpt.get("preset", "")),
            "input_size": str(cfg.model.input_size), "word_len": str(cfg.model.word_len),
            "outputs": ",".join(names), "checkpoint": str(source)}
    for key, value in meta.items():
        proto.metadata_props.add(key=META_PREFIX + key, value=value)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    onnx.save(proto, str(tmp))
    os.replace(tmp, out)
    return out


def compare_with_torch(model, ckpt: dict, path: Path, backend: str) -> float:
    """Largest absolute difference between ``backend`` on ``path`` and torch, over every map,
    on the export's example inputs."""
    from .backends import load_network

    inputs = example_inputs(model, ckpt["config_obj"])
    ref = TorchNetwork(model)(*inputs)
    got = load_network(backend, model, ckpt, exported=path)(*inputs)
    return max(float(np.abs(ref[k] - got[k]).max()) for k in ref)


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("export", help="export a checkpoint's network (ONNX) for the "
                              "onnxruntime / openvino backends", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--format", required=True, choices=FORMATS,
                   help="onnx: read by both ONNX Runtime and OpenVINO")
    p.add_argument("--checkpoint", default=None, help="default: models/crog_cpu_default.pt")
    p.add_argument("--out", default=None, help="file to write (default: the export cache the "
                   "node and `crog predict` look in for an empty exported_model / --exported)")
    p.add_argument("--opset", type=int, default=OPSET)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from .backends import available_backends, cached_export_path
    from .checkpoint import model_from_checkpoint
    from .predictor import default_checkpoint_path

    path = Path(args.checkpoint) if args.checkpoint else default_checkpoint_path()
    model, _, ckpt = model_from_checkpoint(path)
    fingerprint = network_fingerprint(ckpt)
    out = Path(args.out) if args.out else cached_export_path(ckpt, fingerprint)
    export_onnx(model, ckpt, out, fingerprint=fingerprint, source=str(path), opset=args.opset)
    report = {"checkpoint": str(path), "out": str(out), "format": args.format,
              "fingerprint": fingerprint, "bytes": out.stat().st_size,
              "max_abs_diff_vs_torch": {b: compare_with_torch(model, ckpt, out, b)
                                        for b in available_backends() if b != "torch"}}
    print(json.dumps(report, indent=2))
    return 0
