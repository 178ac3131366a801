"""An independent peer for the robot bundle: PyTorch's own torch.jit.load runs model.pt on the
golden input and must reproduce the golden output (to TOLERANCE, the bound between two float32
implementations of the LSTMs that the Rust side defines once in dyad_tolerance::LSTM_OUTPUT and
passes here), at batch 1 as well as the golden
batch; the manifest must describe the module. The native kernel's weights file, read as plain
safetensors (header length, JSON header, raw little-endian float32) and loaded into eight
torch.nn.LSTM + nn.Linear modules as the manifest's layout note says, must reproduce the same
outputs. Usage: check_bundle.py BUNDLE TOLERANCE. Prints "ok" or raises."""
import json
import sys

import torch

from lstm_weights import eight_lstms, read_safetensors

if len(sys.argv) != 3:
    sys.exit("usage: check_bundle.py BUNDLE_DIR TOLERANCE")
bundle = sys.argv[1]
tolerance = float(sys.argv[2])
golden = json.load(open(f"{bundle}/golden.json"))
manifest = json.load(open(f"{bundle}/manifest.json"))
module = torch.jit.load(f"{bundle}/{manifest['module']}")
x = torch.tensor(golden["input"], dtype=torch.float32)
want = torch.tensor(golden["models"]["model.pt"]["output"], dtype=torch.float32)
assert x.shape[1:] == (50, 8), x.shape
with torch.no_grad():
    got = module(x)
    one = module(x[:1])
diff = (got - want).abs().max().item()
assert diff <= tolerance, f"batch: max |diff| {diff}"
diff1 = (one - want[:1]).abs().max().item()
assert diff1 <= tolerance, f"batch 1: max |diff| {diff1}"
assert manifest["window"] == 50 and manifest["target_offsets"] == [-24, 25], manifest
assert len(manifest["inputs"]) == 8 and len(manifest["outputs"]) == 8
assert manifest["units"]["outputs"][4] == "rad/s"


w = read_safetensors(f"{bundle}/{manifest['native']['weights']}")
outs = []
with torch.no_grad():
    xn = (x - w["input_mean"]) / w["input_std"]
    for lstm, head in eight_lstms(w):
        outs.append(head(lstm(xn)[0]))
    native = torch.cat(outs, -1) * w["output_std"] + w["output_mean"]
diffn = (native - want).abs().max().item()
assert diffn <= tolerance, f"native weights in nn.LSTM: max |diff| {diffn}"
print("ok", diff, diff1, diffn)
