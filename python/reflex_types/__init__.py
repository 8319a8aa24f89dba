"""reflex's message types for the official iceoryx2 Python package, and helpers to reach a
running graph's topics.

The classes (``messages.py``) are generated from the Rust declarations by
``reflex types --python``: each mirrors one ``#[derive(Message)]`` type field for field and
returns its Rust ``type_name`` from ``type_name()``, which is how iceoryx2 matches a Python
port to a Rust one (with the size and alignment). ``tests/python.rs`` fails when the
committed file differs from what the command prints, and checks every size, alignment and
field offset against Rust.

    import reflex_types as rt

    node = rt.node()                      # reflex's iceoryx2 config (root /dev/shm/iceoryx2)
    sub = rt.subscriber(node, "trailer", "trailer/state")
    sample = sub.receive()                # None when nothing is pending
    if sample is not None:
        state = sample.payload().contents  # an rt.TrailerState
"""

import ctypes
import os

from .messages import *  # noqa: F401,F403  (every message class)
from .messages import MESSAGE_TYPES, TOPICS

#: The iceoryx2 version the Rust side is built with; install the same Python package.
ICEORYX2_VERSION = "0.10.0"


def service_name(domain, topic):
    """The iceoryx2 service name of `topic` in `domain`: ``reflex/<domain>/<topic>``."""
    return f"reflex/{domain}/{topic}"


def layout():
    """Size, alignment, type name and field offsets of every type (for the layout test)."""
    return [
        {
            "type_name": t.type_name(),
            "size": ctypes.sizeof(t),
            "align": ctypes.alignment(t),
            "fields": [[name, getattr(t, name).offset] for name, _ in t._fields_],
        }
        for t in MESSAGE_TYPES
    ]


def config_path():
    """reflex's iceoryx2 config: ``$REFLEX_IPC_CONFIG``, else ``config/iceoryx2.toml`` of
    this repository (the root under ``/dev/shm/iceoryx2``, as every reflex process uses)."""
    env = os.environ.get("REFLEX_IPC_CONFIG")
    if env:
        return env
    return os.path.join(os.path.dirname(__file__), "..", "..", "config", "iceoryx2.toml")


def node(name=None):
    """An iceoryx2 node with reflex's config."""
    import iceoryx2 as iox2

    config = iox2.config.from_file(iox2.FilePath.new(os.path.abspath(config_path())))
    builder = iox2.NodeBuilder.new().config(config)
    if name:
        builder = builder.name(iox2.NodeName.new(name))
    return builder.create(iox2.ServiceType.Ipc)


def open_service(node, domain, topic):
    """Opens the publish-subscribe service of a running graph's topic (never creates it)."""
    import iceoryx2 as iox2

    t = TOPICS[topic]
    return node.service_builder(iox2.ServiceName.new(service_name(domain, topic))).publish_subscribe(t).open()


def subscriber(node, domain, topic):
    """A subscriber to a running graph's topic."""
    return open_service(node, domain, topic).subscriber_builder().create()


def publisher(node, domain, topic):
    """A publisher on a running graph's topic."""
    return open_service(node, domain, topic).publisher_builder().create()
