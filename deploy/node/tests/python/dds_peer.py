"""Independent ROS 2 peer for dyad-node: Eclipse Cyclone DDS (Python binding), no ROS install.

Publishes sensor_msgs/msg/JointState on rt/X2_SRA_A/joint_states at 333 Hz, subscribes the
node's rt/synthetic_therapist/joint_states, its trajectory_msgs/msg/JointTrajectory on
rt/synthetic_therapist_controller/joint_trajectory and the diagnostic_msgs/msg/DiagnosticArray
on rt/diagnostics, and prints JSON with what it sent and received, plus the largest
difference between each received prediction (and each trajectory point) and torch.jit's output
for the window that ends at the sample it answers (so the check does not rest on Rust at all).

It also publishes rosgraph_msgs/msg/Clock on rt/clock, the node running under use_sim_time: a
tick with each sample's stamp, and every 10 ms of a pause. After COUNT samples it pauses PAUSE_S
seconds (the clock runs on, the node's input goes stale) and then sends COUNT more, so the
diagnostics show the level go to STALE and back to OK, stamped with the simulated time. It
subscribes the status topic (DiagnosticStatus) as well. The types are declared here
from ROS 2's .msg layouts and DDS type names, not from the node's Rust structs.

usage: dds_peer.py DOMAIN MODEL.pt ROW COUNT PAUSE_S
"""

import json
import math
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, sequence, uint8, uint32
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


@dataclass
class Duration(IdlStruct, typename="builtin_interfaces::msg::dds_::Duration_"):
    sec: int32
    nanosec: uint32


@dataclass
class JointTrajectoryPoint(IdlStruct, typename="trajectory_msgs::msg::dds_::JointTrajectoryPoint_"):
    positions: sequence[float64]
    velocities: sequence[float64]
    accelerations: sequence[float64]
    effort: sequence[float64]
    time_from_start: Duration


@dataclass
class JointTrajectory(IdlStruct, typename="trajectory_msgs::msg::dds_::JointTrajectory_"):
    header: Header
    joint_names: sequence[str]
    points: sequence[JointTrajectoryPoint]


@dataclass
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str
    value: str


@dataclass
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: uint8
    name: str
    message: str
    hardware_id: str
    values: sequence[KeyValue]


@dataclass
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header
    status: sequence[DiagnosticStatus]


@dataclass
class Clock(IdlStruct, typename="rosgraph_msgs::msg::dds_::Clock_"):
    clock: Time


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
    pause_s = float(sys.argv[5])
    qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(10),
              Policy.Durability.Volatile)
    dp = DomainParticipant(domain)
    writer = DataWriter(dp, Topic(dp, "rt/X2_SRA_A/joint_states", JointState, qos=qos), qos=qos)
    reader = DataReader(dp, Topic(dp, "rt/synthetic_therapist/joint_states", JointState, qos=qos), qos=qos)
    trajectories = DataReader(
        dp, Topic(dp, "rt/synthetic_therapist_controller/joint_trajectory", JointTrajectory, qos=qos), qos=qos)
    diagnostics = DataReader(dp, Topic(dp, "rt/diagnostics", DiagnosticArray, qos=qos), qos=qos)
    statuses = DataReader(dp, Topic(dp, "rt/synthetic_therapist/status", DiagnosticStatus, qos=qos), qos=qos)
    clock = DataWriter(dp, Topic(dp, "rt/clock", Clock, qos=qos), qos=qos)
    readers = [reader, trajectories, diagnostics, statuses]
    deadline = time.monotonic() + 30
    while not (writer.get_matched_subscriptions() and clock.get_matched_subscriptions()
               and all(r.get_matched_publications() for r in readers)):
        if time.monotonic() > deadline:
            sys.exit("dds_peer: the node was not discovered within 30 s")
        time.sleep(0.02)
    time.sleep(0.3)

    sent, received, windows, arrays, status_msgs = [], [], [], [], []

    def take():
        nonlocal received, windows, arrays, status_msgs
        received += reader.take(N=64)
        windows += trajectories.take(N=64)
        arrays += [(time.monotonic(), a) for a in diagnostics.take(N=16)]
        status_msgs += statuses.take(N=16)

    def tick(ns):
        clock.write(Clock(Time(ns // 10**9, ns % 10**9)))

    base_ns = 200 * 10**9
    # Two bursts of COUNT samples with a silence between (the stamps jump with it).
    for i in range(2 * count):
        if i == count:
            # Simulated time runs on through the pause: the input goes stale on /clock time.
            last_ns = base_ns + (count - 1) * 3_003_003
            start = time.monotonic()
            while time.monotonic() < start + pause_s:
                tick(last_ns + int((time.monotonic() - start) * 1e9))
                take()
                time.sleep(0.01)
        s = sample(i)
        sent.append(s)
        ns = base_ns + i * 3_003_003 + (i >= count) * int(pause_s * 1e9)
        tick(ns)
        writer.write(JointState(Header(Time(ns // 10**9, ns % 10**9), ""), JOINTS, s[:4], s[4:], []))
        take()
        time.sleep(0.003)
    expected = 2 * (count - 49)
    deadline = time.monotonic() + 10
    while (len(received) < expected or len(windows) < expected) and time.monotonic() < deadline:
        take()
        time.sleep(0.005)
    # The node reports at its diagnostics rate: wait for the array after the second burst.
    end = time.monotonic() + 3
    while time.monotonic() < end:
        take()
        time.sleep(0.05)

    import torch

    model = torch.jit.load(model_path)
    model.eval()
    def index(stamp):
        ns = stamp.sec * 10**9 + stamp.nanosec - base_ns
        if ns >= count * 3_003_003 + int(pause_s * 1e9):
            ns -= int(pause_s * 1e9)
        return round(ns / 3_003_003)

    def torch_window(i):
        window = torch.tensor([sent[i - 49:i + 1]], dtype=torch.float32)
        with torch.no_grad():
            return model(window)[0]

    max_diff, traj_diff = 0.0, 0.0
    out, out_windows = [], []
    for m in received:
        i = index(m.header.stamp)
        want = torch_window(i)[row].tolist()
        got = list(m.position) + list(m.velocity)
        max_diff = max(max_diff, max(abs(a - b) for a, b in zip(got, want)))
        out.append({"index": i, "name": list(m.name), "values": got})
    for m in windows:
        i = index(m.header.stamp)
        rows = torch_window(i)
        points = []
        for k, p in enumerate(m.points):
            got = list(p.positions) + list(p.velocities)
            want = rows[row + k].tolist()
            traj_diff = max(traj_diff, max(abs(a - b) for a, b in zip(got, want)))
            points.append({"values": got,
                           "time_from_start_ns": p.time_from_start.sec * 10**9 + p.time_from_start.nanosec})
        out_windows.append({"index": i, "joint_names": list(m.joint_names), "points": points})
    t0 = arrays[0][0] if arrays else 0.0
    out_arrays = [{"at_s": at - t0, "header_ns": a.header.stamp.sec * 10**9 + a.header.stamp.nanosec,
                   "status": [{"level": int(s.level), "name": s.name, "message": s.message,
                               "hardware_id": s.hardware_id,
                               "values": {kv.key: kv.value for kv in s.values}} for s in a.status]}
                  for at, a in arrays]
    out_statuses = [{"level": int(s.level), "keys": [kv.key for kv in s.values]} for s in status_msgs]
    print(json.dumps({"sent": sent, "received": out, "trajectories": out_windows, "diagnostics": out_arrays,
                      "statuses": out_statuses, "base_ns": base_ns,
                      "last_ns": base_ns + (2 * count - 1) * 3_003_003 + int(pause_s * 1e9),
                      "torch_max_abs_diff": max_diff, "trajectory_torch_max_abs_diff": traj_diff}))


if __name__ == "__main__":
    main()
