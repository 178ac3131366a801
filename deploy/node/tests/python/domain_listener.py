"""Which DDS domains hear a topic: an independent peer (Eclipse Cyclone DDS, Python binding).

Joins each domain given and watches DDS discovery (the built-in DCPSPublication and
DCPSSubscription topics), then prints JSON {"<domain>": [names], ...}: the topic of each writer
it discovered, and "reader <topic>" for each reader. A domain hears the node when the node's
writers are among them.

It watches until every name in WANTED (JSON {"<domain>": [names]}) has been heard on its domain
and GRACE_S seconds more — so a domain that should stay silent is watched at least as long as
discovery took on the one that heard — or until DEADLINE_S, whichever comes first. A node that
loads its model slowly on a busy machine is waited for rather than missed.

usage: domain_listener.py DEADLINE_S GRACE_S WANTED DOMAIN [DOMAIN ...]
"""

import json
import sys
import time

from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication, BuiltinTopicDcpsSubscription
from cyclonedds.domain import DomainParticipant


def main():
    deadline_s = float(sys.argv[1])
    grace_s = float(sys.argv[2])
    wanted = {int(d): set(names) for d, names in json.loads(sys.argv[3]).items()}
    domains = [int(d) for d in sys.argv[4:]]
    readers = {}
    for d in domains:
        participant = DomainParticipant(d)
        readers[d] = (
            participant,
            BuiltinDataReader(participant, BuiltinTopicDcpsPublication),
            BuiltinDataReader(participant, BuiltinTopicDcpsSubscription),
        )
    heard = {d: set() for d in domains}
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        for d, (_, writers, subscribers) in readers.items():
            for sample in writers.take(N=100):
                heard[d].add(sample.topic_name)
            for sample in subscribers.take(N=100):
                heard[d].add("reader " + sample.topic_name)
        if all(names <= heard.get(d, set()) for d, names in wanted.items()):
            end = min(end, time.monotonic() + grace_s)
            wanted = {}
        time.sleep(0.05)
    print(json.dumps({str(d): sorted(t) for d, t in heard.items()}))


if __name__ == "__main__":
    main()
