//! The `zenoh-bridge` node: one Zenoh session, its exports and imports, supervised by
//! the launcher like any node.
//!
//! When it starts depends on where the graph's clock is:
//! - **with the clock** (the robot's graph): it declares its imports at once (nothing
//!   arrives before the first tick), and in lockstep it reports ready only once the other
//!   host takes every export, so that tick 0 is not sent into the void;
//! - **standing in for the clock** (a graph without one, whose ticks come from the other
//!   host): it reports ready at once and declares its imports once its own graph has
//!   started, so that every local reader is subscribed before the first sample comes. It
//!   counts the imported ticks as the graph's, and ends its run when the other graph
//!   says it has ended.
//!
//! Either way it stops on the launcher's word and says so on the link
//! ([`crate::wire::ended_key`]): a run's end, which a lost link is not.

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use zenoh::Wait;

use reflex_runtime::clock::ClockMode;
use std::sync::atomic::Ordering;

use reflex_runtime::node::{NodeContext, NodeError, NodeStats, ReceivedStats, ipc_err, waitset};
use reflex_runtime::role::{RoleError, RoleKind, RoleResult, RoleSpec, parse_and_validate};
use reflex_runtime::samples::GraphControl;
use reflex_runtime::topic::TopicSubscriber;
use reflex_runtime::topics;
use reflex_runtime::wait::wait_set_once;

use crate::BridgeError;
use crate::config::{ZenohBridgeConfig, topics_from_params};
use crate::export::Export;
use crate::import::Imports;
use crate::ros2::endpoints::RosEndpoints;
use crate::wire::ended_key;

/// The role's name in graph files.
pub const ROLE: &str = "zenoh-bridge";

/// How often the loop looks at the link when no local sample wakes it.
const IDLE: Duration = Duration::from_millis(50);

/// The role's entry: its topics come from its params, and it can stand in for the clock.
pub fn role_spec() -> RoleSpec {
    RoleSpec {
        name: ROLE,
        summary: "joins this graph to another host's over Zenoh (sample bytes as they are), and to a ROS 2 robot's own topics (rmw_zenoh)",
        world: None,
        kind: RoleKind::Loop,
        swappable: false,
        ports: Vec::new,
        validate_params: |t| parse_and_validate::<ZenohBridgeConfig>(t).map(|_| ()),
        params_schema: || schemars::schema_for!(ZenohBridgeConfig),
        run,
        topics_from_params: Some(topics_from_params),
        remote_clock: true,
    }
}

/// One bridge process.
struct Bridge {
    config: ZenohBridgeConfig,
    session: zenoh::Session,
    peer_domain: String,
    exports: Vec<Export>,
    imports: Imports,
    ros: Option<RosEndpoints>,
    stands_in: bool,
}

fn run(mut ctx: NodeContext) -> RoleResult {
    let config: ZenohBridgeConfig =
        parse_and_validate(&ctx.spec.params()).map_err(|reason| NodeError::Params {
            node: ctx.name().to_string(),
            reason,
        })?;
    let control = ctx.subscriber(&topics::GRAPH_CONTROL)?;
    let mut bridge = Bridge::open(&ctx, config)?;
    if !bridge.stands_in {
        bridge
            .imports
            .declare(&bridge.session, &bridge.peer_domain)?;
        if ctx.mode() == ClockMode::Lockstep && !bridge.wait_for_peer(&ctx, &control)? {
            return bridge.finish(&mut ctx, &control);
        }
        if !bridge.wait_for_robot(&ctx, &control)? {
            return bridge.finish(&mut ctx, &control);
        }
    }
    ctx.report_ready()?;
    if ctx.wait_for_start(&control)? {
        if bridge.stands_in {
            bridge
                .imports
                .declare(&bridge.session, &bridge.peer_domain)?;
        }
        bridge.serve(&mut ctx, &control)?;
    }
    bridge.finish(&mut ctx, &control)
}

impl Bridge {
    fn open(ctx: &NodeContext, config: ZenohBridgeConfig) -> Result<Self, RoleError> {
        let session = crate::link::open(&config).map_err(BridgeError::from)?;
        let peer_domain = config
            .peer_domain
            .clone()
            .unwrap_or_else(|| ctx.domain.clone());
        let exports = config
            .export
            .iter()
            .map(|t| Export::open(ctx, &session, t))
            .collect::<Result<Vec<_>, _>>()?;
        let ros = (config.ros2.as_ref())
            .map(|c| RosEndpoints::open(ctx, &session, c))
            .transpose()?;
        let ros_reads = ros.as_ref().map_or(&[][..], |r| &r.subscriptions[..]);
        let imports = Imports::start(ctx, &peer_domain, &config.import, ros_reads)?;
        reflex_runtime::log_line!(
            "{}: zenoh session open ({} mode, listen {:?}, connect {:?}); exports {:?}, imports from domain {peer_domain:?}{}",
            ctx.name(),
            config.mode.as_str(),
            config.listen,
            config.connect,
            exports.iter().map(Export::key).collect::<Vec<_>>(),
            ros.as_ref().map_or(String::new(), |r| format!(
                "; ROS 2 publishes {:?}, reads {:?}",
                r.publishers.iter().map(|p| p.key()).collect::<Vec<_>>(),
                r.subscriptions
                    .iter()
                    .map(|s| s.key.as_str())
                    .collect::<Vec<_>>()
            )),
        );
        Ok(Self {
            stands_in: ctx.graph.clock_node == ctx.index as usize,
            config,
            session,
            peer_domain,
            exports,
            imports,
            ros,
        })
    }

    /// Waits until the other host takes every export (lockstep); `false` on a stop
    /// request.
    fn wait_for_peer(
        &self,
        ctx: &NodeContext,
        control: &TopicSubscriber<GraphControl>,
    ) -> Result<bool, RoleError> {
        self.wait_until(ctx, control, |b| {
            let waiting = b.exports.iter().find(|e| !e.matched())?;
            Some(BridgeError::NoPeer {
                key: waiting.key().to_string(),
                seconds: b.config.peer_timeout_s,
                listen: b.config.listen.clone(),
                connect: b.config.connect.clone(),
            })
        })
    }

    /// Waits until every ROS 2 topic read into the graph has sent a sample, so that the
    /// graph's first tick sees the robot; `false` on a stop request.
    fn wait_for_robot(
        &self,
        ctx: &NodeContext,
        control: &TopicSubscriber<GraphControl>,
    ) -> Result<bool, RoleError> {
        let first_ros = self.config.import.len();
        self.wait_until(ctx, control, |b| {
            let subscriptions = b.ros.as_ref().map_or(&[][..], |r| &r.subscriptions[..]);
            let imported = &b.imports.counters.imported[first_ros..];
            let (waiting, _) = (subscriptions.iter().zip(imported))
                .find(|(_, n)| n.load(Ordering::Relaxed) == 0)?;
            Some(BridgeError::NoRobot {
                key: waiting.key.clone(),
                seconds: b.config.peer_timeout_s,
                connect: b.config.connect.clone(),
            })
        })
    }

    /// Waits up to `peer_timeout_s` until `missing` finds nothing missing, and fails with
    /// what it found missing at the deadline; `false` on a stop request.
    fn wait_until(
        &self,
        ctx: &NodeContext,
        control: &TopicSubscriber<GraphControl>,
        missing: impl Fn(&Self) -> Option<BridgeError>,
    ) -> Result<bool, RoleError> {
        let deadline = Instant::now() + Duration::from_secs_f64(self.config.peer_timeout_s);
        let ws = waitset()?;
        let _guard = ws
            .attach_notification(control.listener())
            .map_err(ipc_err)?;
        loop {
            let Some(error) = missing(self) else {
                return Ok(true);
            };
            if Instant::now() >= deadline {
                return Err(error.into());
            }
            let r = wait_set_once(&ws, Some(Duration::from_millis(20)), |_| {
                CallbackProgression::Continue
            })
            .map_err(ipc_err)?;
            if ctx.stop_requested(&r) {
                return Ok(false);
            }
        }
    }

    /// Forwards until the launcher stops the node; a stand-in reports done when the
    /// other graph has ended.
    fn serve(
        &mut self,
        ctx: &mut NodeContext,
        control: &TopicSubscriber<GraphControl>,
    ) -> Result<(), RoleError> {
        let ws = waitset()?;
        let mut guards = Vec::new();
        let ros_subscribers = self
            .ros
            .iter()
            .flat_map(|r| &r.publishers)
            .map(|p| p.subscriber());
        for sub in self
            .exports
            .iter()
            .map(Export::subscriber)
            .chain(ros_subscribers)
        {
            if let Some(l) = sub.listener() {
                guards.push(ws.attach_notification(l).map_err(ipc_err)?);
            }
        }
        guards.push(
            ws.attach_notification(control.listener())
                .map_err(ipc_err)?,
        );
        let mut clock = StandIn::default();
        loop {
            let r = wait_set_once(&ws, Some(IDLE), |_| CallbackProgression::Continue)
                .map_err(ipc_err)?;
            if ctx.stop_requested(&r) {
                return Ok(());
            }
            control.drain(|_| {})?;
            for e in &self.exports {
                e.forward()?;
            }
            if let Some(ros) = &self.ros {
                ros.forward()?;
                if let Some(t) = ros.newest_tick() {
                    self.imports.counters.ros_tick.store(t, Ordering::Relaxed);
                }
            }
            self.imports.check()?;
            if self.stands_in {
                clock.follow(ctx, &self.imports, &self.peer_domain)?;
            }
            let (exports, imports, ros) = (&self.exports, &self.imports, &self.ros);
            ctx.snapshot_stats(|s| record_stats(exports, imports, ros.as_ref(), s));
        }
    }

    /// Sends what is left, says the graph ended, and writes the stats.
    fn finish(
        mut self,
        ctx: &mut NodeContext,
        control: &TopicSubscriber<GraphControl>,
    ) -> RoleResult {
        for e in &self.exports {
            e.forward()?;
        }
        if let Some(ros) = &self.ros {
            ros.forward()?;
            // The robot's base keeps executing its last command: it gets a stop.
            ros.stop_robot();
        }
        let _ = self
            .session
            .put(ended_key(&ctx.domain), Vec::<u8>::new())
            .wait();
        let stopped = self.imports.stop();
        let _ = control.drain(|_| {});
        ctx.stats.record_subscriber(control);
        record_stats(
            &self.exports,
            &self.imports,
            self.ros.as_ref(),
            &mut ctx.stats,
        );
        let _ = self.session.close().wait();
        ctx.write_stats()?;
        stopped.map_err(RoleError::from)
    }
}

/// A stand-in clock's view of the remote ticks.
#[derive(Debug, Default)]
struct StandIn {
    /// Ticks counted as this graph's so far.
    counted: u64,
    reported_done: bool,
}

impl StandIn {
    /// Counts the ticks imported since the last call, and reports done once the other
    /// graph (in `peer_domain`) has said it ended.
    fn follow(
        &mut self,
        ctx: &mut NodeContext,
        imports: &Imports,
        peer_domain: &str,
    ) -> Result<(), RoleError> {
        let newest = imports.counters.newest_tick.load(Ordering::Relaxed);
        while self.counted < newest {
            ctx.tick(self.counted);
            self.counted += 1;
        }
        if imports.counters.peer_ended.load(Ordering::Relaxed) && !self.reported_done {
            reflex_runtime::log_line!("{}: the graph in domain {peer_domain:?} ended", ctx.name());
            ctx.report_done()?;
            self.reported_done = true;
        }
        Ok(())
    }
}

/// The exports' local subscribers and counters, and the imports' and ROS side's
/// counters, into `stats`.
fn record_stats(
    exports: &[Export],
    imports: &Imports,
    ros: Option<&RosEndpoints>,
    stats: &mut NodeStats,
) {
    let local = |sub: &reflex_runtime::raw_topic::RawSubscriber| {
        let c = sub.counters();
        ReceivedStats {
            received: c.received,
            gaps: c.gaps,
        }
    };
    for e in exports {
        stats
            .received
            .insert(e.topic().to_string(), local(e.subscriber()));
        e.record(&mut stats.counters);
    }
    if let Some(ros) = ros {
        for p in &ros.publishers {
            stats
                .received
                .insert(p.topic().to_string(), local(p.subscriber()));
        }
        ros.record(&mut stats.counters);
    }
    imports.record(&mut stats.counters);
}
