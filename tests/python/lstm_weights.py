"""dyad's eight-LSTM weights read without dyad: a safetensors file parsed by hand (header length,
JSON header, raw little-endian float32) and loaded into eight torch.nn.LSTM(8, 50) +
nn.Linear(50, 1), PyTorch's own layout (w_ih (8, 200, 8), w_hh (8, 200, 50), b_ih and b_hh
(8, 200), head_w (8, 50), head_b (8)). Shared by check_bundle.py and bench/st_diagnose.py."""
import json
import struct

import torch


def read_safetensors(path):
    raw = open(path, "rb").read()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    data = raw[8 + n :]
    out = {}
    for name, t in header.items():
        if name == "__metadata__":
            continue
        assert t["dtype"] == "F32", f"{path}: tensor {name} is {t['dtype']}, expected F32"
        lo, hi = t["data_offsets"]
        out[name] = torch.frombuffer(bytearray(data[lo:hi]), dtype=torch.float32).view(t["shape"])
    return out


def eight_lstms(w):
    """(lstm, head) per output feature, batch-first, weights copied from `w`."""
    groups = []
    with torch.no_grad():
        for g in range(w["w_ih"].shape[0]):
            lstm, head = torch.nn.LSTM(8, 50, batch_first=True), torch.nn.Linear(50, 1)
            lstm.weight_ih_l0.copy_(w["w_ih"][g])
            lstm.weight_hh_l0.copy_(w["w_hh"][g])
            lstm.bias_ih_l0.copy_(w["b_ih"][g])
            lstm.bias_hh_l0.copy_(w["b_hh"][g])
            head.weight.copy_(w["head_w"][g].view(1, 50))
            head.bias.copy_(w["head_b"][g].view(1))
            groups.append((lstm, head))
    return groups
