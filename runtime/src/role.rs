//! Node roles: what a kind of node reads, writes and is configured by, and the loop that
//! runs it.
//!
//! A role is a type that implements [`Role`]: typed parameters, typed ports
//! ([`crate::ports`]) and what to do when it wakes. The framework owns the loop
//! ([`crate::serve`]): the wait set, stop signals, readiness and heartbeats, per-port
//! statistics, the stats file, and checkpoints, which are always written off the control
//! loop. [`RoleSpec::of`] turns a role into the entry a [`crate::registry::Registry`]
//! holds, from which the launcher checks graphs and `reflex roles` prints its table.
//!
//! ```ignore
//! struct Echo;
//!
//! impl Role for Echo {
//!     const NAME: &'static str = "echo";
//!     const SUMMARY: &'static str = "logs every trial result";
//!     type Params = NoParams;
//!     type Ports = Input<TrialResult>;
//!
//!     fn ports(p: &mut PortSet) -> Result<Self::Ports, NodeError> {
//!         p.input("trials", topics::WORLD_TRIALS, "finished trials")
//!     }
//!     fn new(_: NoParams, _: &mut Setup) -> Result<Self, RoleError> {
//!         Ok(Echo)
//!     }
//!     fn on_wake(&mut self, trials: &mut Self::Ports, cx: &mut Cx) -> Result<(), RoleError> {
//!         for t in trials.take()? {
//!             eprintln!("trial {}: outcome {}", t.trial, t.outcome);
//!             cx.tick(t.header.tick);
//!         }
//!         Ok(())
//!     }
//! }
//! ```

use std::path::PathBuf;
use std::time::Instant;

use crate::checkpoint::SavedState;
use crate::clock::ClockMode;
use crate::node::{NodeContext, NodeError};
use crate::ports::{PortDecl, PortSet};
use crate::samples::{GraphControl, LifecycleState};

/// Any error a role returns, reported with context by the binary.
pub type RoleError = Box<dyn std::error::Error + Send + Sync>;

/// What a role's `run` function returns.
pub type RoleResult = Result<(), RoleError>;

/// How a role's node takes part in the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RoleKind {
    /// A control-loop node: woken by its inputs, at the loop's priority in realtime.
    Loop,
    /// The graph's clock (a world simulation or a replay): a graph has exactly one.
    Clock,
    /// Outside the loop (the recorder): never the realtime priority, so it cannot delay
    /// a tick.
    Background,
}

/// A role's parameters: the node's `[params]` table, as a typed struct.
///
/// Deserialized with serde (use `#[serde(deny_unknown_fields, default)]`), so that an
/// unknown or mistyped key is an error naming it; its JSON schema (`schemars`, doc
/// comments included) is what the parameter tables are generated from.
pub trait Params: serde::de::DeserializeOwned + schemars::JsonSchema + Sized {
    /// Checks the table's keys before it is deserialized, where serde cannot (a struct
    /// with a flattened part does not deny unknown fields).
    fn check_keys(_params: &toml::Table) -> Result<(), String> {
        Ok(())
    }

    /// Checks values; the error names the field.
    fn validate(&self) -> Result<(), String> {
        Ok(())
    }
}

/// The parameters of a role that takes none.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct NoParams {}

impl Params for NoParams {}

/// A kind of node: its name, parameters and ports, and how it is built. What it does
/// when it runs is [`LoopRole`] (woken by its inputs) or [`ClockRole`] (the graph's
/// clock). See the module docs.
pub trait Role: Sized + 'static {
    /// The name graph files use (`role = "..."`).
    const NAME: &'static str;
    /// One line for `reflex roles`.
    const SUMMARY: &'static str;

    /// The `[params]` table.
    type Params: Params;
    /// The ports, as the role's own struct (or a single port).
    type Ports;

    /// Declares the ports; see [`crate::ports`].
    fn ports(p: &mut PortSet) -> Result<Self::Ports, NodeError>;

    /// Builds the node from its parameters.
    fn new(params: Self::Params, setup: &mut Setup) -> Result<Self, RoleError>;

    /// Checks valid params against what this variant of the role needs (a checkpoint's
    /// dimensions against its world's), before launch like [`Params::validate`]; the
    /// error names the field or file.
    fn check_params(_params: &Self::Params) -> Result<(), String> {
        Ok(())
    }
}

/// A role woken by its inputs: the framework waits, the role reacts.
pub trait LoopRole: Role {
    /// Loop node or background node.
    const KIND: RoleKind = RoleKind::Loop;
    /// Whether the node can be hot-swapped (`reflex swap`): a learner. Its state is then
    /// [`LoopRole::checkpoint`]'s, resumed on restarts and handed over on swaps.
    const SWAPPABLE: bool = false;

    /// Called once the node is ready for tick 0 (for the incoming side of a hot-swap,
    /// once it has kept up in shadow mode): publish what subscribers should see first.
    fn on_ready(&mut self, _ports: &mut Self::Ports, _cx: &mut Cx) -> Result<(), RoleError> {
        Ok(())
    }

    /// Called whenever the node wakes: samples arrived, the [`LoopRole::deadline`]
    /// passed, or the launcher sent a command. Read the inputs, publish, count ticks with
    /// [`Cx::tick`].
    fn on_wake(&mut self, ports: &mut Self::Ports, cx: &mut Cx) -> Result<(), RoleError>;

    /// Called after every [`LoopRole::on_wake`], before the node waits again: for work
    /// that the next input cannot change, such as most of a learner's next gradient step.
    /// While it runs, what this wake published goes round the rest of the
    /// loop, so on a core of its own the work leaves the loop's path; on a shared core it
    /// only runs sooner. copper-rs's `postprocess` is the same place in its loop, there
    /// for work off the critical path (statistics); here the next wake uses the result.
    fn prepare(&mut self) {}

    /// Whether [`LoopRole::prepare`] does anything: only then does the loop call it, and
    /// time it (`prepare_us` in the node's stats).
    const PREPARES: bool = false;

    /// When to wake even if nothing arrives (a timeout, a watchdog, a poll timer).
    fn deadline(&self) -> Option<Instant> {
        None
    }

    /// A copy of the state to checkpoint (learners). Called when the launcher asks for a
    /// hand-over, after [`Cx::request_checkpoint`], and at the end; written off the loop.
    fn checkpoint(&self) -> Option<Box<dyn SavedState>> {
        None
    }

    /// Called once when the node stops, before its statistics are written: add counters
    /// with [`Cx::counter`].
    fn finish(&mut self, _ports: &mut Self::Ports, _cx: &mut Cx) -> Result<(), RoleError> {
        Ok(())
    }
}

/// The graph's clock: a world simulation (or a replay). The framework runs the clock
/// loop: in lockstep the next tick starts when the actuation answering this one is back;
/// in realtime a timer starts each tick, and an actuation not back by then is a deadline
/// miss (the world steps with the last one).
pub trait ClockRole: Role {
    /// What the world steps with, one per tick.
    type Actuation: reflex_message::Message;

    /// The input the actuations arrive on.
    fn actuation(ports: &Self::Ports) -> &crate::ports::Input<Self::Actuation>;

    /// Starts the first trial or episode.
    fn start(&mut self);

    /// Publishes the state for the loop's tick `tick` (and a trial result if one just
    /// ended). Returns the tick the published state carries, which the actuation will
    /// answer: `tick` for a simulation, the recorded tick for a replay.
    fn publish(&mut self, ports: &mut Self::Ports, tick: u64) -> Result<u64, RoleError>;

    /// Whether the graph's budget is spent (checked after each tick).
    fn budget_spent(&self) -> bool;

    /// Moves to the next tick with the actuation that answered this one, if any.
    fn advance(&mut self, actuation: Option<&Self::Actuation>);

    /// Called once when the node stops, before its statistics are written.
    fn finish(&mut self, _cx: &mut Cx) {}
}

/// What [`Role::new`] gets: the node's place in the graph.
pub struct Setup<'a> {
    pub(crate) ctx: &'a NodeContext,
}

impl core::fmt::Debug for Setup<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Setup")
            .field("node", &self.ctx.name())
            .finish()
    }
}

/// Where a restarted or swapped-in learner resumes from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Resume {
    /// A fresh start.
    Fresh,
    /// The incoming side of a hot-swap: the outgoing learner's hand-over checkpoint.
    Handover(PathBuf),
    /// A restart after a failure: the node's own last checkpoint of this run.
    Restart(PathBuf),
}

impl Resume {
    /// The checkpoint to start from, if any.
    pub fn path(&self) -> Option<&std::path::Path> {
        match self {
            Self::Fresh => None,
            Self::Handover(p) | Self::Restart(p) => Some(p),
        }
    }

    /// Says in the node's log where it starts from: `what` is how far that state had got
    /// (`at trial 12`, `after 40 episodes`).
    pub fn announce(&self, setup: &Setup, what: &str) {
        let (name, inc) = (setup.name(), setup.incarnation());
        match self {
            Self::Fresh => {}
            Self::Handover(p) => crate::log_line!(
                "{name}: incarnation {inc}: taking over from {} {what}",
                p.display()
            ),
            Self::Restart(p) => {
                crate::log_line!(
                    "{name}: restart {inc}: resuming from {} {what}",
                    p.display()
                )
            }
        }
    }
}

impl Setup<'_> {
    /// The node's name.
    pub fn name(&self) -> &str {
        self.ctx.name()
    }

    /// The graph's clock mode.
    pub fn mode(&self) -> ClockMode {
        self.ctx.mode()
    }

    /// The graph's realtime tick rate, Hz.
    pub fn rate_hz(&self) -> f64 {
        self.ctx.graph.rate_hz()
    }

    /// The graph's trial budget, if it has one.
    pub fn trials(&self) -> Option<u32> {
        self.ctx.graph.trials()
    }

    /// A seed for this node's random stream (graph seed and node name).
    pub fn seed(&self) -> u64 {
        self.ctx.seed()
    }

    /// The run directory.
    pub fn run_dir(&self) -> &std::path::Path {
        &self.ctx.run_dir
    }

    /// The process's incarnation (0, then one more per restart or swap).
    pub fn incarnation(&self) -> u32 {
        self.ctx.incarnation
    }

    /// The graph the node runs in.
    pub fn graph(&self) -> &crate::graph::Graph {
        &self.ctx.graph
    }

    /// The node's entry in the graph file.
    pub fn node(&self) -> &crate::graph::NodeSpec {
        &self.ctx.spec
    }

    /// The iceoryx2 node, for a role that opens ports beyond its declared ones (the
    /// recorder opens every topic).
    pub fn ipc(&self) -> &iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service> {
        &self.ctx.ipc
    }

    /// The iceoryx2 domain (topic prefix).
    pub fn domain(&self) -> &str {
        &self.ctx.domain
    }

    /// A publisher on a framework topic the role's ports do not declare (the recorder's
    /// progress), stamped with this node's index and incarnation.
    pub fn publisher<T: crate::samples::Stamped>(
        &self,
        topic: &crate::topic::Topic<T>,
    ) -> Result<crate::topic::TopicPublisher<T>, NodeError> {
        self.ctx.publisher(topic)
    }

    /// Where a learner starts from: a hand-over checkpoint when swapped in, its own last
    /// checkpoint when restarted, otherwise fresh.
    pub fn resume(&self) -> Resume {
        match &self.ctx.swap_checkpoint {
            Some(p) if !p.as_os_str().is_empty() => Resume::Handover(p.clone()),
            Some(_) => Resume::Fresh,
            None => {
                let own = crate::serve::checkpoint_path(&self.ctx.run_dir, self.ctx.name());
                if self.ctx.incarnation > 0 && own.is_file() {
                    Resume::Restart(own)
                } else {
                    Resume::Fresh
                }
            }
        }
    }
}

/// What [`Role::on_wake`] gets: the node's side of the loop.
pub struct Cx<'a> {
    pub(crate) ctx: &'a mut NodeContext,
    pub(crate) control: &'a [GraphControl],
    pub(crate) stopping: bool,
    pub(crate) checkpoint_requested: bool,
}

impl core::fmt::Debug for Cx<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Cx")
            .field("node", &self.ctx.name())
            .finish()
    }
}

impl Cx<'_> {
    /// Records that `tick` was handled (the node's tick count, heartbeats, readiness of
    /// a swapped-in learner).
    pub fn tick(&mut self, tick: u64) {
        self.ctx.tick(tick);
    }

    /// The node's name.
    pub fn name(&self) -> &str {
        self.ctx.name()
    }

    /// When this wake-up began: the end of the node's wait ([`crate::wait::looked_at`]).
    /// Early by at most the node's own turn so far; what a role's watchdogs and deadlines
    /// can measure against without a read of the clock each.
    pub fn woke_at(&self) -> std::time::Instant {
        crate::wait::looked_at()
    }

    /// The graph's clock mode.
    pub fn mode(&self) -> ClockMode {
        self.ctx.mode()
    }

    /// Whether the launcher has said the run is ending: the silence that follows is not a
    /// fault for a watchdog.
    pub fn stopping(&self) -> bool {
        self.stopping
    }

    /// The launcher's commands that arrived with this wake-up (most roles need none; the
    /// framework handles checkpoints, authority for checkpoints, and the stop).
    pub fn control(&self) -> &[GraphControl] {
        self.control
    }

    /// Asks for a checkpoint of [`Role::checkpoint`]'s state once this wake-up is handled,
    /// written off the loop (and only if this process owns the node's checkpoint).
    pub fn request_checkpoint(&mut self) {
        self.checkpoint_requested = true;
    }

    /// Sets a role-specific counter in the node's statistics.
    pub fn counter(&mut self, name: impl Into<String>, value: u64) {
        self.ctx.stats.counters.insert(name.into(), value);
    }

    /// Adds `by` to a role-specific counter; returns its new value.
    pub fn add_to_counter(&mut self, name: &str, by: u64) -> u64 {
        let c = self.ctx.stats.counters.entry(name.to_string()).or_insert(0);
        *c += by;
        *c
    }

    /// Records what a port the role opened itself received, in the node's statistics.
    pub fn received(&mut self, topic: &str, counters: crate::topic::SubscriberCounters) {
        self.ctx.stats.received.insert(
            topic.to_string(),
            crate::node::ReceivedStats {
                received: counters.received,
                gaps: counters.gaps,
            },
        );
    }

    /// Reports a lifecycle state to the launcher (the supervisor's `Authorized`).
    pub fn report(&mut self, state: LifecycleState, value: u64) -> Result<(), NodeError> {
        self.ctx.report_state(state, value)
    }

    /// The last tick handled, if any.
    pub fn last_tick(&self) -> Option<u64> {
        self.ctx.last_tick()
    }
}

/// A role as a registry holds it: its name and kind, its ports and parameters as
/// functions of nothing (so the launcher checks a graph without starting anything), and
/// its entry point.
#[derive(Clone, Copy)]
pub struct RoleSpec {
    /// The name used in graph files (`role = "..."`).
    pub name: &'static str,
    /// One line for `reflex roles`.
    pub summary: &'static str,
    /// The world this variant of the role is for (`None`: any world).
    pub world: Option<&'static str>,
    /// How it takes part in the loop.
    pub kind: RoleKind,
    /// Whether it can be hot-swapped (a learner).
    pub swappable: bool,
    /// Its ports.
    pub ports: fn() -> Vec<PortDecl>,
    /// Checks a `[params]` table before anything starts; the error names the field.
    pub validate_params: fn(&toml::Table) -> Result<(), String>,
    /// The JSON schema of its parameters.
    pub params_schema: fn() -> schemars::Schema,
    /// The node's main loop, run inside its own process.
    pub run: fn(NodeContext) -> RoleResult,
    /// For a role whose topics are named by its params rather than declared as ports (a
    /// link to another host): the topics a node of it publishes into the graph and takes
    /// out of it. Typed like an exec node's topics, by the catalogue and the graph's roles.
    pub topics_from_params: Option<TopicsFromParams>,
    /// Whether a node of it can stand in for the clock of a graph that has none: its
    /// ticks come from another host's graph, over a link.
    pub remote_clock: bool,
}

/// Reads the topics a node names in its params; the error names the field.
pub type TopicsFromParams = fn(&toml::Table) -> Result<ParamTopics, String>;

/// The topics a node names in its params ([`RoleSpec::topics_from_params`]).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ParamTopics {
    /// Topics it publishes into the graph.
    pub publishes: Vec<String>,
    /// Topics it subscribes to.
    pub subscribes: Vec<String>,
}

impl core::fmt::Debug for RoleSpec {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("RoleSpec")
            .field("name", &self.name)
            .field("world", &self.world)
            .finish()
    }
}

/// Parses and validates a role's parameters: the error names the field.
pub fn parse_and_validate<P: Params>(params: &toml::Table) -> Result<P, String> {
    P::check_keys(params)?;
    let p: P = parse_params(params)?;
    p.validate()?;
    Ok(p)
}

fn declared_ports<R: Role>() -> Vec<PortDecl> {
    let mut set = PortSet::describe();
    // A describing set opens nothing, so declaring cannot fail on I/O; a role whose
    // declaration fails anyway has no ports to check.
    let _ = R::ports(&mut set);
    set.decls().to_vec()
}

impl RoleSpec {
    /// The entry of loop role `R`, for any world.
    pub fn of<R: LoopRole>() -> Self {
        Self {
            name: R::NAME,
            summary: R::SUMMARY,
            world: None,
            kind: R::KIND,
            swappable: R::SWAPPABLE,
            ports: declared_ports::<R>,
            validate_params: |t| R::check_params(&parse_and_validate::<R::Params>(t)?),
            params_schema: || schemars::schema_for!(R::Params),
            run: crate::serve::serve::<R>,
            topics_from_params: None,
            remote_clock: false,
        }
    }

    /// The entry of clock role `R`.
    pub fn clock<R: ClockRole>() -> Self {
        Self {
            kind: RoleKind::Clock,
            swappable: false,
            run: crate::serve::serve_clock::<R>,
            ..Self {
                name: R::NAME,
                summary: R::SUMMARY,
                world: None,
                kind: RoleKind::Clock,
                swappable: false,
                ports: declared_ports::<R>,
                validate_params: |t| R::check_params(&parse_and_validate::<R::Params>(t)?),
                params_schema: || schemars::schema_for!(R::Params),
                run: crate::serve::serve_clock::<R>,
                topics_from_params: None,
                remote_clock: false,
            }
        }
    }

    /// The same entry as the variant for world `world`.
    pub fn for_world(self, world: &'static str) -> Self {
        Self {
            world: Some(world),
            ..self
        }
    }

    /// Whether the role drives the graph's clock.
    pub fn is_clock(&self) -> bool {
        self.kind == RoleKind::Clock
    }

    /// Whether the role runs outside the control loop.
    pub fn is_background(&self) -> bool {
        self.kind == RoleKind::Background
    }
}

/// Deserializes a role's params table into its typed config, with an error that names the
/// offending field. Roles use this in `validate_params` and at start-up.
pub fn parse_params<T: serde::de::DeserializeOwned>(params: &toml::Table) -> Result<T, String> {
    // Round-trip through TOML text so that serde's `deny_unknown_fields` and type errors
    // report the key by name.
    let text = toml::to_string(params).map_err(|e| e.to_string())?;
    toml::from_str::<T>(&text).map_err(|e| {
        let message = e.message().trim().to_string();
        // Type errors point at the value; name its key, which the message leaves out.
        let key = e.span().and_then(|span| {
            let line_start = text[..span.start.min(text.len())]
                .rfind('\n')
                .map_or(0, |i| i + 1);
            let line = text[line_start..].lines().next()?;
            let (key, _) = line.split_once('=')?;
            Some(key.trim().trim_matches('"').to_string())
        });
        match key {
            Some(key) if !key.is_empty() && !message.contains(&format!("`{key}`")) => {
                format!("{key}: {message}")
            }
            _ => message,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Cfg {
        units: usize,
        decay: f64,
    }

    #[test]
    fn errors_name_the_key() {
        let t: toml::Table = toml::from_str("units = \"six\"\ndecay = 0.5").unwrap();
        let e = parse_params::<Cfg>(&t).unwrap_err();
        assert!(e.starts_with("units: "), "{e}");
        let t: toml::Table = toml::from_str("units = 6\ndecay = 0.5\nextra = 1").unwrap();
        let e = parse_params::<Cfg>(&t).unwrap_err();
        assert!(e.contains("extra"), "{e}");
    }
}
