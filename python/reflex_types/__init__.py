"""ctypes definitions of every reflex sample type, for the official iceoryx2 Python package.

Each class mirrors one ``#[repr(C)]`` Rust type in ``runtime/src/samples.rs`` field for field
and returns the Rust ``type_name`` from ``type_name()``, which is how iceoryx2 matches a
Python subscriber to a Rust publisher (with the size and alignment). ``tests/python.rs``
checks every size, alignment, field offset and type name against the Rust definitions.

    import iceoryx2 as iox2
    import reflex_types as rt

    node = rt.node()                      # reflex's iceoryx2 config (root /dev/shm/iceoryx2)
    sub = rt.subscriber(node, "trailer", "trailer/state")
    sample = sub.receive()                # None when nothing is pending
    if sample is not None:
        state = sample.payload().contents  # an rt.TrailerState
"""

import ctypes
import os

u8, u32, u64, f32, f64 = (
    ctypes.c_uint8,
    ctypes.c_uint32,
    ctypes.c_uint64,
    ctypes.c_float,
    ctypes.c_double,
)

#: The iceoryx2 version the Rust side is built with; install the same Python package.
ICEORYX2_VERSION = "0.10.0"

LIDAR_MAX_BEAMS = 360
TURTLE_MAX_CYLINDERS = 4
PARTITION_MAX_DIMS = 3
PARTITION_MAX_UNITS = 32


class _Sample(ctypes.Structure):
    """A sample type: its Rust type name, and its fields as a dict."""

    _rust_name = ""

    @classmethod
    def type_name(cls):
        return cls._rust_name

    def to_dict(self):
        return {name: _plain(getattr(self, name)) for name, _ in self._fields_}


def _plain(v):
    if isinstance(v, ctypes.Structure):
        return v.to_dict() if hasattr(v, "to_dict") else {n: _plain(getattr(v, n)) for n, _ in v._fields_}
    if isinstance(v, ctypes.Array):
        return [_plain(x) for x in v]
    return v


def _sample(rust_name, fields):
    return type(rust_name.split("::")[-1], (_Sample,), {"_fields_": fields, "_rust_name": rust_name})


SampleHeader = _sample(
    "reflex::SampleHeader",
    [("sequence", u64), ("tick", u64), ("timestamp_ns", u64), ("source_node", u32), ("incarnation", u32)],
)
Pose2 = _sample("reflex::Pose2", [("x", f64), ("y", f64), ("heading", f64)])
Cylinder = _sample("reflex::Cylinder", [("x", f64), ("y", f64), ("radius", f64)])

TrailerState = _sample(
    "reflex::TrailerState",
    [
        ("header", SampleHeader),
        ("trial", u32),
        ("trial_tick", u32),
        ("outcome", u32),
        ("trailer_count", u32),
        ("goal_angle", f64),
        ("hitch_angles", f64 * 2),
        ("cab", Pose2),
        ("trailers", Pose2 * 2),
        ("goal", f64 * 2),
    ],
)
NavState = _sample(
    "reflex::NavState",
    [("header", SampleHeader)]
    + [(n, u32) for n in ("episode", "step", "outcome", "state", "applied_action", "obstacle_seen")]
    + [("x_mm", f64), ("y_mm", f64), ("heading_deg", f64), ("target", f64 * 2)]
    + [(n, f64) for n in ("d_tar_mm", "theta_tar_deg", "d_obs_mm", "theta_obs_deg", "reward", "episode_return")],
)
TdLearnerStatus = _sample(
    "reflex::TdLearnerStatus",
    [("header", SampleHeader), ("episodes", u32), ("q_entries", u32), ("epsilon", f64), ("last_return", f64)],
)
TurtleState = _sample(
    "reflex::TurtleState",
    [("header", SampleHeader)]
    + [
        (n, u32)
        for n in (
            "episode",
            "step",
            "trial",
            "outcome",
            "episode_over",
            "goals",
            "stage",
            "beam_count",
            "cylinder_count",
            "nearest_index",
            "action_count",
        )
    ]
    + [("max_angular_speed", f32), ("pose", Pose2), ("linear_velocity", f64), ("angular_velocity", f64), ("goal", f64 * 2)]
    + [(n, f64) for n in ("goal_heading", "goal_distance", "nearest_range", "reward", "episode_return", "sim_time")]
    + [("cylinders", Cylinder * TURTLE_MAX_CYLINDERS)]
    + [(n, f32) for n in ("range_min", "range_max", "angle_min", "angle_increment")]
    + [("ranges", f32 * LIDAR_MAX_BEAMS)],
)
DqnLearnerStatus = _sample(
    "reflex::DqnLearnerStatus",
    [("header", SampleHeader), ("episodes", u32), ("replay_len", u32), ("updates", u64)]
    + [(n, f64) for n in ("epsilon", "loss", "mean_max_q", "last_return")]
    + [("steps", u32), ("goals", u32)],
)
SteeringCommand = _sample(
    "reflex::SteeringCommand",
    [("header", SampleHeader), ("steering", f64), ("throttle", f64)],
)
ActuatorCommand = _sample(
    "reflex::ActuatorCommand",
    [("header", SampleHeader), ("steering", f64), ("throttle", f64), ("interventions", u32), ("reserved", u32)],
)
AppliedActuation = _sample(
    "reflex::AppliedActuation", [("header", SampleHeader), ("steering", f64), ("speed", f64)]
)
TrialResult = _sample(
    "reflex::TrialResult",
    [("header", SampleHeader), ("trial", u32), ("outcome", u32), ("ticks", u32), ("successes", u32)],
)
NodeStatus = _sample(
    "reflex::NodeStatus",
    [("header", SampleHeader), ("node_index", u32), ("state", u32), ("ticks_processed", u64)],
)
GraphControl = _sample(
    "reflex::GraphControl",
    [("header", SampleHeader), ("command", u32), ("target_node", u32), ("target_incarnation", u32), ("reserved", u32)],
)
SafetyEvent = _sample(
    "reflex::SafetyEvent",
    [("header", SampleHeader), ("rule", u32), ("had_command", u32)]
    + [(n, f64) for n in ("before_steering", "before_throttle", "after_steering", "after_throttle")],
)
EStop = _sample(
    "reflex::EStop", [("header", SampleHeader), ("engage", u32), ("reserved", u32), ("reason", u8 * 32)]
)
LearnerPartition = _sample(
    "reflex::LearnerPartition",
    [
        ("header", SampleHeader),
        ("trial", u32),
        ("dims", u32),
        ("units", u32 * PARTITION_MAX_DIMS),
        ("learned", u32),
        ("min", f64 * PARTITION_MAX_DIMS),
        ("max", f64 * PARTITION_MAX_DIMS),
        ("weights", (f64 * PARTITION_MAX_UNITS) * PARTITION_MAX_DIMS),
    ],
)

#: Every sample type, in the order of ``runtime/src/samples.rs``.
SAMPLE_TYPES = [
    SampleHeader,
    Pose2,
    Cylinder,
    TrailerState,
    NavState,
    TdLearnerStatus,
    TurtleState,
    DqnLearnerStatus,
    SteeringCommand,
    ActuatorCommand,
    AppliedActuation,
    TrialResult,
    NodeStatus,
    GraphControl,
    SafetyEvent,
    EStop,
    LearnerPartition,
]

#: Every topic (relative to the domain) and its sample type (``runtime/src/topics.rs``).
TOPICS = {
    "graph/control": GraphControl,
    "graph/status": NodeStatus,
    "world/trials": TrialResult,
    "trailer/state": TrailerState,
    "nav/state": NavState,
    "learner/td": TdLearnerStatus,
    "turtlebot/state": TurtleState,
    "learner/dqn": DqnLearnerStatus,
    "learner/command": SteeringCommand,
    "actuator/command": ActuatorCommand,
    "actuator/applied": AppliedActuation,
    "learner/partition": LearnerPartition,
    "safety/events": SafetyEvent,
    "safety/estop": EStop,
}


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
        for t in SAMPLE_TYPES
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
