import os

import torch

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
# small tensors: one intra-op thread is fastest (intra-op threads only add contention on 2 shared
# cores, up to 10x slower); every test file gets it from here
torch.set_num_threads(1)
