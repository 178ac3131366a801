"""Which DDS domains hear a topic: an independent peer (Eclipse Cyclone DDS, Python binding).

For each domain given, joins it and watches DDS discovery (the built-in DCPSPublication and
DCPSSubscription topics) for SECONDS, then prints JSON {"<domain>": [names], ...}: the topic of
each writer it discovered, and "reader <topic>" for each reader. A domain hears the node when
the node's writers are among them.

usage: domain_listener.py SECONDS DOMAIN [DOMAIN ...]
"""

import json
import sys
import time

from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication, BuiltinTopicDcpsSubscription
from cyclonedds.domain import DomainParticipant


def main():
    seconds = float(sys.argv[1])
    domains = [int(d) for d in sys.argv[2:]]
    readers = {}
    for d in domains:
        participant = DomainParticipant(d)
        readers[d] = (
            participant,
            BuiltinDataReader(participant, BuiltinTopicDcpsPublication),
            BuiltinDataReader(participant, BuiltinTopicDcpsSubscription),
        )
    heard = {d: set() for d in domains}
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for d, (_, writers, subscribers) in readers.items():
            for sample in writers.take(N=100):
                heard[d].add(sample.topic_name)
            for sample in subscribers.take(N=100):
                heard[d].add("reader " + sample.topic_name)
        time.sleep(0.05)
    print(json.dumps({str(d): sorted(t) for d, t in heard.items()}))


if __name__ == "__main__":
    main()
