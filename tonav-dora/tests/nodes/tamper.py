"""A dora node between the simulator (and its segmenter) and the mission node that
forwards every message unchanged except every 25th of each kind, which it spoils the
way a broken driver would: an image with an encoding the mission does not take, a
depth frame of the wrong size, a mask answer without its capture stamp.

Used by tonav-dora/tests/dataflow.rs (malformed_messages_are_counted_...).
"""

import pyarrow as pa
from dora import Node

EVERY = 25


def main():
    node = Node()
    seen = {"image": 0, "depth": 0, "masks": 0}
    for event in node:
        if event["type"] != "INPUT":
            continue
        key = event["id"]
        if key not in seen:
            continue
        seen[key] += 1
        data = event["value"]
        meta = dict(event["metadata"])
        if seen[key] % EVERY == 0:
            if key == "image":
                meta["encoding"] = "yuv422"
            elif key == "depth":
                data = data.slice(0, len(data) - 1)
            else:
                meta.pop("timestamp", None)
        node.send_output(key, data, meta)


if __name__ == "__main__":
    main()
