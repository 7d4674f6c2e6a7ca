"""The model, in rooms that follow the flow of the data, each importing only from the rooms before it:

- ``windows``: what the model reads, cut from the shards (the window cut, each protocol's windows and samples,
  the tensors a batch holds);
- ``network``: PTINet and its parts, its configuration, its checkpoint and batch inference;
- ``evaluation``: metrics, baselines, the evaluator, its reports and figures;
- ``training``: the trainer (it validates with the evaluation's metrics);
- ``serving``: ``predict``, the online predictor and export.

``zoo`` (the named checkpoints) reads no other room; ``demo`` runs them all on the built-in sample.
``tests/test_layout.py`` holds the order.
"""
