//! The ROS 2 side of a bridge, as rmw_zenoh (ROS 2 Jazzy) would make it: one node with a
//! liveliness token per endpoint, so that `ros2 node list` and `ros2 topic list` see it;
//! publishers that send reflex topics as CDR with rmw_zenoh's attachment; and the keys
//! of the ROS topics it reads, which the import thread decodes ([`crate::import`]).
//!
//! A twist publisher (a robot's `/cmd_vel`) sends a zero twist when its reflex topic has
//! been quiet for `stop_after_ms`, and when the bridge stops: the robot's own base keeps
//! executing the last command it got, so that is this side's job.

use std::cell::Cell;
use std::time::{Duration, Instant};

use zenoh::Wait;
use zenoh::liveliness::LivelinessToken;

use reflex_runtime::graph::GraphTopic;
use reflex_runtime::message::Described;
use reflex_runtime::message::ros_std::RosTwist;
use reflex_runtime::node::NodeContext;
use reflex_runtime::raw_topic::{RawSubscriber, read_header};
use reflex_runtime::standard_samples::{LaserScan, Odometry};

use super::codec::{RosMessage, TwistFields, odometry_to_cdr, scan_to_cdr, twist_to_cdr};
use super::{EntityKind, Qos, RmwAttachment, RosNode, data_key};
use crate::BridgeError;
use crate::config::{Ros2Config, RosPublish};
use crate::export::{graph_topic, local_subscriber};

/// How a reflex sample becomes the ROS message.
enum Encode {
    Twist { fields: TwistFields, stamped: bool },
    Scan,
    Odometry,
}

/// One reflex topic published as a ROS 2 topic.
pub struct RosPublisher {
    topic: GraphTopic,
    key: String,
    message: RosMessage,
    encode: Encode,
    frame_id: String,
    gid: [u8; 16],
    subscriber: RawSubscriber,
    publisher: zenoh::pubsub::Publisher<'static>,
    stop_after: Option<Duration>,
    /// rmw_zenoh numbers a publisher's samples from 1.
    sequence: Cell<i64>,
    last_sample: Cell<Option<Instant>>,
    stopped: Cell<bool>,
    stops: Cell<u64>,
    failed: Cell<u64>,
    newest_tick: Cell<Option<u64>>,
}

/// A ROS subscription: the key it reads, its type, and the reflex topic it feeds.
#[derive(Debug, Clone)]
pub struct RosSubscription {
    /// The data key.
    pub key: String,
    /// The ROS type.
    pub message: RosMessage,
    /// The reflex topic.
    pub topic: String,
}

/// The ROS 2 node of a bridge.
pub struct RosEndpoints {
    _tokens: Vec<LivelinessToken>,
    /// Its publishers.
    pub publishers: Vec<RosPublisher>,
    /// What it reads, for the import thread.
    pub subscriptions: Vec<RosSubscription>,
}

impl core::fmt::Debug for RosEndpoints {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let keys: Vec<&str> = self.publishers.iter().map(|p| p.key.as_str()).collect();
        f.debug_struct("RosEndpoints")
            .field("publishers", &keys)
            .finish()
    }
}

/// The QoS TurtleBot3's own endpoints use for this type (research note §7): sensor data
/// for scans, `KeepLast(10)` for the rest.
fn qos_of(m: RosMessage) -> Qos {
    match m {
        RosMessage::LaserScan => Qos::SENSOR_DATA,
        _ => Qos::KEEP_LAST_10,
    }
}

/// rmw_zenoh's GID of an entity: XXH3-128 of its liveliness token, low 64 bits first.
pub fn gid_of(token: &str) -> [u8; 16] {
    let h = xxhash_rust::xxh3::xxh3_128(token.as_bytes());
    let mut gid = [0u8; 16];
    gid[..8].copy_from_slice(&(h as u64).to_le_bytes());
    gid[8..].copy_from_slice(&((h >> 64) as u64).to_le_bytes());
    gid
}

fn zenoh_err(key: &str, what: &str, e: impl std::fmt::Display) -> BridgeError {
    BridgeError::Zenoh(format!("{key}: {what}: {e}"))
}

impl RosEndpoints {
    /// Declares the node, its publishers (each checked against its reflex topic's type)
    /// and its subscriptions' tokens.
    pub fn open(
        ctx: &NodeContext,
        session: &zenoh::Session,
        config: &Ros2Config,
    ) -> Result<Self, BridgeError> {
        let node = RosNode {
            domain: config.domain_id,
            zid: session.zid().to_string(),
            id: 0,
            enclave: "/".into(),
            namespace: config.namespace.clone(),
            name: config.node_name.clone(),
        };
        let declare = |token: String| {
            session
                .liveliness()
                .declare_token(token.clone())
                .wait()
                .map_err(|e| zenoh_err(&token, "liveliness token", e))
        };
        let mut tokens = vec![declare(node.node_token())?];
        let mut publishers = Vec::new();
        let mut id = 1;
        for (i, p) in config.publish.iter().enumerate() {
            let message = RosMessage::parse(&p.ros_type).map_err(BridgeError::Zenoh)?;
            let token = node.endpoint_token(
                id,
                EntityKind::Publisher,
                &p.ros_topic,
                message.ros_type(),
                &qos_of(message),
            );
            id += 1;
            publishers.push(RosPublisher::open(
                ctx,
                session,
                config,
                i,
                p,
                gid_of(&token),
            )?);
            tokens.push(declare(token)?);
        }
        let mut subscriptions = Vec::new();
        for (i, s) in config.subscribe.iter().enumerate() {
            let message = RosMessage::parse(&s.ros_type).map_err(BridgeError::Zenoh)?;
            let topic = graph_topic(ctx, &s.topic)?;
            let want = message
                .copy_type()
                .expect("validated: a subscribed type has a copy");
            if topic.message.type_name != want.type_name {
                return Err(BridgeError::Zenoh(format!(
                    "ros2.subscribe[{i}]: {} {} is read as {}, but topic {:?} is {}",
                    s.ros_topic, s.ros_type, want.type_name, s.topic, topic.message.type_name
                )));
            }
            tokens.push(declare(node.endpoint_token(
                id,
                EntityKind::Subscription,
                &s.ros_topic,
                message.ros_type(),
                &qos_of(message),
            ))?);
            id += 1;
            subscriptions.push(RosSubscription {
                key: data_key(config.domain_id, &s.ros_topic, message.ros_type()),
                message,
                topic: s.topic.clone(),
            });
        }
        Ok(Self {
            _tokens: tokens,
            publishers,
            subscriptions,
        })
    }

    /// Sends what arrived locally, and zero twists where a command went stale.
    pub fn forward(&self) -> Result<(), BridgeError> {
        for p in &self.publishers {
            p.forward()?;
        }
        Ok(())
    }

    /// The newest tick any publisher has sent.
    pub fn newest_tick(&self) -> Option<u64> {
        self.publishers
            .iter()
            .filter_map(|p| p.newest_tick.get())
            .max()
    }

    /// Stops the robot: a zero twist on every twist publisher.
    pub fn stop_robot(&self) {
        for p in &self.publishers {
            if matches!(p.encode, Encode::Twist { .. }) {
                p.send_zero();
            }
        }
    }

    /// Adds the publishers' counters to `counters`.
    pub fn record(&self, counters: &mut std::collections::BTreeMap<String, u64>) {
        for p in &self.publishers {
            let n = |c: &Cell<i64>| u64::try_from(c.get() - 1).unwrap_or(0);
            counters.insert(format!("ros_sent.{}", p.topic.name), n(&p.sequence));
            for (what, v) in [("ros_stops", p.stops.get()), ("ros_failed", p.failed.get())] {
                if v > 0 {
                    counters.insert(format!("{what}.{}", p.topic.name), v);
                }
            }
        }
    }
}

impl RosPublisher {
    fn open(
        ctx: &NodeContext,
        session: &zenoh::Session,
        config: &Ros2Config,
        index: usize,
        p: &RosPublish,
        gid: [u8; 16],
    ) -> Result<Self, BridgeError> {
        let at = format!("ros2.publish[{index}]");
        let message = RosMessage::parse(&p.ros_type).map_err(BridgeError::Zenoh)?;
        let topic = graph_topic(ctx, &p.topic)?;
        let encode = match message.copy_type() {
            None => Encode::Twist {
                fields: TwistFields::new(&topic.message, &p.fields)
                    .map_err(|e| BridgeError::Zenoh(format!("{at}.{e}")))?,
                stamped: message == RosMessage::TwistStamped,
            },
            Some(want) if want.type_name == topic.message.type_name => {
                if message == RosMessage::LaserScan {
                    Encode::Scan
                } else {
                    Encode::Odometry
                }
            }
            Some(want) => {
                return Err(BridgeError::Zenoh(format!(
                    "{at}: {} is sent from {}, but topic {:?} is {}",
                    p.ros_type, want.type_name, p.topic, topic.message.type_name
                )));
            }
        };
        let subscriber = local_subscriber(ctx, &topic)?;
        let key = data_key(config.domain_id, &p.ros_topic, message.ros_type());
        let publisher = session
            .declare_publisher(key.clone())
            .express(true)
            .wait()
            .map_err(|e| zenoh_err(&key, "publisher", e))?;
        let period_ms = 1000.0 / ctx.graph.rate_hz();
        let stop_after = matches!(encode, Encode::Twist { .. })
            .then(|| Duration::from_secs_f64(p.stop_after_ms.unwrap_or(2.5 * period_ms) / 1000.0));
        Ok(Self {
            topic,
            key,
            message,
            encode,
            frame_id: p.frame_id.clone(),
            gid,
            subscriber,
            publisher,
            stop_after,
            sequence: Cell::new(1),
            last_sample: Cell::new(None),
            stopped: Cell::new(false),
            stops: Cell::new(0),
            failed: Cell::new(0),
            newest_tick: Cell::new(None),
        })
    }

    /// The local subscriber, to wait on.
    pub fn subscriber(&self) -> &RawSubscriber {
        &self.subscriber
    }

    /// The data key it publishes on.
    pub fn key(&self) -> &str {
        &self.key
    }

    /// The reflex topic it sends.
    pub fn topic(&self) -> &str {
        &self.topic.name
    }

    fn encode(&self, bytes: &[u8], stamp_ns: u64) -> Result<Vec<u8>, String> {
        let stamped = |s: bool| s.then_some((stamp_ns, self.frame_id.as_str()));
        let read_err = || {
            format!(
                "{} bytes are not a {}",
                bytes.len(),
                self.topic.message.type_name
            )
        };
        let cdr = match &self.encode {
            Encode::Twist { fields, stamped: s } => twist_to_cdr(fields.read(bytes), stamped(*s)),
            Encode::Scan => {
                let s: LaserScan = LaserScan::message_type().read(bytes).ok_or_else(read_err)?;
                scan_to_cdr(&s, &self.frame_id)
            }
            Encode::Odometry => {
                let o: Odometry = Odometry::message_type().read(bytes).ok_or_else(read_err)?;
                odometry_to_cdr(&o, &self.frame_id, "base_footprint")
            }
        };
        cdr.map_err(|e| e.to_string())
    }

    fn put(&self, cdr: Vec<u8>, stamp_ns: u64) {
        let seq = self.sequence.get();
        let attachment = RmwAttachment {
            sequence: seq,
            timestamp_ns: stamp_ns as i64,
            gid: self.gid,
        };
        match self
            .publisher
            .put(cdr)
            .attachment(attachment.encode().to_vec())
            .wait()
        {
            Ok(()) => self.sequence.set(seq + 1),
            Err(e) => self.fail(&e.to_string()),
        }
    }

    fn fail(&self, e: &str) {
        self.failed.set(self.failed.get() + 1);
        if self.failed.get() == 1 {
            reflex_runtime::log_line!("zenoh-bridge: {} ({}): {e}", self.key, self.message.name());
        }
    }

    fn forward(&self) -> Result<(), BridgeError> {
        self.subscriber.drain(|bytes| {
            let now = system_ns();
            if let Some(h) = read_header(bytes) {
                self.newest_tick.set(Some(
                    self.newest_tick.get().map_or(h.tick, |t| t.max(h.tick)),
                ));
            }
            match self.encode(bytes, now) {
                Ok(cdr) => self.put(cdr, now),
                Err(e) => self.fail(&e),
            }
            self.last_sample.set(Some(Instant::now()));
            self.stopped.set(false);
        })?;
        let stale = self
            .stop_after
            .zip(self.last_sample.get())
            .is_some_and(|(after, at)| at.elapsed() >= after);
        if stale && !self.stopped.get() {
            reflex_runtime::log_line!(
                "zenoh-bridge: {}: nothing on {} for {:?}: zero twist sent",
                self.key,
                self.topic.name,
                self.stop_after.unwrap_or_default()
            );
            self.send_zero();
        }
        Ok(())
    }

    fn send_zero(&self) {
        let zero = RosTwist {
            linear: [0.0; 3],
            angular: [0.0; 3],
        };
        let now = system_ns();
        let Encode::Twist { stamped, .. } = &self.encode else {
            return;
        };
        match twist_to_cdr(zero, stamped.then_some((now, self.frame_id.as_str()))) {
            Ok(cdr) => self.put(cdr, now),
            Err(e) => self.fail(&e.to_string()),
        }
        self.stopped.set(true);
        self.stops.set(self.stops.get() + 1);
    }
}

/// The system clock, ns since the epoch: ROS stamps and rmw_zenoh's attachment use it.
pub fn system_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_gid_is_the_xxh3_128_of_the_token_low_half_first() {
        let token = "@ros2_lv/0/1234/0/1/MP/%/%/reflex_link/%cmd_vel/t/h/::,10:,:,:,,";
        let g = gid_of(token);
        let h = xxhash_rust::xxh3::xxh3_128(token.as_bytes());
        assert_eq!(u64::from_le_bytes(g[..8].try_into().unwrap()), h as u64);
        assert_ne!(gid_of("another"), g);
    }
}
