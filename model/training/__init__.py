"""The trainer (``train``) and its augmentation (``augment``)."""
