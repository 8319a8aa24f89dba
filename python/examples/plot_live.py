#!/usr/bin/env python3
"""Plots a live reflex stream with matplotlib: one field of one topic against sample time.

    pip install -r python/requirements.txt matplotlib
    python3 python/examples/plot_live.py --domain trailer --topic trailer/state \\
        --field hitch_angles.0 --seconds 10 --png hitch.png

Without ``--png`` a window opens and redraws as samples arrive, until it is closed.
``--field`` is a dotted path into the sample (``cab.heading``, ``ranges.0``,
``header.tick``), as ``reflex_types`` names the fields.
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import iceoryx2 as iox2  # noqa: E402

import reflex_types as rt  # noqa: E402


def field(sample, path):
    v = sample
    for part in path.split("."):
        v = v[int(part)] if part.isdigit() else getattr(v, part)
    return float(v)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--domain", default="trailer")
    p.add_argument("--topic", default="trailer/state", choices=sorted(rt.TOPICS))
    p.add_argument("--field", default="hitch_angles.0")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--png", help="write the plot here after --seconds instead of showing it")
    a = p.parse_args()

    import matplotlib

    if a.png:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    node = rt.node()
    try:
        sub = rt.subscriber(node, a.domain, a.topic)
    except Exception as e:
        print(f"plot_live.py: cannot open {rt.service_name(a.domain, a.topic)}: {e}", file=sys.stderr)
        return 2
    t, y, t0 = [], [], None
    fig, ax = plt.subplots(figsize=(8, 3.5))
    (line,) = ax.plot([], [], lw=1)
    ax.set_xlabel("sample time, s")
    ax.set_ylabel(a.field)
    ax.set_title(f"{a.domain}: {a.topic}")
    end = time.monotonic() + a.seconds
    while time.monotonic() < end or not a.png:
        s = sub.receive()
        if s is None:
            if not a.png:
                line.set_data(t, y)
                ax.relim()
                ax.autoscale_view()
                plt.pause(0.05)
                if not plt.fignum_exists(fig.number):
                    break
            else:
                node.wait(iox2.Duration.from_millis(5))
            continue
        v = s.payload().contents
        ts = v.header.timestamp_ns * 1e-9
        t0 = ts if t0 is None else t0
        t.append(ts - t0)
        y.append(field(v, a.field))
    if a.png:
        line.set_data(t, y)
        ax.relim()
        ax.autoscale_view()
        fig.tight_layout()
        fig.savefig(a.png, dpi=100)
        print(f"plot_live.py: {len(t)} samples -> {a.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
