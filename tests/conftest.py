"""Shared test settings."""

import torch

# The tests run many tiny tensor operations; on this 2-core machine, one intra-op
# thread avoids thread start-up and contention costs that dominate such operations.
torch.set_num_threads(1)
