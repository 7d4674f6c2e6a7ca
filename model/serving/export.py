"""Export a checkpoint's network for use without this code: a ``torch.export`` program (``.pt2``), an
AOTInductor package (``.pt2``, compiled C++ that runs without Python's per-operator overhead), TorchScript
(deprecated by torch 2.14, kept while torch ships it) or ONNX.

The exported graph is :class:`TensorPTINet`: positional float32 tensors in, at the horizon given at
export time, ``(boxes (B, n, 4) float64 pixels, crossing_prob (B, n) float32)`` out. Its inputs, in
order, are ``obs_boxes`` (B, m, 4) pixels, ``image_size`` (B, 2) (width, height), then the raw codes of
each context group the model reads (:func:`input_names`): ``behaviour`` / ``scene`` / ``ego`` /
``appearance`` (B, m, C) and ``attributes`` (B, C). The batch size is free; ``m`` (the checkpoint's
``obs_len``) and ``n`` are fixed. A JSON description (names, shapes, horizon, obs_len, the
checkpoint's SHA-256) travels with the file: ``ptinet.json`` in a ``.pt2`` archive's and TorchScript's
extra files, ONNX's ``metadata_props``; an AOTInductor package keeps it in a ``.json`` file beside it.

What does not export: a model reading frames or flow (the ConvLSTM frame encoder and the ResNet flow
encoder would trace, but the 16x240x420 inputs of a window make a graph that nothing here tests, and the
media readers live outside the network), and sampled (VAE) passes: the graph is the deterministic
prediction (every latent at its posterior mean). ONNX needs ``pip install 'ptinet[onnx]'`` (onnx and
onnxscript for the export, onnxruntime to run it); AOTInductor needs a C++ compiler (gcc) at export
time; the others need nothing beyond torch.
"""
from __future__ import annotations

import contextlib
import json
import logging
import warnings
from pathlib import Path

import torch

import data_manifest
from torch import nn

from pipeline.atomic import atomic_path, write_text_atomic
from pipeline.resume import sha256_file

from model.network.checkpoint import load_checkpoint, model_from_checkpoint
from model.network.config import SEQUENCE_GROUPS
from model.windows.cut import horizon_frames

FORMATS = ("export", "aoti", "torchscript", "onnx")
SUFFIXES = {"export": ".pt2", "aoti": ".pt2", "torchscript": ".pt", "onnx": ".onnx"}
EXAMPLE_BATCH = 8  # rows of the example input the graph is traced with (the batch size stays free)


def input_names(model) -> list[str]:
    """The exported graph's inputs, in order, for ``model`` (a :class:`model.network.ptinet.PTINet`)."""
    cfg = model.config
    return ["obs_boxes", "image_size", *(g for g in SEQUENCE_GROUPS if cfg.active(g)),
            *(["attributes"] if cfg.active("attributes") else [])]


class TensorPTINet(nn.Module):
    """``model`` as tensors in, tensors out (see the module docstring), at ``horizon`` frames."""

    def __init__(self, *, model, horizon: int):
        super().__init__()
        cfg = model.config
        if cfg.use_frames or cfg.use_flow:
            raise ValueError("export: a model reading frames or flow does not export (see model/serving/export.py); "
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


def export_checkpoint(checkpoint: Path, out: Path, *, fmt: str, horizon: int | None = None, device: str = "cpu") -> dict:
    """Write ``checkpoint``'s network to ``out`` as ``fmt`` (:data:`FORMATS`), traced on ``device`` (a graph
    runs where it was traced: stream it on the same device); returns its description."""
    if fmt not in FORMATS:
        raise ValueError(f"export: format must be one of {FORMATS}, got {fmt!r}")
    if (Path(out).suffix in (".pt2", ".onnx") or fmt != "torchscript") and Path(out).suffix != SUFFIXES[fmt]:
        raise ValueError(f"export: a {fmt} file's name ends in {SUFFIXES[fmt]} (what load_exported reads it by), "
                         f"got {out}")
    ckpt = load_checkpoint(Path(checkpoint))
    model, config = model_from_checkpoint(ckpt)
    torch.set_flush_denormal(True)  # as pipeline.device.model_device: the weights hold subnormals
    if horizon is None:
        horizon = int(ckpt.get("horizon") or horizon_frames(config.horizon_s, data_manifest.load(ckpt["dataset"]).fps))
    from pipeline.device import model_device

    model.to(model_device(device))
    net = TensorPTINet(model=model, horizon=horizon).eval()  # the wrapper too: export warns of training mode
    args = tuple(a.to(next(model.parameters()).device) for a in example_inputs(model, config.obs_len))
    about = {"format": fmt, "inputs": net.names, "outputs": ["boxes", "crossing_prob"], "obs_len": config.obs_len,
             "horizon": horizon, "input_set": model.config.input_set, "checkpoint_sha256": sha256_file(Path(checkpoint)),
             "dataset": ckpt.get("dataset"),
             "shapes": {n: ["B", *a.shape[1:]] for n, a in zip(net.names, args)}}
    with torch.no_grad(), atomic_path(Path(out), suffix=".tmp" + SUFFIXES[fmt]) as tmp:
        if fmt in ("export", "aoti"):
            with _expected_warnings():
                program = torch.export.export(net, args, dynamic_shapes=(_batch_free(args),))
            if fmt == "export":
                torch.export.save(program, str(tmp), extra_files={"ptinet.json": json.dumps(about)})
            else:
                _quiet_cuda_home()
                torch._inductor.aoti_compile_and_package(program, package_path=str(tmp))
                write_text_atomic(_about_path(Path(out)), json.dumps(about))
        elif fmt == "torchscript":
            with _expected_warnings():
                traced = torch.jit.trace(net, args, check_trace=False)
                torch.jit.save(traced, str(tmp), _extra_files={"ptinet.json": json.dumps(about)})
        else:
            _export_onnx(net, args, tmp, about)
    return about


class _NoCudaRuntimeNote(logging.Filter):
    """Drops torch's note that a CPU-only machine has no CUDA runtime (its C++ builds need none); keeps the rest."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "No CUDA runtime is found" not in record.getMessage()


def _quiet_cuda_home() -> None:
    """AOTInductor imports torch.utils.cpp_extension, which logs that note on every CPU machine with a CUDA_HOME."""
    log = logging.getLogger("torch.utils.cpp_extension")
    if not any(isinstance(f, _NoCudaRuntimeNote) for f in log.filters):
        log.addFilter(_NoCudaRuntimeNote())


@contextlib.contextmanager
def _expected_warnings():
    """Silence what exporting this network always says: the tracer's notes on the shape checks (Python
    branches on shapes, constant for the traced shapes, which the export fixes anyway), torch.export's note
    that nn.LSTM sets its ``_flat_weights`` during the export (torch's own module, which it handles), and
    torch's notice that TorchScript is deprecated (``ptinet export --help`` says so); any other warning
    still shows."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
        warnings.filterwarnings("ignore", message=r".*_flat_weights.*were assigned during export", category=UserWarning)
        warnings.filterwarnings("ignore", message=r".*torch\.jit\.\w+. is deprecated", category=FutureWarning)
        yield


def _batch_free(args: tuple) -> tuple:
    """``dynamic_shapes`` of ``forward(*inputs)``: dimension 0 (the batch) of every input is free."""
    batch = torch.export.Dim("batch", min=1)
    return tuple({0: batch} for _ in args)


def _about_path(package: Path) -> Path:
    """Where an AOTInductor package's description lives: ``m.pt2`` -> ``m.pt2.json``."""
    return package.with_name(package.name + ".json")


def _is_aoti_package(path: Path) -> bool:
    """An AOTInductor package is a ``.pt2`` zip holding compiled code (``data/aotinductor/``)."""
    import zipfile

    with zipfile.ZipFile(path) as z:
        return any("/aotinductor/" in n for n in z.namelist())


def _export_onnx(net: TensorPTINet, args: tuple, path: Path, about: dict) -> None:
    try:
        import onnx
    except ImportError:
        raise ValueError("export --format onnx needs the onnx extra: pip install 'ptinet[onnx]'") from None
    with _expected_warnings(), warnings.catch_warnings():
        # the exporter's own notes on this graph: torch's shape checks it rewrites, and one batch dimension
        # named once for every input (as it is meant)
        warnings.filterwarnings("ignore", message=r"_check_is_size will be removed", category=FutureWarning)
        warnings.filterwarnings("ignore", message=r"# The axis name: batch will not be used", category=UserWarning)
        program = torch.onnx.export(net, args, input_names=net.names, output_names=about["outputs"],
                                    dynamic_shapes=(_batch_free(args),), dynamo=True,  # forward(*inputs): a tuple
                                    verbose=False)
    proto = program.model_proto
    onnx.helper.set_model_props(proto, {"ptinet": json.dumps(about)})
    onnx.save(proto, str(path))


def load_exported(path: Path, *, device: str = "cpu"):
    """An exported file as ``(forward, about)``: ``forward(batch dict) -> (boxes, crossing_prob)`` tensors
    (what :class:`model.serving.online.Predictor` takes as ``forward``), and the file's description."""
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
    if path.suffix == ".pt2":
        if _is_aoti_package(path):
            if not _about_path(path).is_file():
                raise ValueError(f"{path}: an AOTInductor package without its description {_about_path(path)}")
            about = json.loads(_about_path(path).read_text(encoding="utf-8"))
            _quiet_cuda_home()
            runner = torch._inductor.aoti_load_package(str(path))
        else:
            files = {"ptinet.json": ""}
            runner = torch.export.load(str(path), extra_files=files).module()
            about = json.loads(files["ptinet.json"])

        @torch.no_grad()
        def forward(batch: dict):
            return tuple(runner(*(batch[n].to(device) for n in about["inputs"])))

        return forward, about
    files = {"ptinet.json": ""}
    with _expected_warnings():
        module = torch.jit.load(str(path), map_location=device, _extra_files=files)
    about = json.loads(files["ptinet.json"])
    module.eval()

    @torch.no_grad()
    def forward(batch: dict):
        return module(*(batch[n].to(device) for n in about["inputs"]))

    return forward, about
