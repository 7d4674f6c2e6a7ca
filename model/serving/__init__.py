"""Running a trained network: on cut windows (``infer``: what training's validation, ``evaluate`` and
``predict`` call), on a published list of windows (``predict``), one camera frame at a time (``online``,
behind ``ptinet stream``) and as an exported graph (``export``: torch.export, AOTInductor, TorchScript,
ONNX). Kept apart from the network and its training since serving grew its compiled and exported paths."""
