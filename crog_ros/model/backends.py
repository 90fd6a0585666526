"""Inference backends of the CROG network: eager PyTorch, ONNX Runtime, OpenVINO.

``load_network(backend, model, ckpt)`` -> a :class:`Network`: ``net(image, tokens, prior)``
with the normalised letterboxed image (1, 3, S, S) float32, the model tokens (1, L) int64 and,
for a network with a language prior (``model.language_prior``), the instruction's sentence
vector (1, 384) float32 (None otherwise; language_prior.prior_for) returns the activated maps
(``CROG.activate``: mask probability, qua, sin, cos, wid and the add-ons' match maps), each a
float32 numpy array (1, 1, h, w). Everything around the network (letterbox, tokens, the
sentence vector, the object selector, decoding) is the same code for every backend, so a
backend changes only how the forward pass runs.

- ``torch``: the checkpoint's module, eager (the reference).
- ``onnxruntime`` and ``openvino``: the network exported to ONNX (``crog export --format onnx``,
  model/export.py), batch 1, activations inside the graph. OpenVINO reads the ONNX file
  directly; it runs with an f32 precision hint (on CPUs with AMX or AVX-512 BF16 its default
  would be bf16, which no longer matches torch within the parity tolerance).
- The object selector stays in torch for every backend: a 64-wide token embedding and a
  3-layer MLP over at most 8 candidates (0.4 ms, bench/results/model.json), less than the
  cost of a second runtime call.

An exported file records the fingerprint of the network it came from (weights and model
config, :func:`network_fingerprint`); a file that does not match the checkpoint is refused at
start, as are an unknown backend name and a backend whose package is not installed. Nothing
ever falls back to another backend silently.
"""
from __future__ import annotations

import hashlib
import importlib.util
import json
import logging
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import torch

# torch is imported where it is used: the names above (BACKENDS, DEFAULT_BACKEND) are read by
# argument parsers and node parameter tables that must not pay for loading it
log = logging.getLogger(__name__)

BACKENDS = ("torch", "onnxruntime", "openvino")
# The backend the node, `crog predict` and `crog evaluate` use unless told otherwise: the one
# place to change it. OpenVINO: the fastest in bench/bench_model.py and bench_perception.py
# while it matches torch (README, Inference backends); its package and onnx (the export it
# reads) are core dependencies for that reason.
DEFAULT_BACKEND = "openvino"
_PACKAGE = {"onnxruntime": "onnxruntime", "openvino": "openvino"}
EXPORT_VERSION = 1  # layout of the exported graph (inputs, outputs, metadata keys)
INPUTS = ("image", "tokens")  # + PRIOR_INPUT for a network with a language prior
PRIOR_INPUT = "prior"
META_PREFIX = "crog."


class BackendError(ValueError):
    """A backend that cannot run as asked (unknown, not installed, wrong exported file)."""


def add_backend_arguments(p) -> None:
    """``--backend`` and ``--exported`` of `crog predict` / `crog evaluate`."""
    p.add_argument("--backend", default=DEFAULT_BACKEND, choices=BACKENDS,
                   help=f"runs the network's forward pass (default {DEFAULT_BACKEND}; "
                        "model/backends.py)")
    p.add_argument("--exported", default=None,
                   help="ONNX file of the checkpoint for onnxruntime / openvino (default: the "
                        "export cache, written on first use; `crog export --format onnx`)")


def check_backend(name: str) -> str:
    if name not in BACKENDS:
        raise BackendError(f"unknown backend {name!r}: choose one of {', '.join(BACKENDS)}")
    return name


def backend_missing(name: str) -> str | None:
    """Why ``name`` cannot run in this environment (its package is not installed), or None."""
    check_backend(name)
    pkg = _PACKAGE.get(name)
    if pkg is None or importlib.util.find_spec(pkg) is not None:
        return None
    return (f"backend {name!r} needs the Python package {pkg!r}, which is not installed: "
            f"pip install {pkg} (or the project's extra: pip install -e '.[fast]')")


def available_backends() -> list[str]:
    return [b for b in BACKENDS if backend_missing(b) is None]


def set_torch_threads(num_threads: int | None = None, interop_threads: int | None = None):
    """torch intra-op and inter-op thread counts. The inter-op pool can be sized only once per
    process, before any parallel work: asking for another size later is an error, not ignored."""
    import torch

    if num_threads:
        torch.set_num_threads(int(num_threads))
    if interop_threads and torch.get_num_interop_threads() != int(interop_threads):
        try:
            torch.set_num_interop_threads(int(interop_threads))
        except RuntimeError as err:
            raise BackendError(f"torch inter-op threads are already "
                               f"{torch.get_num_interop_threads()} in this process and cannot "
                               f"become {interop_threads}: {err}") from err


def network_fingerprint(ckpt: dict) -> str:
    """sha256 of the network a checkpoint holds: its model config and every weight (as float32,
    so a float16 file and its float32 copy of the same values agree). The metrics, the
    selector and the training state are not part of it: an evaluation written into the
    checkpoint does not invalidate an export."""
    h = hashlib.sha256()
    h.update(json.dumps(ckpt["config"]["model"], sort_keys=True, default=list).encode())
    for key in sorted(ckpt["state_dict"]):
        t = ckpt["state_dict"][key].detach().cpu()
        if t.is_floating_point():
            t = t.float()
        h.update(key.encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.contiguous().numpy().tobytes())
    return h.hexdigest()


def cache_dir() -> Path:
    """Where exports made on demand go: $CROG_CACHE_DIR, else $XDG_CACHE_HOME/crog_ros, else
    ~/.cache/crog_ros (under ``exported/``)."""
    base = os.environ.get("CROG_CACHE_DIR")
    if not base:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "crog_ros"
    return Path(base) / "exported"


def cached_export_path(ckpt: dict, fingerprint: str | None = None) -> Path:
    fp = fingerprint or network_fingerprint(ckpt)
    return cache_dir() / f"{ckpt['preset']}-{fp[:16]}.onnx"


# -- networks ------------------------------------------------------------------------------------
class Network:
    """The forward pass of one backend (see the module docstring)."""

    name = "base"
    path: Path | None = None

    def __call__(self, image: torch.Tensor, tokens: torch.Tensor,
                 prior: torch.Tensor | None = None) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def batch(self, image: torch.Tensor, tokens: torch.Tensor,
              image_index: torch.Tensor | None = None,
              prior: torch.Tensor | None = None) -> dict[str, np.ndarray]:
        """Several expressions (tokens (B, L), sentence vectors (B, 384) or None) on images
        (Bi, 3, S, S), expression b on image row ``image_index[b]`` (default b): maps
        (B, 1, h, w)."""
        rows = range(tokens.shape[0]) if image_index is None else image_index.tolist()
        outs = [self(image[r : r + 1], tokens[b : b + 1],
                     None if prior is None else prior[b : b + 1])
                for b, r in enumerate(rows)]
        return {k: np.concatenate([o[k] for o in outs]) for k in outs[0]}


class TorchNetwork(Network):
    name = "torch"

    def __init__(self, model: torch.nn.Module):
        self.model = model.eval()

    def __call__(self, image, tokens, prior=None):
        return self.batch(image, tokens, prior=prior)

    def batch(self, image, tokens, image_index=None, prior=None):
        import torch

        with torch.inference_mode():
            act = self.model.activate(self.model(image, tokens, image_index, prior))
        return {k: v.float().cpu().numpy() for k, v in act.items()}


class _Exported(Network):
    """An exported batch-1 graph; ``meta``: its ``crog.*`` metadata (prefix removed)."""

    meta: dict
    inputs: list[str]

    def _feed(self, image, tokens, prior) -> dict[str, np.ndarray]:
        """The graph's inputs as numpy views of the predictor's buffers (copies only where the
        dtype or layout differs); a graph with a language prior needs its vector."""
        feed = {"image": np.ascontiguousarray(image.numpy(), np.float32),
                "tokens": np.ascontiguousarray(tokens.numpy(), np.int64)}
        if PRIOR_INPUT in self.inputs:
            if prior is None:
                raise ValueError(f"{self.path} has a language prior (model.language_prior): "
                                 "pass the instruction's sentence vector "
                                 "(language_prior.prior_for)")
            feed[PRIOR_INPUT] = np.ascontiguousarray(prior.numpy(), np.float32)
        return feed

    def check(self, fingerprint: str, source: str) -> None:
        path = self.path
        if "fingerprint" not in self.meta:
            raise BackendError(f"{path} is not a crog_ros export (no {META_PREFIX}fingerprint "
                               f"in its metadata): write it with `crog export --format onnx`")
        if str(self.meta.get("export_version")) != str(EXPORT_VERSION):
            raise BackendError(f"{path} is export version {self.meta.get('export_version')}, "
                               f"this code reads {EXPORT_VERSION}: export it again "
                               f"(crog export --format onnx --checkpoint {source})")
        if self.meta["fingerprint"] != fingerprint:
            raise BackendError(
                f"{path} was exported from another network (fingerprint "
                f"{self.meta['fingerprint'][:12]}, from {self.meta.get('checkpoint', '?')}) "
                f"than checkpoint {source} ({fingerprint[:12]}): export it again with `crog "
                f"export --format onnx --checkpoint {source} --out {path}`")


class OnnxRuntimeNetwork(_Exported):
    name = "onnxruntime"

    def __init__(self, path: Path, num_threads: int | None = None,
                 interop_threads: int | None = None):
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(num_threads or 0)  # 0 = ONNX Runtime's default
        opts.inter_op_num_threads = int(interop_threads or 0)
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        self.path = Path(path)
        try:
            self.session = ort.InferenceSession(str(path), opts,
                                                providers=["CPUExecutionProvider"])
        except Exception as err:  # noqa: BLE001 - any reader failure: not a usable file
            raise BackendError(f"ONNX Runtime cannot load {path}: "
                               f"{str(err).splitlines()[0][:300]}") from err
        self.meta = _strip(self.session.get_modelmeta().custom_metadata_map)
        self.inputs = [i.name for i in self.session.get_inputs()]
        self.names = [o.name for o in self.session.get_outputs()]

    def __call__(self, image, tokens, prior=None):
        outs = self.session.run(self.names, self._feed(image, tokens, prior))
        return dict(zip(self.names, outs, strict=True))


class OpenVinoNetwork(_Exported):
    name = "openvino"

    def __init__(self, path: Path, num_threads: int | None = None,
                 interop_threads: int | None = None):
        import openvino as ov

        core = ov.Core()
        self.path = Path(path)
        try:
            model = core.read_model(str(path))
        except Exception as err:  # noqa: BLE001 - any reader failure: not a usable file
            raise BackendError(f"OpenVINO cannot read {path}: "
                               f"{str(err).splitlines()[0][:300]}") from err
        self.meta = _strip(_openvino_metadata(model))
        # one stream, latency first, f32 (see the module docstring); threads as asked
        config = {"PERFORMANCE_HINT": "LATENCY", "NUM_STREAMS": "1",
                  "INFERENCE_PRECISION_HINT": "f32"}
        if num_threads:
            config["INFERENCE_NUM_THREADS"] = int(num_threads)
        self.compiled = core.compile_model(model, "CPU", config)
        self.request = self.compiled.create_infer_request()
        # every name of each input tensor: OpenVINO's "any" name may be an internal one
        self.inputs = [n for i in self.compiled.inputs for n in i.get_names()]
        self.names = [o.get_any_name() for o in self.compiled.outputs]

    def __call__(self, image, tokens, prior=None):
        self.request.infer(self._feed(image, tokens, prior), share_inputs=True)
        # the request's output buffers are overwritten by the next call: copy (a few kB)
        return {n: self.request.get_output_tensor(i).data.copy()
                for i, n in enumerate(self.names)}


def _openvino_metadata(model) -> dict:
    """The ONNX file's metadata_props, which OpenVINO keeps under rt_info["framework"]."""
    try:
        keys = list(model.get_rt_info()["framework"])
        return {k: model.get_rt_info(["framework", k]).astype(str) for k in keys}
    except Exception:  # noqa: BLE001 - no framework section: no metadata
        return {}


def _strip(meta: dict) -> dict:
    return {k[len(META_PREFIX):]: v for k, v in dict(meta).items() if k.startswith(META_PREFIX)}


_NETWORKS = {"onnxruntime": OnnxRuntimeNetwork, "openvino": OpenVinoNetwork}


def load_network(backend: str, model: torch.nn.Module, ckpt: dict, exported=None,
                 device="cpu", num_threads: int | None = None,
                 interop_threads: int | None = None, source: str = "the checkpoint",
                 ) -> Network:
    """The ``backend`` network of ``model`` (loaded from ``ckpt``). ``exported``: the ONNX file
    for onnxruntime/openvino; None = the export cache (:func:`cached_export_path`), where the
    network is exported on first use. BackendError for an unknown or missing backend, a
    device other than the CPU for an exported backend, a missing ``exported`` file, or one that
    does not match ``ckpt``."""
    import torch

    check_backend(backend)
    if backend == "torch":
        return TorchNetwork(model)
    missing = backend_missing(backend)
    if missing:
        raise BackendError(missing)
    if torch.device(device).type != "cpu":
        raise BackendError(f"backend {backend!r} runs on the CPU here; device is {device!r} "
                           f"(use backend torch for {device})")
    fingerprint = network_fingerprint(ckpt)
    if exported:
        path = Path(exported)
        if not path.is_file():
            raise BackendError(f"exported model {path} not found: write it with `crog export "
                               f"--format onnx --checkpoint {source} --out {path}`")
    else:
        path = cached_export_path(ckpt, fingerprint)
        if not path.is_file():
            from .export import export_onnx

            log.warning("backend %s: exporting %s to %s (once; `crog export` does it ahead of "
                        "time)", backend, source, path)
            export_onnx(model, ckpt, path, fingerprint=fingerprint, source=source)
    net = _NETWORKS[backend](path, num_threads, interop_threads)
    net.check(fingerprint, source)
    return net
