//! Hop latency: one sample from one process to another, measured as half of a ping-pong
//! round trip (the driver's own clock, no cross-process clock needed).
//!
//! Transports, all in the same run:
//! - `iceoryx2`: raw iceoryx2, a `[u8]` slice loaned in shared memory and sent by
//!   reference, with an event wake-up: zero-copy, so the time should not grow with size;
//! - `iceoryx2-spin`: the same without the event, the receiver yield-spinning on its
//!   queue (reflex's `wait = "spin"`);
//! - `uds`: the same bytes written through a Unix-domain stream socket and read back into
//!   a buffer: what a user who serializes over a socket pays (two copies per hop);
//! - `reflex`: the reflex topic API (typed, fixed-size sample, header stamped, event
//!   wake-up) against `iceoryx2-typed`, the same sample sent with raw iceoryx2, for the
//!   runtime's overhead ratio.
//!
//! The driver pins itself and the peer to CPUs: the same core, or two different ones.

use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use serde::Serialize;

use reflex_runtime::samples::{SampleHeader, Stamped};
use reflex_runtime::topic::{Topic, TopicPublisher, TopicSpec, TopicSubscriber};

/// Why a benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// iceoryx2 refused something.
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// A socket or process operation failed.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The error.
        source: std::io::Error,
    },
    /// The peer did not answer within the deadline.
    #[error("the peer did not answer within {0:?}")]
    Timeout(Duration),
    /// A bad argument.
    #[error("{0}")]
    Argument(String),
}

/// A publish-subscribe service of payload `P`.
type PubSub<P> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, P, ()>;
/// An event service.
type Events = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

fn ipc<E: core::fmt::Debug>(what: &'static str) -> impl Fn(E) -> BenchError {
    move |e| BenchError::Ipc(format!("{what}: {e:?}"))
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> BenchError {
    let what = what.into();
    move |source| BenchError::Io { what, source }
}

/// How long either side waits for the other before giving up.
pub const DEADLINE: Duration = Duration::from_secs(10);

/// Which transport a measurement used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Transport {
    /// Raw iceoryx2, `[u8]` slices, event wake-up.
    Iceoryx2,
    /// Raw iceoryx2, `[u8]` slices, no event: the receiver yield-spins on its queue, as a
    /// reflex node with `wait = "spin"` does.
    Iceoryx2Spin,
    /// A Unix-domain stream socket (copies).
    Uds,
    /// Raw iceoryx2 with the typed [`BenchSample`].
    Iceoryx2Typed,
    /// The reflex topic API with [`BenchSample`].
    Reflex,
    /// Zenoh over loopback TCP, the link between hosts ([`crate::net_bench`]).
    Zenoh,
}

impl Transport {
    /// The name used on the command line and in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Iceoryx2 => "iceoryx2",
            Self::Iceoryx2Spin => "iceoryx2-spin",
            Self::Uds => "uds",
            Self::Iceoryx2Typed => "iceoryx2-typed",
            Self::Reflex => "reflex",
            Self::Zenoh => "zenoh",
        }
    }
}

impl core::str::FromStr for Transport {
    type Err = BenchError;
    fn from_str(s: &str) -> Result<Self, BenchError> {
        match s {
            "iceoryx2" => Ok(Self::Iceoryx2),
            "iceoryx2-spin" => Ok(Self::Iceoryx2Spin),
            "uds" => Ok(Self::Uds),
            "iceoryx2-typed" => Ok(Self::Iceoryx2Typed),
            "reflex" => Ok(Self::Reflex),
            "zenoh" => Ok(Self::Zenoh),
            other => Err(BenchError::Argument(format!("unknown transport {other:?}"))),
        }
    }
}

/// The fixed-size sample of the overhead comparison: a header and 1 KiB.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("reflex::BenchSample")]
pub struct BenchSample {
    /// Common header.
    pub header: SampleHeader,
    /// Payload.
    pub payload: [u8; 1024],
}

impl Default for BenchSample {
    fn default() -> Self {
        Self {
            header: SampleHeader::default(),
            payload: [0; 1024],
        }
    }
}

impl Stamped for BenchSample {
    fn header(&self) -> &SampleHeader {
        &self.header
    }
    fn header_mut(&mut self) -> &mut SampleHeader {
        &mut self.header
    }
}

const fn bench_topic(name: &'static str) -> Topic<BenchSample> {
    Topic::new(TopicSpec {
        name,
        max_publishers: 1,
        max_subscribers: 2,
        subscriber_buffer: 4,
        history: 0,
        lossless: false,
        max_nodes: 4,
    })
}

const PING_TOPIC: Topic<BenchSample> = bench_topic("bench/ping");
const PONG_TOPIC: Topic<BenchSample> = bench_topic("bench/pong");

/// One side of a hop, as the driver or the peer runs it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HopArgs {
    /// The transport.
    pub transport: Transport,
    /// Payload bytes (the slice transports; the typed ones use [`BenchSample`]).
    pub size: usize,
    /// Round trips to time (after the warm-up).
    pub iterations: usize,
    /// Names the iceoryx2 services and the socket, so runs never meet.
    pub tag: String,
}

fn slice_services(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<(PubSub<[u8]>, Events), BenchError> {
    let service = ServiceName::new(name).map_err(ipc("service name"))?;
    let pubsub = node
        .service_builder(&service)
        .publish_subscribe::<[u8]>()
        .subscriber_max_buffer_size(4)
        .history_size(0)
        .open_or_create()
        .map_err(ipc("publish-subscribe service"))?;
    let event = node
        .service_builder(&service)
        .event()
        .open_or_create()
        .map_err(ipc("event service"))?;
    Ok((pubsub, event))
}

/// One slice endpoint: send on one service, receive on the other.
struct SliceEnd {
    out: PubSub<[u8]>,
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, [u8], ()>,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, [u8], ()>,
    /// `None`: the receiver spins on its queue, and the sender has nobody to notify.
    listener: Option<iceoryx2::port::listener::Listener<ipc::Service>>,
    size: usize,
}

impl SliceEnd {
    fn open(
        node: &Node<ipc::Service>,
        send: &str,
        recv: &str,
        size: usize,
        listen: bool,
    ) -> Result<Self, BenchError> {
        let (out_ps, out_ev) = slice_services(node, send)?;
        let (in_ps, in_ev) = slice_services(node, recv)?;
        Ok(Self {
            publisher: out_ps
                .publisher_builder()
                .initial_max_slice_len(size)
                .max_loaned_samples(2)
                .create()
                .map_err(ipc("publisher"))?,
            notifier: out_ev
                .notifier_builder()
                .create()
                .map_err(ipc("notifier"))?,
            subscriber: in_ps
                .subscriber_builder()
                .create()
                .map_err(ipc("subscriber"))?,
            listener: if listen {
                Some(in_ev.listener_builder().create().map_err(ipc("listener"))?)
            } else {
                None
            },
            out: out_ps,
            size,
        })
    }

    fn send(&self, seq: u64) -> Result<(), BenchError> {
        let mut sample = self
            .publisher
            .loan_slice_uninit(self.size)
            .map_err(ipc("loan"))?;
        // Only the sequence number is written: the payload stays where it is, which is
        // the point of zero-copy (a producer writes its data in place once).
        for (slot, byte) in sample.payload_mut().iter_mut().zip(seq.to_le_bytes()) {
            slot.write(byte);
        }
        // SAFETY: the receiver reads only the bytes written above; u8 has no invalid
        // values, and the rest of the slice is never read.
        let sample = unsafe { sample.assume_init() };
        sample.send().map_err(ipc("send"))?;
        self.notifier.notify().map_err(ipc("notify"))?;
        Ok(())
    }

    fn receive(&self) -> Result<u64, BenchError> {
        let deadline = Instant::now() + DEADLINE;
        loop {
            if let Some(s) = self.subscriber.receive().map_err(ipc("receive"))? {
                let mut b = [0u8; 8];
                let n = s.payload().len().min(8);
                b[..n].copy_from_slice(&s.payload()[..n]);
                return Ok(u64::from_le_bytes(b));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(BenchError::Timeout(DEADLINE));
            }
            match &self.listener {
                Some(l) => {
                    l.timed_wait(|_| {}, left.min(Duration::from_millis(100)))
                        .map_err(ipc("wait"))?;
                }
                None => {
                    let _ = nix::sched::sched_yield();
                }
            }
        }
    }
}

/// Typed endpoint, raw iceoryx2 or the reflex API. One per benchmark process, so the
/// variants' size difference costs nothing.
#[allow(clippy::large_enum_variant)]
enum TypedEnd {
    Raw {
        out: PubSub<BenchSample>,
        publisher: iceoryx2::port::publisher::Publisher<ipc::Service, BenchSample, ()>,
        notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
        subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, BenchSample, ()>,
        listener: iceoryx2::port::listener::Listener<ipc::Service>,
    },
    Reflex {
        publisher: Box<TopicPublisher<BenchSample>>,
        subscriber: Box<TopicSubscriber<BenchSample>>,
    },
}

fn typed_services(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<(PubSub<BenchSample>, Events), BenchError> {
    let service = ServiceName::new(name).map_err(ipc("service name"))?;
    let pubsub = node
        .service_builder(&service)
        .publish_subscribe::<BenchSample>()
        .subscriber_max_buffer_size(4)
        .history_size(0)
        .open_or_create()
        .map_err(ipc("publish-subscribe service"))?;
    let event = node
        .service_builder(&service)
        .event()
        .open_or_create()
        .map_err(ipc("event service"))?;
    Ok((pubsub, event))
}

impl TypedEnd {
    fn open(
        node: &Node<ipc::Service>,
        reflex: bool,
        tag: &str,
        driver: bool,
    ) -> Result<Self, BenchError> {
        let (send, recv) = if driver {
            (PING_TOPIC, PONG_TOPIC)
        } else {
            (PONG_TOPIC, PING_TOPIC)
        };
        if reflex {
            return Ok(Self::Reflex {
                publisher: Box::new(
                    TopicPublisher::open(node, tag, &send, 0).map_err(ipc("reflex publisher"))?,
                ),
                subscriber: Box::new(
                    TopicSubscriber::open(node, tag, &recv).map_err(ipc("reflex subscriber"))?,
                ),
            });
        }
        let name = |t: &Topic<BenchSample>| format!("reflex-bench/{tag}/raw/{}", t.name());
        let (out_ps, out_ev) = typed_services(node, &name(&send))?;
        let (in_ps, in_ev) = typed_services(node, &name(&recv))?;
        Ok(Self::Raw {
            publisher: out_ps
                .publisher_builder()
                .max_loaned_samples(2)
                .create()
                .map_err(ipc("publisher"))?,
            out: out_ps,
            notifier: out_ev
                .notifier_builder()
                .create()
                .map_err(ipc("notifier"))?,
            subscriber: in_ps
                .subscriber_builder()
                .create()
                .map_err(ipc("subscriber"))?,
            listener: in_ev.listener_builder().create().map_err(ipc("listener"))?,
        })
    }

    fn send(&mut self, seq: u64) -> Result<(), BenchError> {
        match self {
            Self::Raw {
                publisher,
                notifier,
                ..
            } => {
                let sample = publisher.loan_uninit().map_err(ipc("loan"))?;
                let mut value = BenchSample::default();
                value.header.sequence = seq;
                sample.write_payload(value).send().map_err(ipc("send"))?;
                notifier.notify().map_err(ipc("notify"))?;
            }
            Self::Reflex { publisher, .. } => {
                publisher
                    .publish(seq, BenchSample::default())
                    .map_err(ipc("publish"))?;
            }
        }
        Ok(())
    }

    fn receive(&self) -> Result<u64, BenchError> {
        let deadline = Instant::now() + DEADLINE;
        loop {
            let got = match self {
                Self::Raw { subscriber, .. } => subscriber
                    .receive()
                    .map_err(ipc("receive"))?
                    .map(|s| s.payload().header.sequence),
                Self::Reflex { subscriber, .. } => {
                    let mut last = None;
                    subscriber
                        .drain(|s| last = Some(s.header.tick))
                        .map_err(ipc("drain"))?;
                    last
                }
            };
            if let Some(seq) = got {
                return Ok(seq);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(BenchError::Timeout(DEADLINE));
            }
            let wait = left.min(Duration::from_millis(100));
            match self {
                Self::Raw { listener, .. } => {
                    listener.timed_wait(|_| {}, wait).map_err(ipc("wait"))?;
                }
                Self::Reflex { subscriber, .. } => {
                    subscriber
                        .listener()
                        .timed_wait(|_| {}, wait)
                        .map_err(ipc("wait"))?;
                }
            }
        }
    }
}

fn socket_path(tag: &str) -> PathBuf {
    std::env::temp_dir().join(format!("reflex-bench-{tag}.sock"))
}

/// Warm-up round trips before timing starts (page faults, connection set-up).
const WARMUP: usize = 20;

/// The peer's side: echo every sample back until `iterations + WARMUP` are done.
pub fn run_peer(args: &HopArgs) -> Result<(), BenchError> {
    let total = (args.iterations + WARMUP) as u64;
    match args.transport {
        Transport::Uds => {
            let mut stream = UnixStream::connect(socket_path(&args.tag))
                .map_err(io("connect to the driver's socket"))?;
            stream
                .set_read_timeout(Some(DEADLINE))
                .map_err(io("socket timeout"))?;
            let mut buf = vec![0u8; args.size];
            for _ in 0..total {
                stream.read_exact(&mut buf).map_err(io("read"))?;
                stream.write_all(&buf).map_err(io("write"))?;
            }
        }
        Transport::Iceoryx2 | Transport::Iceoryx2Spin => {
            let node = reflex_runtime::node::create_ipc_node("bench-peer").map_err(ipc("node"))?;
            let base = format!("reflex-bench/{}", args.tag);
            let end = SliceEnd::open(
                &node,
                &format!("{base}/pong"),
                &format!("{base}/ping"),
                args.size,
                args.transport == Transport::Iceoryx2,
            )?;
            for _ in 0..total {
                let seq = end.receive()?;
                end.send(seq)?;
            }
        }
        Transport::Zenoh => crate::net_bench::run_zenoh_peer(args)?,
        Transport::Iceoryx2Typed | Transport::Reflex => {
            let node = reflex_runtime::node::create_ipc_node("bench-peer").map_err(ipc("node"))?;
            let mut end =
                TypedEnd::open(&node, args.transport == Transport::Reflex, &args.tag, false)?;
            for _ in 0..total {
                let seq = end.receive()?;
                end.send(seq)?;
            }
        }
    }
    Ok(())
}

/// Latency percentiles of one measurement, in microseconds (one-way = round trip / 2).
#[derive(Debug, Clone, Serialize)]
pub struct HopResult {
    /// Transport.
    pub transport: Transport,
    /// Payload bytes.
    pub size: usize,
    /// `same-core` or `cross-core`.
    pub placement: String,
    /// Round trips timed.
    pub iterations: usize,
    /// Median one-way latency, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// Maximum, µs.
    pub max_us: f64,
}

/// `q`-quantile of sorted values (nearest rank).
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i]
}

/// The driver's side: starts `peer` (a command that runs [`run_peer`] with the same
/// arguments), times the round trips and returns the one-way latencies.
pub fn run_driver(
    args: &HopArgs,
    placement: &str,
    mut peer: std::process::Command,
) -> Result<HopResult, BenchError> {
    let total = args.iterations + WARMUP;
    let mut rtts = Vec::with_capacity(args.iterations);
    let mut child;
    match args.transport {
        Transport::Zenoh => {
            return Err(BenchError::Argument(
                "the Zenoh hop runs in `reflex bench net`".into(),
            ));
        }
        Transport::Uds => {
            let path = socket_path(&args.tag);
            let _ = std::fs::remove_file(&path);
            let listener =
                UnixListener::bind(&path).map_err(io(format!("bind {}", path.display())))?;
            child = peer.spawn().map_err(io("start the peer"))?;
            let (mut stream, _) = listener.accept().map_err(io("accept the peer"))?;
            stream
                .set_read_timeout(Some(DEADLINE))
                .map_err(io("socket timeout"))?;
            let out = vec![7u8; args.size];
            let mut back = vec![0u8; args.size];
            for i in 0..total {
                let t = Instant::now();
                stream.write_all(&out).map_err(io("write"))?;
                stream.read_exact(&mut back).map_err(io("read"))?;
                if i >= WARMUP {
                    rtts.push(t.elapsed().as_secs_f64());
                }
            }
            let _ = std::fs::remove_file(&path);
        }
        Transport::Iceoryx2 | Transport::Iceoryx2Spin => {
            let node =
                reflex_runtime::node::create_ipc_node("bench-driver").map_err(ipc("node"))?;
            let base = format!("reflex-bench/{}", args.tag);
            let end = SliceEnd::open(
                &node,
                &format!("{base}/ping"),
                &format!("{base}/pong"),
                args.size,
                args.transport == Transport::Iceoryx2,
            )?;
            child = peer.spawn().map_err(io("start the peer"))?;
            wait_until(|| end.peer_connected())?;
            for i in 0..total {
                let t = Instant::now();
                end.send(i as u64)?;
                end.receive()?;
                if i >= WARMUP {
                    rtts.push(t.elapsed().as_secs_f64());
                }
            }
        }
        Transport::Iceoryx2Typed | Transport::Reflex => {
            let node =
                reflex_runtime::node::create_ipc_node("bench-driver").map_err(ipc("node"))?;
            let mut end =
                TypedEnd::open(&node, args.transport == Transport::Reflex, &args.tag, true)?;
            child = peer.spawn().map_err(io("start the peer"))?;
            wait_until(|| end.peer_connected())?;
            for i in 0..total {
                let t = Instant::now();
                end.send(i as u64)?;
                end.receive()?;
                if i >= WARMUP {
                    rtts.push(t.elapsed().as_secs_f64());
                }
            }
        }
    }
    let status = child.wait().map_err(io("wait for the peer"))?;
    if !status.success() {
        return Err(BenchError::Argument(format!(
            "the peer ended with {status}"
        )));
    }
    let mut one_way: Vec<f64> = rtts.iter().map(|r| r * 0.5e6).collect();
    one_way.sort_by(f64::total_cmp);
    Ok(HopResult {
        transport: args.transport,
        size: args.size,
        placement: placement.to_string(),
        iterations: args.iterations,
        p50_us: quantile(&one_way, 0.5),
        p99_us: quantile(&one_way, 0.99),
        max_us: one_way.last().copied().unwrap_or(f64::NAN),
    })
}

/// Waits, with the deadline, until the peer's subscriber is connected: a sample sent
/// before that would be lost. Polls: the benchmark has nothing else to do meanwhile.
fn wait_until(connected: impl Fn() -> bool) -> Result<(), BenchError> {
    let deadline = Instant::now() + DEADLINE;
    while !connected() {
        if Instant::now() > deadline {
            return Err(BenchError::Timeout(DEADLINE));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(())
}

impl SliceEnd {
    fn peer_connected(&self) -> bool {
        use iceoryx2::service::port_factory::PortFactory as _;
        self.out.dynamic_config().number_of_subscribers() > 0
    }
}

impl TypedEnd {
    fn peer_connected(&self) -> bool {
        use iceoryx2::service::port_factory::PortFactory as _;
        match self {
            Self::Raw { out, .. } => out.dynamic_config().number_of_subscribers() > 0,
            Self::Reflex { publisher, .. } => publisher.subscribers() > 0,
        }
    }
}
