#!/usr/bin/env python3
"""A learner node in Python, for `reflex swap learner --exec`: it follows the documented
learner protocol over the official iceoryx2 package.

    reflex launch trailer --mode realtime --rate 100 --duration 60      # terminal 1
    reflex swap learner --domain trailer --no-checkpoint \\
        --exec "$(pwd)/.venv/bin/python" "$(pwd)/python/examples/learner.py"   # terminal 2

The protocol (README, "External learners"):
- read ``trailer/state``; answer each state with a ``learner/command`` for the same tick,
  with the header's ``incarnation`` from ``REFLEX_INCARNATION`` and its ``source_node``
  from ``REFLEX_NODE_INDEX``, and notify the topic's event service so the supervisor wakes;
- once it keeps up (10 states answered, the shadow phase of a swap) publish ``Ready``
  (state 1) on ``graph/status``;
- stop on SIGTERM.

The policy is a proportional controller on the hitch and goal angles, not a trained one:
replace ``policy`` with your own. ``REFLEX_SWAP_CHECKPOINT`` (a Rust learner's state) is
not read: start it with ``--no-checkpoint``.
"""

import math
import os
import signal
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import iceoryx2 as iox2  # noqa: E402

import reflex_types as rt  # noqa: E402

READY = 1
SHADOW_STATES = 10
MAX_STEERING = math.radians(30.0)


#: Backing up at the trailer world's full speed, m/s.
BACKING_SPEED = -0.2


def policy(state):
    """Steering angle (rad) and speed (m/s, negative backs up) for a trailer state."""
    hitch = state.hitch_angles[0]
    steering = 2.0 * hitch + 1.0 * state.goal_angle
    return max(-MAX_STEERING, min(MAX_STEERING, steering)), BACKING_SPEED


class Port:
    """A publisher and its event notifier: how a reflex topic is written."""

    def __init__(self, node, domain, topic, message_type):
        name = iox2.ServiceName.new(rt.service_name(domain, topic))
        self.type = message_type
        self.publisher = node.service_builder(name).publish_subscribe(self.type).open().publisher_builder().create()
        self.notifier = node.service_builder(name).event().open().notifier_builder().create()
        self.sequence = 0

    def send(self, value, tick, node_index, incarnation):
        value.header = rt.SampleHeader(self.sequence, tick, time_ns(), node_index, incarnation)
        self.sequence += 1
        self.publisher.send_copy(value)
        self.notifier.notify()


def time_ns():
    # CLOCK_MONOTONIC, the clock every reflex header uses.
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def main():
    domain = os.environ.get("REFLEX_DOMAIN", "trailer")
    node_index = int(os.environ.get("REFLEX_NODE_INDEX", "0"))
    incarnation = int(os.environ.get("REFLEX_INCARNATION", "0"))
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    signal.signal(signal.SIGINT, lambda *_: stop.append(True))
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    node = rt.node()
    states = rt.subscriber(node, domain, "trailer/state")
    # The actuation path carries the world's own command type: the trailer's here.
    commands = Port(node, domain, "learner/command", rt.TrailerCommand)
    status = Port(node, domain, "graph/status", rt.NodeStatus)
    answered = 0
    print(f"learner.py: domain {domain}, node {node_index}, incarnation {incarnation}", flush=True)
    while not stop:
        sample = states.receive()
        if sample is None:
            try:
                node.wait(iox2.Duration.from_micros(200))
            except Exception:
                break  # iceoryx2 saw SIGTERM/SIGINT
            continue
        state = sample.payload().contents
        cmd = rt.TrailerCommand()
        cmd.steering_angle, cmd.speed = policy(state)
        commands.send(cmd, state.header.tick, node_index, incarnation)
        answered += 1
        if answered == SHADOW_STATES:
            ready = rt.NodeStatus()
            ready.node_index, ready.state, ready.ticks_processed = node_index, READY, answered
            status.send(ready, state.header.tick, node_index, incarnation)
            print(f"learner.py: ready after {answered} states", flush=True)
    print(f"learner.py: stopping after {answered} states", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
