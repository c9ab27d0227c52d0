"""Test-wide settings."""

import torch

# One torch thread, as `ffire train` runs (--threads 1): the learners' matrices are too
# small for threads to pay, and in-process runs then round as the command-line ones do.
torch.set_num_threads(1)
