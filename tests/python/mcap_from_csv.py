#!/usr/bin/env python3
"""Writes a ROS 2 MCAP with Python's mcap-ros2-support from a patient and a therapist CORC CSV:
JointState on /X2_SRA_{A,B}/joint_states and dyad_msgs/msg/CorcState on .../corc_state, one
message per CSV row (duplicates included), stamped with the CSV time.

Usage: mcap_from_csv.py PATIENT.csv THERAPIST.csv OUT.mcap
"""
import sys

import pandas as pd
from mcap_ros2.writer import Writer

HEADER_DEPS = """================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id

================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""
JOINT_STATE = "std_msgs/Header header\n\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n\n" + HEADER_DEPS
CORC_STATE = """std_msgs/Header header
float64 stance_interpolation_factor
float64 backpack_angle
float64 backpack_angular_velocity
uint8 green_button
float64 time_interaction_subscription
float64[4] dyadic_joint_stiffness
float64[4] dyadic_joint_damping
float64[5] interaction_forces
float64[5] desired_interaction_forces
uint8[2] ankle_position_actual

""" + HEADER_DEPS


def cols(row, prefix, n):
    return [float(row[f"{prefix}_{i}"]) for i in range(1, n + 1)]


def main():
    patient, therapist, out = sys.argv[1:4]
    with open(out, "wb") as f:
        w = Writer(f)
        js = w.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE)
        cs = w.register_msgdef("dyad_msgs/msg/CorcState", CORC_STATE)
        for path, ns in ((patient, "/X2_SRA_A"), (therapist, "/X2_SRA_B")):
            df = pd.read_csv(path, skipinitialspace=True)
            for seq, row in enumerate(df.to_dict("records")):
                micros = round(row["time"] * 1e6)
                header = {"stamp": {"sec": micros // 1_000_000, "nanosec": (micros % 1_000_000) * 1000}, "frame_id": ""}
                t_ns = micros * 1000
                w.write_message(f"{ns}/joint_states", js, {
                    "header": header,
                    "name": ["left_hip", "left_knee", "right_hip", "right_knee"],
                    "position": cols(row, "JointPositions", 4),
                    "velocity": cols(row, "JointVelocities", 4),
                    "effort": cols(row, "JointTorques", 4),
                }, log_time=t_ns, publish_time=t_ns, sequence=seq)
                w.write_message(f"{ns}/corc_state", cs, {
                    "header": header,
                    "stance_interpolation_factor": float(row["StanceInterpolationFactor"]),
                    "backpack_angle": float(row["BackPackAngle"]),
                    "backpack_angular_velocity": float(row["BackPackAngularVelocity"]),
                    "green_button": int(row["greenButton"]),
                    "time_interaction_subscription": float(row["TimeInteractionSubscription"]),
                    "dyadic_joint_stiffness": cols(row, "DyadicJointStiffness", 4),
                    "dyadic_joint_damping": cols(row, "DyadicJointDamping", 4),
                    "interaction_forces": cols(row, "InteractionForces", 5),
                    "desired_interaction_forces": cols(row, "DesiredInteractionForces", 5),
                    "ankle_position_actual": bytes([int(row["AnklePositionActual_1"]), int(row["AnklePositionActual_2"])]),
                }, log_time=t_ns, publish_time=t_ns, sequence=seq)
        w.finish()
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
