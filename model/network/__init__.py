"""PTINet composed of its parts (``ptinet``, ``encoders``), its configuration (``config``), its checkpoint with
its crossing calibration (``checkpoint``, ``calibration``) and batch inference over windows (``infer``), which
evaluation, training and serving all run."""
