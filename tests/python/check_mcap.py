#!/usr/bin/env python3
"""Reads `dyad simulate --format both` output back with the independent Python MCAP stack
(`mcap` + `mcap-ros2-support`) and checks that every decoded message equals its CSV row,
and that re-encoding each message with mcap-ros2-support gives the same CDR bytes.

Usage: check_mcap.py DIR     (exit 1 with the first mismatches on failure)
"""
import json
import pathlib
import sys

import numpy as np
import pandas as pd
from mcap.reader import make_reader
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory

CORC_FIELDS = [
    ("stance_interpolation_factor", ["StanceInterpolationFactor"]),
    ("backpack_angle", ["BackPackAngle"]),
    ("backpack_angular_velocity", ["BackPackAngularVelocity"]),
    ("green_button", ["greenButton"]),
    ("time_interaction_subscription", ["TimeInteractionSubscription"]),
    ("dyadic_joint_stiffness", [f"DyadicJointStiffness_{i}" for i in range(1, 5)]),
    ("dyadic_joint_damping", [f"DyadicJointDamping_{i}" for i in range(1, 5)]),
    ("interaction_forces", [f"InteractionForces_{i}" for i in range(1, 6)]),
    ("desired_interaction_forces", [f"DesiredInteractionForces_{i}" for i in range(1, 6)]),
    ("ankle_position_actual", ["AnklePositionActual_1", "AnklePositionActual_2"]),
]


def main():
    out = pathlib.Path(sys.argv[1])
    truth = json.loads((out / "truth.json").read_text())
    failures = []
    checked = 0
    for d in truth["dyads"]:
        for s in d["sessions"]:
            files = s["files"]
            path = out / files["mcap"]
            by_topic = {}
            encoders = {}
            with open(path, "rb") as f:
                reader = make_reader(f, decoder_factories=[DecoderFactory()])
                header = reader.get_header()
                if header.profile != "ros2":
                    failures.append(f"{path.name}: profile {header.profile!r}, expected 'ros2'")
                for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
                    if channel.message_encoding != "cdr" or schema.encoding != "ros2msg":
                        failures.append(f"{path.name}: {channel.topic} encoded {channel.message_encoding}/{schema.encoding}")
                    if schema.name not in encoders:
                        encoders[schema.name] = serialize_dynamic(schema.name, schema.data.decode())[schema.name]
                    if encoders[schema.name](decoded) != bytes(message.data):
                        failures.append(f"{path.name}: {channel.topic} seq {message.sequence}: re-encoded bytes differ")
                    by_topic.setdefault(channel.topic, []).append((schema.name, decoded))
            for role, csv_key, ns in (("patient", "patient_csv", "/X2_SRA_A"), ("therapist", "therapist_csv", "/X2_SRA_B")):
                rows = pd.read_csv(out / files[csv_key], skipinitialspace=True)
                js = by_topic.get(f"{ns}/joint_states", [])
                cs = by_topic.get(f"{ns}/corc_state", [])
                if len(js) != len(rows) or len(cs) != len(rows):
                    failures.append(f"{path.name} {ns}: {len(js)} joint_states and {len(cs)} corc_state messages, CSV has {len(rows)} rows")
                    continue
                if js and js[0][0] != "sensor_msgs/msg/JointState":
                    failures.append(f"{ns}/joint_states has type {js[0][0]}")
                stamp = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for _, m in js])
                if np.max(np.abs(stamp - rows["time"].to_numpy())) > 1e-9:
                    failures.append(f"{path.name} {ns}: header stamps differ from the CSV time column")
                for field, prefix in (("position", "JointPositions"), ("velocity", "JointVelocities"), ("effort", "JointTorques")):
                    got = np.array([getattr(m, field) for _, m in js])
                    want = rows[[f"{prefix}_{i}" for i in range(1, 5)]].to_numpy()
                    bad = np.flatnonzero(np.any(got != want, axis=1))
                    if len(bad):
                        failures.append(f"{path.name} {ns}: {field} differs from {prefix} in {len(bad)} rows, first row {bad[0]}: {got[bad[0]]} vs {want[bad[0]]}")
                names = {tuple(m.name) for _, m in js}
                if names != {("left_hip", "left_knee", "right_hip", "right_knee")}:
                    failures.append(f"{path.name} {ns}: joint names {names}")
                for field, columns in CORC_FIELDS:
                    # uint8 arrays decode as bytes.
                    values = [getattr(m, field) for _, m in cs]
                    got = np.array([list(v) if isinstance(v, (bytes, bytearray)) else np.atleast_1d(v) for v in values], dtype=float)
                    want = rows[columns].to_numpy(dtype=float)
                    bad = np.flatnonzero(np.any(got != want, axis=1))
                    if len(bad):
                        failures.append(f"{path.name} {ns}: {field} differs from {columns[0]} in {len(bad)} rows")
                checked += len(rows)
    if failures:
        print(f"{len(failures)} MCAP checks failed:")
        for f in failures[:30]:
            print(" -", f)
        sys.exit(1)
    print(f"MCAP matches CSV: {checked} rows, every message decoded and re-encoded byte-identically")


if __name__ == "__main__":
    main()
