"""Independent ROS 2 peer for dyad-node: Eclipse Cyclone DDS (Python binding), no ROS install.

Publishes sensor_msgs/msg/JointState on rt/X2_SRA_A/joint_states at 333 Hz, subscribes the
node's rt/synthetic_therapist/joint_states, and prints JSON with what it sent and received,
plus the largest difference between each received prediction and torch.jit's output for the
window that ends at the sample it answers (so the check does not rest on Rust at all).

usage: dds_peer.py DOMAIN MODEL.pt ROW COUNT
"""

import json
import math
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, sequence, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


JOINTS = ["left_hip", "left_knee", "right_hip", "right_knee"]


def sample(i):
    """A patient stride shape different from the Rust tests' (another peer, other data)."""
    t = i / 333.0
    w = 2 * math.pi / 1.4
    pos = [0.35 + 0.45 * math.sin(w * t), -0.7 + 0.55 * math.sin(w * t + 1.3),
           0.35 + 0.45 * math.sin(w * t + math.pi), -0.7 + 0.55 * math.sin(w * t + math.pi + 1.3)]
    vel = [0.45 * w * math.cos(w * t), 0.55 * w * math.cos(w * t + 1.3),
           0.45 * w * math.cos(w * t + math.pi), 0.55 * w * math.cos(w * t + math.pi + 1.3)]
    return pos + vel


def main():
    domain, model_path, row, count = int(sys.argv[1]), sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(10),
              Policy.Durability.Volatile)
    dp = DomainParticipant(domain)
    writer = DataWriter(dp, Topic(dp, "rt/X2_SRA_A/joint_states", JointState, qos=qos), qos=qos)
    reader = DataReader(dp, Topic(dp, "rt/synthetic_therapist/joint_states", JointState, qos=qos), qos=qos)
    deadline = time.monotonic() + 30
    while not (writer.get_matched_subscriptions() and reader.get_matched_publications()):
        if time.monotonic() > deadline:
            sys.exit("dds_peer: the node was not discovered within 30 s")
        time.sleep(0.02)
    time.sleep(0.3)

    sent, received = [], []
    base_ns = 200 * 10**9
    for i in range(count):
        s = sample(i)
        sent.append(s)
        ns = base_ns + i * 3_003_003
        writer.write(JointState(Header(Time(ns // 10**9, ns % 10**9), ""), JOINTS, s[:4], s[4:], []))
        received += reader.take(N=64)
        time.sleep(0.003)
    expected = count - 49
    deadline = time.monotonic() + 10
    while len(received) < expected and time.monotonic() < deadline:
        received += reader.take(N=64)
        time.sleep(0.005)

    import torch

    model = torch.jit.load(model_path)
    model.eval()
    max_diff = 0.0
    out = []
    for m in received:
        i = (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec - base_ns) // 3_003_003
        window = torch.tensor([sent[i - 49:i + 1]], dtype=torch.float32)
        with torch.no_grad():
            want = model(window)[0, row].tolist()
        got = list(m.position) + list(m.velocity)
        max_diff = max(max_diff, max(abs(a - b) for a, b in zip(got, want)))
        out.append({"index": i, "name": list(m.name), "values": got})
    print(json.dumps({"sent": sent, "received": out, "torch_max_abs_diff": max_diff}))


if __name__ == "__main__":
    main()
