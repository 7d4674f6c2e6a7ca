"""The lab's tests share the product suite's rule: one torch thread unless a test asks for more."""
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
