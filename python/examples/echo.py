#!/usr/bin/env python3
"""Prints live samples of one reflex topic, one JSON object per line.

    python3 python/examples/echo.py --domain trailer --topic trailer/state --count 10

A graph with message types of its own: generate their module with
``reflex types --python --graph <graph> --out types.py`` and pass ``--types types.py``.

Uses the official iceoryx2 package (``pip install -r python/requirements.txt``) and the
ctypes types of ``reflex_types``. Exits 0 after ``--count`` samples, 2 if the topic does
not exist (no graph running in the domain), 3 if nothing arrived within ``--timeout``.
"""

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import iceoryx2 as iox2  # noqa: E402

import reflex_types as rt  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--domain", default="trailer")
    p.add_argument("--topic", default="trailer/state")
    p.add_argument("--types", help="a module from `reflex types --python --graph <graph>`")
    p.add_argument("--count", type=int, default=10)
    p.add_argument("--timeout", type=float, default=10.0, help="seconds without a sample before giving up")
    a = p.parse_args()
    topics = rt.load_types(a.types).TOPICS if a.types else rt.TOPICS
    if a.topic not in topics:
        p.error(f"--topic {a.topic!r}: not one of {', '.join(sorted(topics))}")
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    node = rt.node()
    try:
        sub = rt.subscriber(node, a.domain, a.topic, topics)
    except Exception as e:  # the service does not exist: nothing runs in that domain
        print(f"echo.py: cannot open {rt.service_name(a.domain, a.topic)}: {e}", file=sys.stderr)
        return 2
    seen = 0
    last = time.monotonic()
    while seen < a.count:
        sample = sub.receive()
        if sample is None:
            if time.monotonic() - last > a.timeout:
                print(f"echo.py: no sample on {a.topic} for {a.timeout} s", file=sys.stderr)
                return 3
            node.wait(iox2.Duration.from_millis(5))
            continue
        last = time.monotonic()
        print(json.dumps(sample.payload().contents.to_dict()), flush=True)
        seen += 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
