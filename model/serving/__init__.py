"""Running a trained network for its users: on a published list of windows or every window of the shards
(``predict``), one camera frame at a time (``online``, behind ``ptinet stream``) and as an exported graph
(``export``: torch.export, AOTInductor, TorchScript, ONNX)."""
