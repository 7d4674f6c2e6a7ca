"""Load one of the lab's scripts (experiments/), which are not packages, as a module for its tests."""
import importlib.util
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def load_script(relpath: str):
    """The module of ``REPO / relpath``, executed afresh."""
    path = REPO / relpath
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
