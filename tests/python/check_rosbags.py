#!/usr/bin/env python3
"""Reads an MCAP with `rosbags` (an independent ROS 2 bag reader, PyPI), whose message types come
from the MCAP's own schemas, not from our code, and prints every message as JSON, in log order:

  {"topics": {TOPIC: MSGTYPE}, "messages": [[TOPIC, LOG_TIME_NS, {field: value, ...}], ...]}

Fields keep their ROS 2 names; a header's stamp becomes {"sec": .., "nanosec": ..}, arrays become
lists, and a float becomes the text of its shortest exact repr (a JSON reader may round a number). The Rust tests compare these values with their own decoding.

Usage: check_rosbags.py FILE.mcap
"""
import json
import pathlib
import sys

import numpy as np
from rosbags.highlevel import AnyReader


def plain(value, typestore):
    """A message or field as JSON values, a float as its exact repr text (JSON readers may round).
    A message keeps its fields, not its constants (OK, WARN, ...), as the typestore defines them
    from the MCAP's schema."""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (bool, int, str)) or value is None:
        return value
    if isinstance(value, np.ndarray):
        return [plain(v, typestore) for v in value.tolist()]
    if isinstance(value, (list, tuple)):
        return [plain(v, typestore) for v in value]
    if isinstance(value, np.generic):
        return plain(value.item(), typestore)
    if hasattr(value, "__msgtype__"):
        _constants, fields = typestore.fielddefs[value.__msgtype__]
        return {name: plain(getattr(value, name), typestore) for name, *_ in fields}
    raise TypeError(f"cannot turn {type(value).__name__} into JSON")


def main():
    path = pathlib.Path(sys.argv[1])
    topics, messages = {}, []
    with AnyReader([path]) as reader:
        for conn in reader.connections:
            topics[conn.topic] = conn.msgtype
        for conn, log_time_ns, raw in reader.messages():
            messages.append([conn.topic, log_time_ns, plain(reader.deserialize(raw, conn.msgtype), reader.typestore)])
    json.dump({"topics": topics, "messages": messages}, sys.stdout, allow_nan=True)


if __name__ == "__main__":
    main()
