import os

import torch

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
# small networks: one intra-op thread is fastest, and the suite shares 2 cores with whatever else runs
torch.set_num_threads(1)
