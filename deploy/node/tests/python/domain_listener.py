"""Which DDS domains hear a topic: an independent peer (Eclipse Cyclone DDS, Python binding).

For each domain given, joins it and watches DDS discovery (the built-in DCPSPublication topic)
for SECONDS, then prints JSON {"<domain>": [topic names of the writers it discovered], ...}.
A domain hears the node when the node's writer of TOPIC is among them.

usage: domain_listener.py SECONDS DOMAIN [DOMAIN ...]
"""

import json
import sys
import time

from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication
from cyclonedds.domain import DomainParticipant


def main():
    seconds = float(sys.argv[1])
    domains = [int(d) for d in sys.argv[2:]]
    readers = {}
    for d in domains:
        participant = DomainParticipant(d)
        readers[d] = (participant, BuiltinDataReader(participant, BuiltinTopicDcpsPublication))
    heard = {d: set() for d in domains}
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for d, (_, reader) in readers.items():
            for sample in reader.take(N=100):
                heard[d].add(sample.topic_name)
        time.sleep(0.05)
    print(json.dumps({str(d): sorted(t) for d, t in heard.items()}))


if __name__ == "__main__":
    main()
