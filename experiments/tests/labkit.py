"""The lab's tests load its scripts (experiments/), which are not packages, as the product's tests load bench/."""
from tests.scriptkit import REPO, load_script

__all__ = ["REPO", "load_script"]
