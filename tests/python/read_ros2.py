"""Reads every message of a rosbag2 folder with `rosbags` (its own CDR deserialiser and the ROS 2
Humble type store), as a ROS 2 user's tools would.

usage: read_ros2.py BAG CORPUS
    ->  {"counts": {topic: n}, "first_scan": [...], "corpus_first_scan": [...], "frames": {...}}

`corpus_first_scan` is the corpus's first /lidar/scan, read with the official MCAP reader.
"""

import json
import sys
from pathlib import Path

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore


def main():
    store = get_typestore(Stores.ROS2_HUMBLE)
    counts, frames, first_scan = {}, {}, None
    with Reader(Path(sys.argv[1])) as reader:
        for connection, _, raw in reader.messages():
            msg = store.deserialize_cdr(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            header = getattr(msg, "header", None)
            if header is not None:
                frames[connection.topic] = header.frame_id
            if connection.topic == "/scan" and first_scan is None:
                first_scan = [float(r) for r in msg.ranges]
            if connection.topic == "/tf_static":
                children = set(frames.get("/tf_static children", [])) | {t.child_frame_id for t in msg.transforms}
                frames["/tf_static children"] = sorted(children)
    corpus_first_scan = None
    with open(sorted(Path(sys.argv[2]).glob("shard-*.mcap"))[0], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, _, scan in reader.iter_decoded_messages(topics=["/lidar/scan"]):
            corpus_first_scan = [float(r) for r in scan.ranges]
            break
    out = {"counts": counts, "first_scan": first_scan, "corpus_first_scan": corpus_first_scan, "frames": frames}
    # json.dumps writes inf as Infinity, which strict JSON readers refuse: null instead.
    for key in ["first_scan", "corpus_first_scan"]:
        out[key] = [r if r == r and abs(r) != float("inf") else None for r in out[key]]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
