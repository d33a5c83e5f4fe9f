"""The HiMAP policy network in PyTorch, written independently of the Rust code,
and a reader for himap model files (safetensors + `himap` JSON metadata).

Used by scripts/golden_logits.py (test fixture) and scripts/bench_torch.py (the
side-by-side benchmark). Architecture: docs/REFERENCE.md "Network" (PRIMAL's VGG
+ single-step LSTM, no value/blocking heads); module names match the tensor
names in the model file.

Running it: the project's venv has torch 2.15.0 (a CUDA build) installed with
--no-deps. Install torch's Python deps once (no other torch):
    .venv/bin/pip install numpy typing_extensions sympy networkx jinja2 fsspec filelock
and run with the CUDA stand-ins on the library path:
    LD_LIBRARY_PATH=$(scripts/torch-cpu-shim.sh) .venv/bin/python scripts/...
(importing this module sets lazy binding before torch loads; see the shim script).
"""
import json
import os
import struct
import sys

sys.setdlopenflags(os.RTLD_LAZY | os.RTLD_GLOBAL)

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch import nn  # noqa: E402

GOAL_EMBEDDING = 12
ACTIONS = 5
# Input channels per observation (the model file's `observation`): the paper's
# four, and the cost-to-go variant's four more (one per move).
CHANNELS = {"paper": 4, "cost-to-go": 8}


class HimapNet(nn.Module):
    def __init__(self, hidden=512, channels=4):
        super().__init__()
        r = hidden
        q, h = r // 4, r // 2
        self.conv1a = nn.Conv2d(channels, q, 3, padding=1)
        self.conv1b = nn.Conv2d(q, q, 3, padding=1)
        self.conv1c = nn.Conv2d(q, q, 3, padding=1)
        self.conv2a = nn.Conv2d(q, h, 3, padding=1)
        self.conv2b = nn.Conv2d(h, h, 3, padding=1)
        self.conv2c = nn.Conv2d(h, h, 3, padding=1)
        self.conv3 = nn.Conv2d(h, r - GOAL_EMBEDDING, 2)
        self.goal = nn.Linear(3, GOAL_EMBEDDING)
        self.fc1 = nn.Linear(r, r)
        self.fc2 = nn.Linear(r, r)
        self.lstm = nn.LSTM(r, r, batch_first=True)
        self.policy = nn.Linear(r, ACTIONS)
        self.pool = nn.MaxPool2d(2)
        self.relu = nn.ReLU()

    def forward(self, maps, goal):
        x = self.relu(self.conv1a(maps))
        x = self.relu(self.conv1b(x))
        x = self.pool(self.relu(self.conv1c(x)))
        x = self.relu(self.conv2a(x))
        x = self.relu(self.conv2b(x))
        x = self.pool(self.relu(self.conv2c(x)))
        x = torch.flatten(self.relu(self.conv3(x)), 1)
        cat = torch.cat([x, self.goal(goal)], 1)
        h = self.relu(self.fc2(self.relu(self.fc1(cat)))) + cat
        # One step from the zero state (PyTorch's default when none is given).
        out, _ = self.lstm(h.unsqueeze(1))
        return self.policy(out[:, 0])


# safetensors dtypes this project writes: model weights (F32), dataset shards (U8, U32, F32).
NUMPY_DTYPES = {"F32": "<f4", "U32": "<u4", "U8": np.uint8}


def read_safetensors(path):
    """(tensors by name as numpy arrays, metadata dict)."""
    with open(path, "rb") as f:
        data = f.read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n])
    meta = header.pop("__metadata__", {})
    body = data[8 + n :]
    tensors = {}
    for name, info in header.items():
        assert info["dtype"] in NUMPY_DTYPES, f"{name}: {info['dtype']}"
        start, end = info["data_offsets"]
        dtype = NUMPY_DTYPES[info["dtype"]]
        tensors[name] = np.frombuffer(body[start:end], dtype=dtype).reshape(info["shape"]).copy()
    return tensors, meta


def load_model(path):
    """A HimapNet with the file's weights, and the file's himap metadata."""
    tensors, meta = read_safetensors(path)
    info = json.loads(meta["himap"])
    net = HimapNet(info["hidden"], CHANNELS[info.get("observation", "paper")])
    state = {k: torch.from_numpy(v) for k, v in tensors.items()}
    net.load_state_dict(state, strict=True)
    net.eval()
    return net, info


def fixed_inputs(batch, view, seed, channels=4):
    """Deterministic observations from a small LCG (no RNG library involved),
    so the Rust test can read them back from the fixture exactly."""
    state = seed & 0xFFFFFFFF

    def nxt():
        nonlocal state
        state = (state * 1664525 + 1013904223) & 0xFFFFFFFF
        return state / 2**32

    maps = [1.0 if nxt() < 0.3 else 0.0 for _ in range(batch * channels * view * view)]
    vec = [round(nxt() * 2 - 1, 4) for _ in range(batch * 3)]
    return maps, vec
