"""Command line: ``ptinet-prep`` (offline pipeline stages) and ``ptinet`` (train, evaluate, demo).

This module only parses options into the stages' frozen config dataclasses and
prints their results; the stages know nothing of click.
"""
from __future__ import annotations

import sys

import click


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def prep():
    """Offline pipeline: dataset annotations and videos -> per-track HDF5 shards.

    \b
    Typical run:
      ptinet-prep extract --dataset jaad     # data/JAAD -> shards/
      ptinet-prep flow                       # optical flow into shards/
      ptinet-prep status                     # what is done, failed, pending
    """


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def main():
    """PTINet: train on shards, evaluate on stated protocols, run the demo."""


def fail(message: str, code: int = 2) -> None:
    click.secho(f"error: {message}", fg="red", err=True)
    sys.exit(code)


if __name__ == "__main__":
    main()
