"""The trainer's configuration: one frozen dataclass, stored in every checkpoint as plain data.

Defaults are the paper's (Adam, lr 1e-4, eps 1e-9, weight decay 1e-4,
polynomial decay with power 0.9, 200 epochs, batch size 4) and the ``ptinet``
protocol's windows (16 observed frames, longest horizon 1.5 s, stride 16,
windows whose observation contains crossing dropped).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace

from .network import LossConfig, ModelConfig

BEST_BY = ("val_loss", "val_traj", "val_bce", "val_ade", "val_fde")

# Fields that may differ between a run and its --resume (where and how fast, not what is learnt).
RESUMABLE_CHANGES = frozenset({"epochs", "device", "threads", "workers", "resume", "progress"})


@dataclass(frozen=True)
class TrainConfig:
    """What ``ptinet train`` does.

    ``frames`` / ``flow``: None = use them when every shard has them, True =
    required (a shard without them is an error naming it), False = never.
    ``max_batches`` > 0 cuts each epoch short (smoke runs and benchmarks).
    ``best_by`` is the validation metric (lower is better) that picks ``best.pt``.
    ``val_stride`` 0 means ``obs_len`` (the evaluation protocols' stride).
    ``train_min_horizon_s`` > 0 (multi-horizon training) also trains on windows
    whose future has only that many seconds left, scored on the steps they have;
    0 means ``horizon_s``. Validation windows always have the whole horizon.
    ``train_all_pedestrians`` also trains on the shards' bystanders (JAAD
    ``ped``, written by ``ptinet-prep extract --all-pedestrians``): their
    trajectories, with unknown context and no crossing labels. Validation
    windows are always the behavioural pedestrians the ``ptinet`` protocol scores.
    """

    shards: str
    out: str
    scheme: str = "default"
    train_split: str = "train"
    val_split: str = "val"
    obs_len: int = 16
    horizon_s: float = 1.5
    train_stride: int = 16
    train_min_horizon_s: float = 0.0
    val_stride: int = 0
    best_by: str = "val_loss"
    drop_crossing_in_obs: bool = True
    train_all_pedestrians: bool = False
    mirror: bool = False
    epochs: int = 200
    batch_size: int = 4
    lr: float = 1e-4
    eps: float = 1e-9
    weight_decay: float = 1e-4
    lr_power: float = 0.9
    seed: int = 0
    device: str = "auto"
    threads: int = 0
    workers: int = 0
    frames: bool | None = None
    flow: bool | None = None
    max_batches: int = 0
    resume: bool = False
    progress: bool = True
    loss: LossConfig = field(default_factory=LossConfig)
    model: ModelConfig = field(default_factory=ModelConfig)

    def __post_init__(self):
        for name in ("obs_len", "train_stride", "epochs", "batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("val_stride", "threads", "workers", "max_batches"):
            if getattr(self, name) < 0:
                raise ValueError(f"TrainConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.best_by not in BEST_BY:
            raise ValueError(f"TrainConfig.best_by: expected one of {BEST_BY}, got {self.best_by!r}")
        if not self.lr > 0:
            raise ValueError(f"TrainConfig.lr must be > 0, got {self.lr}")
        if self.horizon_s <= 0:
            raise ValueError(f"TrainConfig.horizon_s must be > 0, got {self.horizon_s}")
        if not 0 <= self.train_min_horizon_s <= self.horizon_s:
            raise ValueError(f"TrainConfig.train_min_horizon_s must be in [0, horizon_s={self.horizon_s}], "
                             f"got {self.train_min_horizon_s}")
        if any(h >= self.horizon_s for h in self.loss.horizons_s):
            raise ValueError(f"TrainConfig.loss.horizons_s must be shorter than horizon_s={self.horizon_s}, "
                             f"got {self.loss.horizons_s}")

    def lr_at(self, epoch: int) -> float:
        """Polynomial decay: ``lr * (1 - epoch / epochs) ** lr_power``."""
        return self.lr * max(0.0, 1.0 - epoch / self.epochs) ** self.lr_power

    def to_dict(self) -> dict:
        """Plain dicts, lists, str, float, int, bool and None (safe for ``torch.load(weights_only=True)``)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"TrainConfig: unknown fields {unknown}")
        d = dict(d)
        d["loss"] = LossConfig(**d.get("loss", {}))
        d["model"] = ModelConfig(**d.get("model", {}))
        return cls(**d)

    def differences(self, other: "TrainConfig") -> list[str]:
        """Fields (other than :data:`RESUMABLE_CHANGES`) whose values differ, as ``name: a != b``."""
        a, b = self.to_dict(), other.to_dict()
        out = []
        for k in a:
            if k in RESUMABLE_CHANGES:
                continue
            if isinstance(a[k], dict):
                out += [f"{k}.{j}: {a[k][j]!r} != {b[k].get(j)!r}" for j in a[k] if a[k][j] != b[k].get(j)]
            elif a[k] != b[k]:
                out.append(f"{k}: {a[k]!r} != {b[k]!r}")
        return out

    def with_model(self, **changes) -> "TrainConfig":
        return replace(self, model=replace(self.model, **changes))
