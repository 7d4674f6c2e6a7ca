"""Export a checkpoint's network for use without this code: TorchScript (torch only) or ONNX.

The exported graph is :class:`TensorPTINet`: positional float32 tensors in, at the horizon given at
export time, ``(boxes (B, n, 4) float64 pixels, crossing_prob (B, n) float32)`` out. Its inputs, in
order, are ``obs_boxes`` (B, m, 4) pixels, ``image_size`` (B, 2) (width, height), then the raw codes of
each context group the model reads (:func:`input_names`): ``behaviour`` / ``scene`` / ``ego`` /
``appearance`` (B, m, C) and ``attributes`` (B, C). The batch size is free; ``m`` (the checkpoint's
``obs_len``) and ``n`` are fixed. A JSON description (names, shapes, horizon, obs_len, the
checkpoint's SHA-256) travels with the file: TorchScript's ``_extra_files`` ``ptinet.json``, ONNX's
``metadata_props``.

What does not export: a model reading frames or flow (the ConvLSTM frame encoder and the ResNet flow
encoder would trace, but the 16x240x420 inputs of a window make a graph that nothing here tests, and the
media readers live outside the network), and sampled (VAE) passes: the graph is the deterministic
prediction (every latent at its posterior mean). ONNX needs ``pip install 'ptinet[onnx]'`` (onnx and
onnxscript for the export, onnxruntime to run it); TorchScript needs nothing beyond torch.
"""
from __future__ import annotations

import contextlib
import json
import warnings
from pathlib import Path

import torch

import data_manifest
from torch import nn

from pipeline.atomic import atomic_path
from pipeline.resume import sha256_file

from .checkpoint import load_checkpoint, model_from_checkpoint
from .config import SEQUENCE_GROUPS
from .windows import horizon_frames

FORMATS = ("torchscript", "onnx")
EXAMPLE_BATCH = 8  # rows of the example input the graph is traced with (the batch size stays free)


def input_names(model) -> list[str]:
    """The exported graph's inputs, in order, for ``model`` (a :class:`model.network.PTINet`)."""
    cfg = model.config
    return ["obs_boxes", "image_size", *(g for g in SEQUENCE_GROUPS if cfg.active(g)),
            *(["attributes"] if cfg.active("attributes") else [])]


class TensorPTINet(nn.Module):
    """``model`` as tensors in, tensors out (see the module docstring), at ``horizon`` frames."""

    def __init__(self, *, model, horizon: int):
        super().__init__()
        cfg = model.config
        if cfg.use_frames or cfg.use_flow:
            raise ValueError("export: a model reading frames or flow does not export (see model/export.py); "
                             f"this one reads {' and '.join(n for n in ('frames', 'flow') if getattr(cfg, f'use_{n}'))}")
        self.model, self.horizon, self.names = model.eval(), horizon, input_names(model)

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if len(inputs) != len(self.names):
            raise ValueError(f"TensorPTINet: expected {len(self.names)} inputs ({', '.join(self.names)}), got {len(inputs)}")
        out = self.model(dict(zip(self.names, inputs)), horizon=self.horizon, sample=False)
        return out["boxes"], torch.sigmoid(out["cross_logit"])


def example_inputs(model, obs_len: int, rows: int = EXAMPLE_BATCH) -> tuple[torch.Tensor, ...]:
    """Plausible inputs of ``rows`` windows: boxes walking right in a 1920x1080 image, codes 0."""
    t = torch.arange(obs_len, dtype=torch.float32)
    walk = torch.stack([800 + 3 * t, 400 + 0 * t, 860 + 3 * t, 560 + 0 * t], dim=-1)
    boxes = walk.expand(rows, -1, -1) + torch.arange(rows, dtype=torch.float32)[:, None, None] * 20
    out = [boxes.contiguous(), torch.tensor([[1920.0, 1080.0]]).expand(rows, -1).contiguous()]
    for name in input_names(model)[2:]:
        width = len(getattr(model.config, f"{name}_columns"))
        out.append(torch.zeros(rows, width) if name == "attributes" else torch.zeros(rows, obs_len, width))
    return tuple(out)


def export_checkpoint(checkpoint: Path, out: Path, *, fmt: str, horizon: int | None = None) -> dict:
    """Write ``checkpoint``'s network to ``out`` as ``fmt`` (:data:`FORMATS`); returns its description."""
    if fmt not in FORMATS:
        raise ValueError(f"export: format must be one of {FORMATS}, got {fmt!r}")
    ckpt = load_checkpoint(Path(checkpoint))
    model, config = model_from_checkpoint(ckpt)
    torch.set_flush_denormal(True)  # as pipeline.device.model_device: the weights hold subnormals
    if horizon is None:
        horizon = int(ckpt.get("horizon") or horizon_frames(config.horizon_s, data_manifest.load(ckpt["dataset"]).fps))
    net = TensorPTINet(model=model, horizon=horizon).eval()  # the wrapper too: export warns of training mode
    args = example_inputs(model, config.obs_len)
    about = {"format": fmt, "inputs": net.names, "outputs": ["boxes", "crossing_prob"], "obs_len": config.obs_len,
             "horizon": horizon, "input_set": model.config.input_set, "checkpoint_sha256": sha256_file(Path(checkpoint)),
             "dataset": ckpt.get("dataset"),
             "shapes": {n: ["B", *a.shape[1:]] for n, a in zip(net.names, args)}}
    with torch.no_grad(), atomic_path(Path(out)) as tmp:
        if fmt == "torchscript":
            with _expected_torchscript_warnings():
                traced = torch.jit.trace(net, args, check_trace=False)
                torch.jit.save(traced, str(tmp), _extra_files={"ptinet.json": json.dumps(about)})
        else:
            _export_onnx(net, args, tmp, about)
    return about


@contextlib.contextmanager
def _expected_torchscript_warnings():
    """Silence what tracing this network always says: the tracer's notes on the shape checks (Python
    branches on shapes, constant for the traced shapes, which the export fixes anyway) and torch's notice
    that TorchScript is deprecated (``ptinet export --help`` says so); any other warning still shows."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
        warnings.filterwarnings("ignore", message=r".*torch\.jit\.\w+. is deprecated", category=FutureWarning)
        yield


def _export_onnx(net: TensorPTINet, args: tuple, path: Path, about: dict) -> None:
    try:
        import onnx
    except ImportError:
        raise ValueError("export --format onnx needs the onnx extra: pip install 'ptinet[onnx]'") from None
    batch = torch.export.Dim("batch", min=1)
    shapes = tuple({0: batch} for _ in args)
    program = torch.onnx.export(net, args, input_names=net.names, output_names=about["outputs"],
                                dynamic_shapes=(shapes,), dynamo=True)  # forward(*inputs): one argument, a tuple
    proto = program.model_proto
    onnx.helper.set_model_props(proto, {"ptinet": json.dumps(about)})
    onnx.save(proto, str(path))


def load_exported(path: Path, *, device: str = "cpu"):
    """An exported file as ``(forward, about)``: ``forward(batch dict) -> (boxes, crossing_prob)`` tensors
    (what :class:`model.online.Predictor` takes as ``forward``), and the file's description."""
    path = Path(path)
    if path.suffix == ".onnx":
        try:
            import numpy as np
            import onnx
            import onnxruntime as ort
        except ImportError:
            raise ValueError(f"{path}: running an ONNX export needs the onnx extra: pip install 'ptinet[onnx]'") from None
        about = json.loads({p.key: p.value for p in onnx.load(str(path), load_external_data=False).metadata_props}["ptinet"])
        options = ort.SessionOptions()
        options.intra_op_num_threads = torch.get_num_threads()
        session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])

        def forward(batch: dict):
            feeds = {n: np.ascontiguousarray(batch[n].detach().cpu().numpy(), dtype=np.float32) for n in about["inputs"]}
            boxes, prob = session.run(about["outputs"], feeds)
            return torch.from_numpy(boxes), torch.from_numpy(prob)

        return forward, about
    files = {"ptinet.json": ""}
    with _expected_torchscript_warnings():
        module = torch.jit.load(str(path), map_location=device, _extra_files=files)
    about = json.loads(files["ptinet.json"])
    module.eval()

    @torch.no_grad()
    def forward(batch: dict):
        return module(*(batch[n].to(device) for n in about["inputs"]))

    return forward, about
