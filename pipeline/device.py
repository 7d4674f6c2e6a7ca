"""The one way a device name becomes a torch device, for every stage and command that runs torch."""
from __future__ import annotations

import torch


def resolve_device(name: str) -> torch.device:
    """``cpu``, ``cuda``, ``cuda:N`` or ``auto`` (CUDA when present) as a torch device.

    A name of another form, or CUDA asked for where torch sees none, is a ValueError that says so.
    """
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name != "cpu" and not name.startswith("cuda"):
        raise ValueError(f"device must be auto, cpu, cuda or cuda:N, got {name!r}")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {name!r} asked for but CUDA is not available; use --device cpu")
    try:
        return torch.device(name)
    except RuntimeError:
        raise ValueError(f"device must be auto, cpu, cuda or cuda:N, got {name!r}") from None


def model_device(name: str) -> torch.device:
    """``resolve_device`` for a command that runs the network, with subnormal floats flushed to zero.

    Weight decay drives some weights (mostly the ego and scene LSTMs' recurrent ones) into the
    subnormal range; on x86 CPUs every multiply that touches one takes a slow microcode path, which
    made epochs about 6x slower. Flushing changes outputs by float noise only
    (``bench/bench_denormal.py`` measures both). The setting is process-wide and harmless on CUDA.
    """
    torch.set_flush_denormal(True)
    return resolve_device(name)


# Torch threads when a command is given 0 (its default). bench/bench_threads.py on the project's 2-core
# machine: training at 1 thread ran at 46.9 samples/s against 5.1 at 2 while other jobs used the cores,
# 24.5 against 2.4 with a busy loop on one core; inference 354 against 75 windows/s. Two threads that
# must meet at every small LSTM matmul stall whenever either core is taken; one never waits.
DEFAULT_THREADS = 1


def set_threads(threads: int) -> int:
    """Torch's CPU threads for a command that runs the network; returns the number set.

    ``threads`` > 0 is taken as is; 0 means :data:`DEFAULT_THREADS`. The one place the setting is
    applied (``ptinet train``, ``evaluate``, ``predict``, ``render``, ``demo``).
    """
    if threads < 0:
        raise ValueError(f"threads must be >= 0 (0: the default, {DEFAULT_THREADS}), got {threads}")
    n = threads or DEFAULT_THREADS
    torch.set_num_threads(n)
    return n
