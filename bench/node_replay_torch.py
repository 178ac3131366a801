"""The Python baseline for dyad replay: the same MCAP input stream, paced at the recording's
rate, through a 50-sample ring buffer and torch.jit, one forward per sample (as the authors'
node does, minus ROS). Latency = message handed over -> prediction ready (CDR decode, window,
forward, row pick). Prints JSON: p50/p99/max in us and missed deadlines (> one period late).

usage: node_replay_torch.py SESSION.mcap MODEL.pt ROW [SPEED]
"""

import json
import sys
import time

import numpy as np
import torch
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

JOINTS = ["left_hip", "left_knee", "right_hip", "right_knee"]


def main():
    path, model_path, row = sys.argv[1], sys.argv[2], int(sys.argv[3])
    speed = float(sys.argv[4]) if len(sys.argv) > 4 else 1.0
    torch.set_num_threads(1)
    model = torch.jit.load(model_path)
    model.eval()
    messages = []
    with open(path, "rb") as f:
        for schema, _channel, message in make_reader(f).iter_messages(topics=["/X2_SRA_A/joint_states"]):
            messages.append((message.log_time, message.data))
    decoder = DecoderFactory().decoder_for("cdr", schema)
    ring = np.zeros((50, 8), dtype=np.float32)
    filled = 0
    latencies, missed = [], 0
    period = 1.0 / 333.0
    t0 = messages[0][0]
    start = time.perf_counter()
    with torch.no_grad():
        for log_time, data in messages:
            due = start + (log_time - t0) / 1e9 / speed if speed > 0 else time.perf_counter()
            while True:
                now = time.perf_counter()
                if now >= due:
                    break
                if due - now > 3e-4:
                    time.sleep(due - now - 2e-4)
            received = time.perf_counter()
            m = decoder(data)
            index = [list(m.name).index(j) for j in JOINTS]
            sample = [m.position[i] for i in index] + [m.velocity[i] for i in index]
            ring[:-1] = ring[1:]
            ring[-1] = sample
            filled += 1
            if filled < 50:
                continue
            y = model(torch.from_numpy(ring).unsqueeze(0))
            # A row module (B, 8) is the one row already; a window module (B, 50, 8) is sliced.
            out = (y[0] if y.dim() == 2 else y[0, row]).tolist()
            done = time.perf_counter()
            latencies.append((done - received) * 1e6)
            missed += (done - due) > period
    v = np.sort(np.array(latencies))
    rank = lambda p: float(v[max(int(np.ceil(p * len(v))), 1) - 1])
    print(json.dumps({"count": len(v), "p50_us": rank(0.5), "p99_us": rank(0.99), "max_us": float(v[-1]),
                      "missed_deadlines": int(missed), "last_output": out}))


if __name__ == "__main__":
    main()
