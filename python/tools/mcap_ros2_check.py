"""Reads an MCAP file with the official readers: `mcap` and its ROS 2 support.

Every schema in the file is parsed with `mcap_ros2`'s parser (ROS 2's own
`rosidl_adapter`, vendored), every message is decoded with it, and every decoded message is
encoded again with its encoder and compared with the bytes in the file: a schema that
disagrees with the CDR layout reflex writes fails here, even where decoding alone would
silently read garbage.

Prints one JSON object:

    {"schemas": {name: "ok" | error},
     "channels": {topic: {"schema": name, "count": n, "first": {...}, "last": {...},
                          "errors": [...]}},
     "chunk_compressions": ["zstd" | "lz4" | "", ...]}

and exits 1 if any schema failed to parse or any message failed to decode or re-encode.
With ``--all TOPIC`` (repeatable) the channel's entry also has "messages": every decoded
message, in log order.

Usage: python mcap_ros2_check.py recording.mcap [--all /topic ...]
"""

import argparse
import json
import sys

from mcap.reader import make_reader
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic


def plain(value):
    """A decoded ROS 2 message as JSON-ready Python values."""
    if hasattr(value, "__slots__"):
        return {name: plain(getattr(value, name)) for name in value.__slots__}
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
        return [plain(v) for v in value]
    if isinstance(value, float) and value != value:
        return "NaN"
    if isinstance(value, float) and value in (float("inf"), float("-inf")):
        return "inf" if value > 0 else "-inf"
    return value


def main(path, all_topics=()):
    report = {"schemas": {}, "channels": {}}
    failed = False
    codecs = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None:
            print(json.dumps({"error": "no summary section"}))
            return 1
        report["chunk_compressions"] = sorted({c.compression for c in summary.chunk_indexes})
        for schema in summary.schemas.values():
            try:
                if schema.encoding != "ros2msg":
                    raise ValueError(f"schema encoding {schema.encoding!r}, not ros2msg")
                text = schema.data.decode()
                decoders = generate_dynamic(schema.name, text)
                encoders = serialize_dynamic(schema.name, text)
                codecs[schema.id] = (decoders[schema.name], encoders[schema.name])
                report["schemas"][schema.name] = "ok"
            except Exception as e:  # the parser raises many kinds; report them all
                report["schemas"][schema.name] = f"{type(e).__name__}: {e}"
                failed = True
        for schema, channel, message in reader.iter_messages():
            entry = report["channels"].setdefault(
                channel.topic,
                {"schema": schema.name if schema else None, "count": 0, "errors": []},
            )
            codec = codecs.get(schema.id) if schema else None
            if codec is None:
                if len(entry["errors"]) < 3:
                    entry["errors"].append("no parsed schema")
                failed = True
                continue
            decode, encode = codec
            try:
                decoded = decode(message.data)
                again = encode(decoded)
                if bytes(again) != bytes(message.data):
                    raise ValueError(
                        f"re-encoded {len(again)} bytes differ from the {len(message.data)} recorded"
                    )
            except Exception as e:
                if len(entry["errors"]) < 3:
                    entry["errors"].append(f"message {entry['count']}: {type(e).__name__}: {e}")
                failed = True
                entry["count"] += 1
                continue
            if channel.topic in all_topics:
                entry.setdefault("messages", []).append(plain(decoded))
            if entry["count"] == 0:
                entry["first"] = plain(decoded)
            entry["last"] = plain(decoded)
            entry["count"] += 1
    print(json.dumps(report))
    return 1 if failed else 0


if __name__ == "__main__":
    args = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args.add_argument("mcap")
    args.add_argument("--all", action="append", default=[], metavar="TOPIC")
    a = args.parse_args()
    sys.exit(main(a.mcap, set(a.all)))
