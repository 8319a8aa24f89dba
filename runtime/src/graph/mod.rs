//! Graph files: the TOML description of a process graph, and its validation.
//!
//! Validation runs before any process starts and reports errors that name the file, the
//! line and the field. See the README's "Graph file reference" for every key.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use toml::Spanned;

use crate::clock::ClockMode;
use crate::role::RoleSpec;
use crate::wait::WaitStrategy;

mod topology;

/// Highest tick rate accepted in realtime mode.
pub const MAX_RATE_HZ: f64 = 10_000.0;
/// Default realtime rate.
pub const DEFAULT_RATE_HZ: f64 = 100.0;

/// A validation error, located in the graph file.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphError {
    /// The graph file (path or `builtin:<name>`).
    pub file: String,
    /// 1-based line, where known.
    pub line: Option<usize>,
    /// 1-based column, where known.
    pub column: Option<usize>,
    /// The field, as a dotted path (`nodes[2].cpu`).
    pub field: String,
    /// What is wrong and, where possible, what is expected.
    pub message: String,
}

impl core::fmt::Display for GraphError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}", self.file)?;
        match (self.line, self.column) {
            (Some(l), Some(c)) => write!(f, ":{l}:{c}")?,
            (Some(l), None) => write!(f, ":{l}")?,
            _ => {}
        }
        write!(f, ": {}: {}", self.field, self.message)
    }
}

impl std::error::Error for GraphError {}

/// Restart behaviour of a node whose process fails.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RestartKind {
    /// A failed node fails the graph.
    #[default]
    Never,
    /// A failed node is restarted, up to `max_restarts` times, after `backoff_ms`.
    OnFailure,
}

/// A node's restart policy (`restart = { policy = "on-failure", max_restarts = 3 }`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RestartPolicy {
    /// `never` or `on-failure`.
    #[serde(default)]
    pub policy: RestartKind,
    /// Restarts allowed before the graph fails.
    #[serde(default = "default_max_restarts")]
    pub max_restarts: u32,
    /// Delay before a restart, doubled after each restart of the same node.
    #[serde(default = "default_backoff_ms")]
    pub backoff_ms: u64,
}

fn default_max_restarts() -> u32 {
    3
}
fn default_backoff_ms() -> u64 {
    200
}

impl Default for RestartPolicy {
    fn default() -> Self {
        Self {
            policy: RestartKind::Never,
            max_restarts: default_max_restarts(),
            backoff_ms: default_backoff_ms(),
        }
    }
}

/// One node of a graph file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeSpec {
    /// Unique node name; also its log and stats file name.
    pub name: Spanned<String>,
    /// A built-in role (see `reflex roles`). Exactly one of `role` and `exec` is set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub role: Option<Spanned<String>>,
    /// A user executable to run instead of a built-in role.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exec: Option<Spanned<String>>,
    /// For an `exec` node built on reflex's node API: ask the executable for its ports,
    /// message types and params check (`<exec> --reflex-describe`) before launch, so it
    /// is checked, remapped and recorded like a built-in role.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub describe: bool,
    /// Extra command-line arguments for the process.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub args: Vec<String>,
    /// CPU core to pin the process to.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu: Option<Spanned<usize>>,
    /// `SCHED_FIFO` priority in realtime mode (1–99, 0 = normal scheduler), overriding the
    /// graph's `realtime_priority`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub priority: Option<Spanned<u8>>,
    /// How this node waits for samples (`block` or `spin`), overriding the graph's `wait`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wait: Option<Spanned<WaitStrategy>>,
    /// What to do when the process fails.
    #[serde(default)]
    pub restart: RestartPolicy,
    /// Role parameters, checked by the role.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub params: Option<Spanned<toml::Table>>,
    /// Port → topic bindings: `remap = { state = "turtlebot/state" }` binds the role's
    /// port `state` to that topic instead of its default.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub remap: BTreeMap<String, Spanned<String>>,
    /// For `exec` nodes: topics the executable publishes.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub publishes: Vec<Spanned<String>>,
    /// For `exec` nodes: topics the executable subscribes to.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub subscribes: Vec<Spanned<String>>,
}

impl NodeSpec {
    /// The node's name.
    pub fn name(&self) -> &str {
        self.name.get_ref()
    }

    /// The role name, if it is a built-in node.
    pub fn role(&self) -> Option<&str> {
        self.role.as_ref().map(|r| r.get_ref().as_str())
    }

    /// The port bindings of `remap`, port name → topic name.
    pub fn remap(&self) -> BTreeMap<String, String> {
        self.remap
            .iter()
            .map(|(k, v)| (k.clone(), v.get_ref().clone()))
            .collect()
    }

    /// A node the launcher adds: `name` with role `role`, nothing else set.
    pub fn builtin(name: &str, role: &str) -> Self {
        NodeSpec {
            name: Spanned::new(0..0, name.to_string()),
            role: Some(Spanned::new(0..0, role.to_string())),
            exec: None,
            describe: false,
            args: Vec::new(),
            cpu: None,
            priority: None,
            wait: None,
            restart: RestartPolicy::default(),
            params: None,
            remap: BTreeMap::new(),
            publishes: Vec::new(),
            subscribes: Vec::new(),
        }
    }

    /// The params table (empty if none was given).
    pub fn params(&self) -> toml::Table {
        self.params
            .as_ref()
            .map(|p| p.get_ref().clone())
            .unwrap_or_default()
    }
}

/// A graph file as written.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraphFile {
    /// Graph name; the default domain and run-directory prefix.
    pub name: Spanned<String>,
    /// `lockstep` (default) or `realtime`.
    #[serde(default)]
    pub mode: ClockMode,
    /// Tick rate in realtime mode, Hz.
    #[serde(default = "default_rate")]
    pub rate_hz: Spanned<f64>,
    /// Seed for every random choice in the graph.
    #[serde(default)]
    pub seed: u64,
    /// Stop after this many trials.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trials: Option<Spanned<u32>>,
    /// Stop after this many seconds of wall time.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<Spanned<f64>>,
    /// `SCHED_FIFO` priority (1–99) of the control-loop nodes in realtime mode; 0 keeps
    /// the normal scheduler. Background roles (the recorder) never get it, and a node's own
    /// `priority` overrides it.
    #[serde(default = "default_realtime_priority")]
    pub realtime_priority: Spanned<u8>,
    /// How the nodes wait for samples: `spin` (lockstep's default) or `block` (realtime's,
    /// and the only one realtime takes). See `reflex_runtime::wait`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wait: Option<Spanned<WaitStrategy>>,
    /// The world of a graph without a clock of its own, whose ticks come from another
    /// host over a link (`zenoh-bridge`): it picks each role's variant, as a clock role
    /// does elsewhere.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub world: Option<Spanned<String>>,
    /// The nodes, in start order (they stop in reverse order).
    #[serde(default)]
    pub nodes: Vec<NodeSpec>,
}

/// The default `realtime_priority`: above interrupt threads' usual 50, below the kernel's
/// own watchdogs at 99.
pub const DEFAULT_REALTIME_PRIORITY: u8 = 80;

/// The highest `SCHED_FIFO` priority Linux has.
pub const MAX_REALTIME_PRIORITY: u8 = 99;

fn default_realtime_priority() -> Spanned<u8> {
    Spanned::new(0..0, DEFAULT_REALTIME_PRIORITY)
}

fn default_rate() -> Spanned<f64> {
    Spanned::new(0..0, DEFAULT_RATE_HZ)
}

/// Command-line overrides applied on top of a graph file.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Overrides {
    /// `--mode`.
    pub mode: Option<ClockMode>,
    /// `--wait`: every node's wait strategy.
    pub wait: Option<WaitStrategy>,
    /// `--rate`.
    pub rate_hz: Option<f64>,
    /// `--seed`.
    pub seed: Option<u64>,
    /// `--trials`.
    pub trials: Option<u32>,
    /// `--duration`.
    pub duration_s: Option<f64>,
    /// `--no-pin`: every node unpinned, whatever the file's `cpu` says.
    pub unpin: bool,
    /// `--set node.key=value` and friends, applied in order before the nodes are checked.
    pub params: Vec<ParamOverride>,
    /// Built-in nodes `(name, role)` the launcher adds at the front of the graph (started
    /// first, stopped last), e.g. the recorder. A node already present by name is kept.
    pub prepend_nodes: Vec<(String, String)>,
    /// Params of the launcher's own nodes, by name (the recorder's live viewer), checked
    /// against their role as a graph file's are.
    pub builtin_params: BTreeMap<String, toml::Table>,
    /// What each `describe = true` exec node said about itself, by node name.
    pub described: BTreeMap<String, crate::exec::ExecDescription>,
}

/// Which nodes a [`ParamOverride`] applies to.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamTarget {
    /// The node with this name.
    Node(String),
    /// Every node with this role.
    Role(String),
}

/// One parameter set from the command line: `target`'s `params.key = value`.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamOverride {
    /// The nodes it applies to.
    pub target: ParamTarget,
    /// The params key.
    pub key: String,
    /// The new value.
    pub value: toml::Value,
    /// Where it came from, for error messages (e.g. `--set learner.units=6`).
    pub origin: String,
}

impl ParamOverride {
    /// Parses `node.key=value`. The value is read as a TOML value (`6`, `true`, `"text"`,
    /// `[1, 2]`); anything that is not valid TOML is taken as a string, so
    /// `--set sim.start_distribution=pull-forward` works unquoted.
    pub fn parse_assignment(text: &str) -> Result<Self, String> {
        let bad = || format!("--set {text:?}: expected node.key=value");
        let (lhs, value) = text.split_once('=').ok_or_else(bad)?;
        let (node, key) = lhs.trim().split_once('.').ok_or_else(bad)?;
        if node.is_empty() || key.is_empty() {
            return Err(bad());
        }
        let value = value.trim();
        let parsed = toml::from_str::<toml::Table>(&format!("v = {value}"))
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(value.to_string()));
        Ok(Self {
            target: ParamTarget::Node(node.to_string()),
            key: key.to_string(),
            value: parsed,
            origin: format!("--set {text}"),
        })
    }
}

/// A parsed, validated graph, ready to launch.
#[derive(Debug, Clone)]
pub struct Graph {
    /// Where it came from (path or `builtin:<name>`).
    pub source: String,
    /// The file with overrides applied.
    pub file: GraphFile,
    /// Index of the clock node in `file.nodes`.
    pub clock_node: usize,
    /// The world the graph runs (its clock role's), which picks each generic role's
    /// variant.
    pub world: Option<String>,
    /// Per node, how it takes part in the loop.
    info: Vec<NodeInfo>,
    /// Per node, its resolved role (`None` for an `exec` node, and in a process that was
    /// not built with it).
    roles: Vec<Option<RoleSpec>>,
    /// Every topic the graph uses.
    topics: Vec<GraphTopic>,
}

/// What the launcher and every node process need to know of a node's role.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct NodeInfo {
    /// Loop, clock or background.
    pub kind: crate::role::RoleKind,
    /// A learner (hot-swappable).
    pub swappable: bool,
}

/// A validated graph as the launcher hands it to the node processes (`graph.json` in the
/// run directory): nothing to check again, and nothing a node needs to have been built
/// with (an `exec` node knows only its own role).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct GraphImage {
    source: String,
    toml: String,
    clock_node: usize,
    world: Option<String>,
    info: Vec<NodeInfo>,
    topics: Vec<GraphTopic>,
}

/// A topic of a graph: its name, limits and message type, and who uses it. The launcher
/// writes the table to the run directory (`topics.json`), where tools find the types of
/// streams they were not built with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraphTopic {
    /// The topic, relative to the domain.
    pub name: String,
    /// Its limits.
    pub spec: crate::topic::TopicSpec,
    /// Its message type.
    pub message: reflex_message::MessageType,
    /// The nodes that publish it (`launcher`, `operator` for those from outside).
    pub publishers: Vec<String>,
    /// The nodes that subscribe to it.
    pub subscribers: Vec<String>,
    /// How it crosses to another host: `export`, `import` (a link node's params), or
    /// neither.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub link: Vec<String>,
}

impl Graph {
    /// Graph name.
    pub fn name(&self) -> &str {
        self.file.name.get_ref()
    }
    /// Clock mode.
    pub fn mode(&self) -> ClockMode {
        self.file.mode
    }
    /// Realtime tick rate, Hz.
    pub fn rate_hz(&self) -> f64 {
        *self.file.rate_hz.get_ref()
    }
    /// Seed.
    pub fn seed(&self) -> u64 {
        self.file.seed
    }
    /// Trial budget, if any.
    pub fn trials(&self) -> Option<u32> {
        self.file.trials.as_ref().map(|t| *t.get_ref())
    }
    /// Wall-time budget, if any.
    pub fn duration_s(&self) -> Option<f64> {
        self.file.duration_s.as_ref().map(|d| *d.get_ref())
    }
    /// Nodes in start order.
    pub fn nodes(&self) -> &[NodeSpec] {
        &self.file.nodes
    }
    /// Every topic the graph uses, with its type: what the recorder records.
    pub fn topics(&self) -> &[GraphTopic] {
        &self.topics
    }
    /// The graph as the node processes read it (`graph.json`).
    pub fn image(&self) -> String {
        let image = GraphImage {
            source: self.source.clone(),
            toml: self.to_toml(),
            clock_node: self.clock_node,
            world: self.world.clone(),
            info: self.info.clone(),
            topics: self.topics.clone(),
        };
        serde_json::to_string_pretty(&image).unwrap_or_default()
    }
    /// The graph from its image, the roles of this process (`roles`) resolved for its
    /// world: what a node process starts from.
    pub fn from_image(text: &str, roles: &[RoleSpec]) -> Result<Graph, String> {
        let image: GraphImage = serde_json::from_str(text).map_err(|e| {
            format!("not a graph image (the launcher's graph.json in the run directory): {e}")
        })?;
        let file: GraphFile = toml::from_str(&image.toml).map_err(|e| e.to_string())?;
        if image.info.len() != file.nodes.len() || image.clock_node >= file.nodes.len() {
            return Err("the image's node list does not match its graph".into());
        }
        let node_roles = file
            .nodes
            .iter()
            .map(|n| {
                n.role()
                    .and_then(|r| find_role(roles, r, image.world.as_deref()))
                    .copied()
            })
            .collect();
        Ok(Graph {
            source: image.source,
            file,
            clock_node: image.clock_node,
            world: image.world,
            info: image.info,
            roles: node_roles,
            topics: image.topics,
        })
    }
    /// The same graph with `file` in place of its file (a hot-swap's changed params): the
    /// nodes, their roles and the topics are the same.
    pub fn with_file(&self, file: GraphFile) -> Graph {
        Graph {
            file,
            ..self.clone()
        }
    }
    /// Node `index`'s role, `None` for an `exec` node.
    pub fn role_of(&self, index: usize) -> Option<&RoleSpec> {
        self.roles.get(index)?.as_ref()
    }
    /// Whether node `index` is a learner: a swappable role, an `exec` node that
    /// publishes `learner/command`, or a link that brings it from another host (the
    /// remote learner's commands, which go through this graph's supervisor).
    pub fn is_learner(&self, index: usize) -> bool {
        let publishes_commands = || {
            self.topics.iter().any(|t| {
                t.name == crate::actuation::LEARNER_COMMAND.name
                    && t.publishers
                        .iter()
                        .any(|p| Some(p.as_str()) == self.node_name(index))
            })
        };
        match self.role_of(index) {
            Some(r) if r.topics_from_params.is_some() => publishes_commands(),
            Some(r) => r.swappable,
            None => self.file.nodes.get(index).is_some_and(|n| {
                n.publishes
                    .iter()
                    .any(|t| t.get_ref() == crate::actuation::LEARNER_COMMAND.name)
            }),
        }
    }

    fn node_name(&self, index: usize) -> Option<&str> {
        self.file.nodes.get(index).map(NodeSpec::name)
    }
    /// Whether node `index`'s role works outside the control loop (the recorder).
    pub fn is_background(&self, index: usize) -> bool {
        self.role_of(index).is_some_and(RoleSpec::is_background)
    }
    /// The `SCHED_FIFO` priority node `index` runs at, or `None` for the normal scheduler:
    /// only in realtime mode, never for background roles, the node's `priority` before the
    /// graph's `realtime_priority`, and 0 meaning none.
    pub fn realtime_priority(&self, index: usize) -> Option<u8> {
        if self.mode() != ClockMode::Realtime || self.is_background(index) {
            return None;
        }
        let node = self.file.nodes.get(index)?;
        let p = node
            .priority
            .as_ref()
            .map_or(*self.file.realtime_priority.get_ref(), |p| *p.get_ref());
        (p > 0).then_some(p)
    }
    /// How node `index` waits for samples: its own `wait`, else the graph's, else the
    /// mode's default.
    ///
    /// `futex` becomes `events` for a node with an input an `exec` node publishes: such a
    /// publisher notifies iceoryx2 listeners and may not ring doorbells.
    ///
    /// A background role (the recorder) waits on events unless its node says otherwise:
    /// it sleeps until its own timer, and spinning would only burn its core.
    pub fn wait_strategy(&self, index: usize) -> WaitStrategy {
        let node = self.file.nodes.get(index).and_then(|n| n.wait.as_ref());
        if node.is_none() && self.is_background(index) {
            return WaitStrategy::Events;
        }
        let chosen = node
            .or(self.file.wait.as_ref())
            .map_or(WaitStrategy::default_for(self.mode()), |w| *w.get_ref());
        if chosen == WaitStrategy::Futex && self.has_exec_publisher(index) {
            return WaitStrategy::Events;
        }
        chosen
    }

    /// Whether node `index` and every graph node that publishes one of its inputs are
    /// pinned to one and the same CPU (publishers outside the graph, the launcher and
    /// operators, and background nodes do not count). There a spinning node that gets a
    /// turn before its sample is ahead of its publisher in the core's rotation, and sleeps
    /// until it rings ([`crate::wait::CoreTurns`]); a node fed from another core only
    /// ever waits for that core, and gives its own to its neighbours meanwhile.
    pub fn fed_from_own_core(&self, index: usize) -> bool {
        let cpu_of = |i: usize| {
            self.file
                .nodes
                .get(i)
                .and_then(|n| n.cpu.as_ref())
                .map(|c| *c.get_ref())
        };
        let (Some(me), Some(cpu)) = (self.node_name(index), cpu_of(index)) else {
            return false;
        };
        let mut feeders = self
            .feeders(me)
            .filter(|&i| i != index && !self.is_background(i))
            .peekable();
        feeders.peek().is_some() && feeders.all(|i| cpu_of(i) == Some(cpu))
    }

    /// The graph nodes that publish a topic node `me` subscribes to, once per topic.
    fn feeders<'g>(&'g self, me: &'g str) -> impl Iterator<Item = usize> + 'g {
        self.topics
            .iter()
            .filter(move |t| t.subscribers.iter().any(|s| s == me))
            .flat_map(|t| &t.publishers)
            .filter_map(|p| self.file.nodes.iter().position(|n| n.name() == p))
    }

    /// Whether the graph's publishers ring node `index`'s doorbell ([`crate::doorbell`]):
    /// it waits on it (`futex` or `spin`) and is not a background node, which polls on
    /// its own timer.
    pub fn rung(&self, index: usize) -> bool {
        !self.is_background(index)
            && matches!(
                self.wait_strategy(index),
                WaitStrategy::Futex | WaitStrategy::Spin
            )
    }

    /// Whether every sample node `index`'s inputs get from the graph comes with a ring:
    /// [`Graph::rung`], and no `exec` node publishes to it (a process of another language
    /// may not ring).
    pub fn announced_by_its_bell(&self, index: usize) -> bool {
        self.rung(index) && !self.has_exec_publisher(index)
    }

    fn has_exec_publisher(&self, index: usize) -> bool {
        self.node_name(index)
            .is_some_and(|me| self.feeders(me).any(|i| self.role_of(i).is_none()))
    }
    /// The graph as TOML, overrides applied: the run directory's `graph.toml`.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(&self.file).unwrap_or_else(|e| format!("# unserializable: {e}\n"))
    }
}

/// Where a graph argument points.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum GraphSource {
    /// A graph shipped inside the binary.
    Builtin(&'static str, &'static str),
    /// A file on disk.
    File(PathBuf),
}

/// Resolves `reflex launch <arg>`: an existing path, something that looks like a path
/// (contains `/` or ends in `.toml`), or the name of a built-in graph.
pub fn resolve_source(
    arg: &str,
    builtins: &[(&'static str, &'static str)],
) -> Result<GraphSource, String> {
    let path = Path::new(arg);
    if path.is_file() {
        return Ok(GraphSource::File(path.to_path_buf()));
    }
    if arg.contains('/') || arg.ends_with(".toml") {
        return Err(format!("graph file {arg} does not exist"));
    }
    builtins
        .iter()
        .find(|(name, _)| *name == arg)
        .map(|(name, text)| GraphSource::Builtin(name, text))
        .ok_or_else(|| {
            let names: Vec<&str> = builtins.iter().map(|(n, _)| *n).collect();
            format!(
                "no built-in graph named {arg:?} and no such file; built-in graphs: {}",
                names.join(", ")
            )
        })
}

/// Loads the text of a graph source; returns `(label, text)`.
pub fn read_source(source: &GraphSource) -> Result<(String, String), String> {
    match source {
        GraphSource::Builtin(name, text) => Ok((format!("builtin:{name}"), text.to_string())),
        GraphSource::File(path) => std::fs::read_to_string(path)
            .map(|t| (path.display().to_string(), t))
            .map_err(|e| format!("cannot read graph file {}: {e}", path.display())),
    }
}

struct Locator<'a> {
    file: &'a str,
    text: &'a str,
}

impl Locator<'_> {
    fn at(
        &self,
        span: core::ops::Range<usize>,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> GraphError {
        let (line, column) = if span.start == 0 && span.end == 0 {
            (None, None)
        } else {
            let before = &self.text[..span.start.min(self.text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.len() - before.rfind('\n').map(|i| i + 1).unwrap_or(0) + 1;
            (Some(line), Some(column))
        };
        GraphError {
            file: self.file.to_string(),
            line,
            column,
            field: field.into(),
            message: message.into(),
        }
    }
    fn nowhere(&self, field: impl Into<String>, message: impl Into<String>) -> GraphError {
        self.at(0..0, field, message)
    }
}

fn valid_identifier(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

/// Parses and validates a graph file. `cpus` are those a node may be pinned to (the
/// launcher's affinity, [`crate::node::usable_cpus`]); `roles` are the
/// roles the binary offers.
///
/// The checks run in order, each its own function: the TOML itself, the command-line
/// overrides, the graph-wide settings, each node's role and params, the topology (every
/// port bound to a topic of its type, every input published), then the CPUs.
pub fn parse(
    file_label: &str,
    text: &str,
    overrides: &Overrides,
    roles: &[RoleSpec],
    cpus: &[usize],
) -> Result<Graph, GraphError> {
    let loc = Locator {
        file: file_label,
        text,
    };
    let mut file: GraphFile = toml::from_str(text).map_err(|e| {
        let span = e.span().unwrap_or(0..0);
        let message = e.message().trim().to_string();
        loc.at(span, "toml", message)
    })?;
    let set_by = apply_overrides(&mut file, overrides, &loc)?;
    check_settings(&file, &loc)?;
    let Resolved {
        nodes: resolutions,
        mut clock_node,
        world,
    } = resolve_roles(&file, roles, overrides, &set_by, &loc)?;
    let catalogue = crate::catalogue::of_roles(roles);
    let topics = topology::check(&file, &resolutions, &catalogue, &loc)?;
    let mut info: Vec<NodeInfo> = file
        .nodes
        .iter()
        .zip(&resolutions)
        .map(|(n, r)| r.info(n))
        .collect();
    let mut node_roles: Vec<Option<RoleSpec>> = resolutions
        .iter()
        .map(|r| match r {
            Resolution::Role(s) => Some(*s),
            _ => None,
        })
        .collect();
    check_cpus(&file, cpus, &loc)?;

    // Added after validation, so errors keep the user's own node indices. These nodes
    // take only the launcher's params and only publish graph/status, which admits every
    // node.
    for (name, role) in overrides.prepend_nodes.iter().rev() {
        if file.nodes.iter().any(|n| n.name() == name) {
            continue;
        }
        let spec = find_role(roles, role, world.as_deref()).ok_or_else(|| {
            loc.nowhere(
                "nodes",
                format!("the launcher's node {name:?} needs role {role:?}, which this build lacks"),
            )
        })?;
        let mut node = NodeSpec::builtin(name, role);
        let mut params = overrides
            .builtin_params
            .get(name)
            .cloned()
            .unwrap_or_default();
        let mut origins = Vec::new();
        for o in &overrides.params {
            if matches!(&o.target, ParamTarget::Node(n) if n == name) {
                params.insert(o.key.clone(), o.value.clone());
                origins.push(o.origin.as_str());
            }
        }
        if !params.is_empty() {
            (spec.validate_params)(&params).map_err(|e| {
                let by = if origins.is_empty() {
                    String::new()
                } else {
                    format!(" ({})", origins.join(", "))
                };
                loc.nowhere("params", format!("the launcher's node {name:?}{by}: {e}"))
            })?;
            node.params = Some(Spanned::new(0..0, params));
        }
        file.nodes.insert(0, node);
        info.insert(
            0,
            NodeInfo {
                kind: spec.kind,
                swappable: spec.swappable,
            },
        );
        node_roles.insert(0, Some(*spec));
        clock_node += 1;
    }
    Ok(Graph {
        source: file_label.to_string(),
        file,
        clock_node,
        world,
        info,
        roles: node_roles,
        topics,
    })
}

/// Asks every `describe = true` exec node of the graph `text` to describe itself (see
/// [`crate::exec`]), with its params as `overrides` leave them: what [`parse`] then checks
/// those nodes with, in [`Overrides::described`].
pub fn describe_exec_nodes(
    file_label: &str,
    text: &str,
    overrides: &Overrides,
) -> Result<BTreeMap<String, crate::exec::ExecDescription>, GraphError> {
    let loc = Locator {
        file: file_label,
        text,
    };
    let mut file: GraphFile = toml::from_str(text).map_err(|e| {
        let span = e.span().unwrap_or(0..0);
        loc.at(span, "toml", e.message().trim().to_string())
    })?;
    apply_overrides(&mut file, overrides, &loc)?;
    let mut out = BTreeMap::new();
    for (i, node) in file.nodes.iter().enumerate() {
        let (Some(exec), true) = (&node.exec, node.describe) else {
            continue;
        };
        let d = crate::exec::describe(exec.get_ref(), &node.args, &node.params())
            .map_err(|e| loc.at(exec.span(), format!("nodes[{i}].exec"), e.to_string()))?;
        out.insert(node.name().to_string(), d);
    }
    Ok(out)
}

/// Applies the command-line overrides; returns, per node, the `--set`s that touched it
/// (to name them in param errors).
fn apply_overrides(
    file: &mut GraphFile,
    overrides: &Overrides,
    loc: &Locator,
) -> Result<HashMap<String, Vec<String>>, GraphError> {
    if let Some(mode) = overrides.mode {
        // A lockstep file's waits are for lockstep: `--mode realtime` runs it on events.
        if mode == ClockMode::Realtime && file.mode == ClockMode::Lockstep {
            file.wait = None;
            for node in &mut file.nodes {
                node.wait = None;
            }
        }
        file.mode = mode;
    }
    if let Some(wait) = overrides.wait {
        file.wait = Some(Spanned::new(0..0, wait));
        for node in &mut file.nodes {
            node.wait = None;
        }
    }
    if overrides.unpin {
        for node in &mut file.nodes {
            node.cpu = None;
        }
    }
    if let Some(rate) = overrides.rate_hz {
        file.rate_hz = Spanned::new(0..0, rate);
    }
    if let Some(seed) = overrides.seed {
        file.seed = seed;
    }
    if let Some(trials) = overrides.trials {
        file.trials = Some(Spanned::new(0..0, trials));
    }
    if let Some(d) = overrides.duration_s {
        file.duration_s = Some(Spanned::new(0..0, d));
    }
    let mut set_by: HashMap<String, Vec<String>> = HashMap::new();
    for o in &overrides.params {
        let mut hit = false;
        for node in &mut file.nodes {
            let matches = match &o.target {
                ParamTarget::Node(name) => node.name() == name,
                ParamTarget::Role(role) => node.role() == Some(role.as_str()),
            };
            if !matches {
                continue;
            }
            hit = true;
            set_by
                .entry(node.name().to_string())
                .or_default()
                .push(o.origin.clone());
            let span = node.params.as_ref().map_or(0..0, |p| p.span());
            let mut table = node.params();
            table.insert(o.key.clone(), o.value.clone());
            node.params = Some(Spanned::new(span, table));
        }
        // The launcher's own nodes (the recorder) join after validation; their `--set`s
        // are applied there.
        let launchers = matches!(&o.target, ParamTarget::Node(n)
            if overrides.prepend_nodes.iter().any(|(p, _)| p == n));
        if !hit && !launchers {
            let (what, name) = match &o.target {
                ParamTarget::Node(n) => ("node named", n),
                ParamTarget::Role(r) => ("node with role", r),
            };
            let names: Vec<&str> = file.nodes.iter().map(|n| n.name()).collect();
            return Err(loc.nowhere(
                "params",
                format!(
                    "{}: the graph has no {what} {name:?} (nodes: {})",
                    o.origin,
                    names.join(", ")
                ),
            ));
        }
    }
    Ok(set_by)
}

/// The graph-wide settings and the nodes' names and priorities.
/// Realtime takes only `wait = "events"`: its clock waits on a timer, which only an
/// event wait set can, and a node spinning at `SCHED_FIFO` would starve every normal
/// process on its core (see [`crate::wait`]).
fn check_wait(file: &GraphFile, loc: &Locator) -> Result<(), GraphError> {
    if file.mode != ClockMode::Realtime {
        return Ok(());
    }
    let graph = file.wait.as_ref().map(|w| (w, "wait".to_string()));
    let nodes = file
        .nodes
        .iter()
        .enumerate()
        .filter_map(|(i, n)| n.wait.as_ref().map(|w| (w, format!("nodes[{i}].wait"))));
    for (w, field) in graph.into_iter().chain(nodes) {
        if *w.get_ref() != WaitStrategy::Events {
            return Err(loc.at(
                w.span(),
                field,
                format!(
                    "wait = {:?} is for lockstep; realtime nodes wait on events (the clock \
                     waits on its timer, and a node spinning at SCHED_FIFO would starve the \
                     recorder and every other normal process on its core): remove it, set \
                     \"events\", or run with --mode lockstep",
                    w.get_ref().as_str()
                ),
            ));
        }
    }
    Ok(())
}

fn check_settings(file: &GraphFile, loc: &Locator) -> Result<(), GraphError> {
    if !valid_identifier(file.name.get_ref()) {
        return Err(loc.at(
            file.name.span(),
            "name",
            format!(
                "graph name {:?} must be 1-64 characters of letters, digits, '-' or '_'",
                file.name.get_ref()
            ),
        ));
    }
    let rate = *file.rate_hz.get_ref();
    if !(rate.is_finite() && rate > 0.0 && rate <= MAX_RATE_HZ) {
        return Err(loc.at(
            file.rate_hz.span(),
            "rate_hz",
            format!("rate {rate} Hz is out of range; expected a number in (0, {MAX_RATE_HZ}]"),
        ));
    }
    let priority_range = |p: &Spanned<u8>, field: String| {
        if *p.get_ref() > MAX_REALTIME_PRIORITY {
            Err(loc.at(
                p.span(),
                field,
                format!(
                    "priority {} is out of range; SCHED_FIFO priorities are 1..={MAX_REALTIME_PRIORITY}, 0 for the normal scheduler",
                    p.get_ref()
                ),
            ))
        } else {
            Ok(())
        }
    };
    priority_range(&file.realtime_priority, "realtime_priority".into())?;
    for (i, node) in file.nodes.iter().enumerate() {
        if let Some(p) = &node.priority {
            priority_range(p, format!("nodes[{i}].priority"))?;
        }
    }
    check_wait(file, loc)?;
    if let Some(t) = &file.trials {
        if *t.get_ref() == 0 {
            return Err(loc.at(t.span(), "trials", "trials must be at least 1"));
        }
    }
    if let Some(d) = &file.duration_s {
        let v = *d.get_ref();
        if !(v.is_finite() && v > 0.0) {
            return Err(loc.at(
                d.span(),
                "duration_s",
                format!("duration {v} s must be a positive number"),
            ));
        }
    }
    if file.nodes.is_empty() {
        return Err(loc.nowhere(
            "nodes",
            "the graph has no nodes; add at least one [[nodes]] table",
        ));
    }
    let mut seen: HashMap<&str, usize> = HashMap::new();
    for (i, node) in file.nodes.iter().enumerate() {
        let name = node.name.get_ref().as_str();
        if !valid_identifier(name) {
            return Err(loc.at(
                node.name.span(),
                format!("nodes[{i}].name"),
                format!(
                    "node name {name:?} must be 1-64 characters of letters, digits, '-' or '_'"
                ),
            ));
        }
        if let Some(prev) = seen.insert(name, i) {
            return Err(loc.at(
                node.name.span(),
                format!("nodes[{i}].name"),
                format!("duplicate node name {name:?} (first used by nodes[{prev}])"),
            ));
        }
    }
    Ok(())
}

/// The role `name` for `world`: its variant for that world, else its world-independent
/// entry.
pub fn find_role<'a>(
    roles: &'a [RoleSpec],
    name: &str,
    world: Option<&str>,
) -> Option<&'a RoleSpec> {
    roles
        .iter()
        .find(|r| r.name == name && r.world.is_some() && r.world == world)
        .or_else(|| roles.iter().find(|r| r.name == name && r.world.is_none()))
}

/// A node as the checks see it.
#[derive(Debug, Clone)]
pub(crate) enum Resolution {
    /// A built-in role.
    Role(RoleSpec),
    /// An `exec` node that described itself.
    Described(crate::exec::ExecDescription),
    /// An `exec` node with listed topics (`publishes`, `subscribes`).
    Listed,
}

impl Resolution {
    fn info(&self, node: &NodeSpec) -> NodeInfo {
        use crate::role::RoleKind;
        match self {
            Self::Role(r) => NodeInfo {
                kind: r.kind,
                swappable: r.swappable,
            },
            Self::Described(d) => NodeInfo {
                kind: d.kind,
                swappable: d.swappable,
            },
            Self::Listed => NodeInfo {
                kind: RoleKind::Loop,
                swappable: node
                    .publishes
                    .iter()
                    .any(|t| t.get_ref() == crate::actuation::LEARNER_COMMAND.name),
            },
        }
    }
}

/// Each node's role, resolved for the graph's world.
struct Resolved {
    nodes: Vec<Resolution>,
    clock_node: usize,
    world: Option<String>,
}

/// The world a clock node's role names: a built-in world simulation's, or a described
/// exec node's own role name.
fn clock_world(
    n: &NodeSpec,
    roles: &[RoleSpec],
    described: &BTreeMap<String, crate::exec::ExecDescription>,
) -> Option<String> {
    match n.role() {
        Some(r) => roles
            .iter()
            .find(|s| s.name == r && s.is_clock())
            .and_then(|s| s.world)
            .map(str::to_string),
        None => described.get(n.name()).map(|d| d.role.clone()),
    }
}

/// Finds the clock node (which names the world), then every node's role for that
/// world, and checks each node's params.
fn resolve_roles(
    file: &GraphFile,
    roles: &[RoleSpec],
    overrides: &Overrides,
    set_by: &HashMap<String, Vec<String>>,
    loc: &Locator,
) -> Result<Resolved, GraphError> {
    let is_clock = |n: &NodeSpec| match n.role() {
        Some(r) => roles.iter().any(|s| s.name == r && s.is_clock()),
        None => {
            n.describe
                && overrides
                    .described
                    .get(n.name())
                    .is_some_and(|d| d.kind == crate::role::RoleKind::Clock)
        }
    };
    let clocks: Vec<usize> = (0..file.nodes.len())
        .filter(|&i| is_clock(&file.nodes[i]))
        .collect();
    let clock_node = match clocks.as_slice() {
        [one] => *one,
        [] => return remote_clock(file, roles, overrides, set_by, loc),
        [first, second, ..] => {
            return Err(loc.at(
                file.nodes[*second].name.span(),
                format!("nodes[{second}].role"),
                format!("a graph has one clock node, but nodes[{first}] and nodes[{second}] both drive the clock"),
            ));
        }
    };
    if let Some(w) = &file.world {
        return Err(loc.at(
            w.span(),
            "world",
            "`world` is for a graph whose ticks come from another host; this graph's clock node names its world",
        ));
    }
    let world = clock_world(&file.nodes[clock_node], roles, &overrides.described);
    Ok(Resolved {
        nodes: resolve_all(file, roles, world.as_deref(), overrides, set_by, loc)?,
        clock_node,
        world,
    })
}

/// Every node's role for `world`.
fn resolve_all(
    file: &GraphFile,
    roles: &[RoleSpec],
    world: Option<&str>,
    overrides: &Overrides,
    set_by: &HashMap<String, Vec<String>>,
    loc: &Locator,
) -> Result<Vec<Resolution>, GraphError> {
    let each = |(i, node)| resolve_node(i, node, roles, world, overrides, set_by, loc);
    file.nodes.iter().enumerate().map(each).collect()
}

/// A graph without a clock node: a link node (a role that can stand in for the clock)
/// brings its ticks from another host, and the file names the world.
fn remote_clock(
    file: &GraphFile,
    roles: &[RoleSpec],
    overrides: &Overrides,
    set_by: &HashMap<String, Vec<String>>,
    loc: &Locator,
) -> Result<Resolved, GraphError> {
    let stands_in = |n: &NodeSpec| {
        n.role()
            .is_some_and(|r| roles.iter().any(|s| s.name == r && s.remote_clock))
    };
    let Some(clock_node) = file.nodes.iter().position(stands_in) else {
        return Err(loc.nowhere(
            "nodes",
            "the graph has no clock node; add a world simulation role (e.g. trailer-sim), or a zenoh-bridge that brings the ticks from another host",
        ));
    };
    let Some(world) = &file.world else {
        return Err(loc.nowhere(
            "world",
            "a graph whose ticks come from another host names its world: add `world = \"trailer\"` (the world of the host with the clock)",
        ));
    };
    let world = world.get_ref().clone();
    if !roles.iter().any(|r| r.world == Some(world.as_str())) {
        let mut known: Vec<&str> = roles.iter().filter_map(|r| r.world).collect();
        known.sort_unstable();
        known.dedup();
        return Err(loc.at(
            file.world.as_ref().map_or(0..0, |w| w.span()),
            "world",
            format!(
                "unknown world {world:?}; known worlds: {}",
                known.join(", ")
            ),
        ));
    }
    Ok(Resolved {
        nodes: resolve_all(file, roles, Some(&world), overrides, set_by, loc)?,
        clock_node,
        world: Some(world),
    })
}

fn resolve_exec(
    i: usize,
    node: &NodeSpec,
    exec: &Spanned<String>,
    overrides: &Overrides,
    loc: &Locator,
) -> Result<Resolution, GraphError> {
    let field = |f: &str| format!("nodes[{i}].{f}");
    if exec.get_ref().trim().is_empty() {
        return Err(loc.at(exec.span(), field("exec"), "`exec` is empty"));
    }
    if !node.describe {
        if node.params.is_some() || !node.remap.is_empty() {
            return Err(loc.at(
                node.name.span(),
                field("params"),
                "`params` and `remap` need a described node: set `describe = true` (an executable on reflex's node API), or pass `args`",
            ));
        }
        return Ok(Resolution::Listed);
    }
    if !node.publishes.is_empty() || !node.subscribes.is_empty() {
        return Err(loc.at(
            node.name.span(),
            field("publishes"),
            "a described node's ports are its own; `publishes`/`subscribes` are for exec nodes without `describe`",
        ));
    }
    let Some(d) = overrides.described.get(node.name()) else {
        return Err(loc.at(
            exec.span(),
            field("describe"),
            format!("node {:?} was not described (run it through `reflex launch` or `reflex check`, which ask the executable)", node.name()),
        ));
    };
    if let Some(e) = &d.params_error {
        let span = node.params.as_ref().map_or(node.name.span(), |p| p.span());
        return Err(loc.at(span, field("params"), e.clone()));
    }
    Ok(Resolution::Described(d.clone()))
}

fn resolve_node(
    i: usize,
    node: &NodeSpec,
    roles: &[RoleSpec],
    world: Option<&str>,
    overrides: &Overrides,
    set_by: &HashMap<String, Vec<String>>,
    loc: &Locator,
) -> Result<Resolution, GraphError> {
    let field = |f: &str| format!("nodes[{i}].{f}");
    let name = node.name();
    let role = match (&node.role, &node.exec) {
        (Some(_), Some(e)) => {
            return Err(loc.at(
                e.span(),
                field("exec"),
                "set either `role` or `exec`, not both",
            ));
        }
        (None, None) => {
            return Err(loc.at(
                node.name.span(),
                field("role"),
                format!("node {name:?} needs a `role` or an `exec`"),
            ));
        }
        (None, Some(exec)) => return resolve_exec(i, node, exec, overrides, loc),
        (Some(role), None) => role,
    };
    if node.describe {
        return Err(loc.at(
            role.span(),
            field("describe"),
            "`describe` is for `exec` nodes",
        ));
    }
    let Some(spec) = find_role(roles, role.get_ref(), world) else {
        let elsewhere: Vec<&str> = roles
            .iter()
            .filter(|r| r.name == role.get_ref())
            .filter_map(|r| r.world)
            .collect();
        let message = if elsewhere.is_empty() {
            let mut names: Vec<&str> = roles.iter().map(|r| r.name).collect();
            names.dedup();
            format!(
                "unknown role {:?}; roles: {}",
                role.get_ref(),
                names.join(", ")
            )
        } else {
            format!(
                "role {:?} has no variant for this graph's world ({}); it is there for: {}",
                role.get_ref(),
                world.unwrap_or("none"),
                elsewhere.join(", ")
            )
        };
        return Err(loc.at(role.span(), field("role"), message));
    };
    if !node.publishes.is_empty() || !node.subscribes.is_empty() {
        return Err(loc.at(
            node.name.span(),
            field("publishes"),
            "`publishes`/`subscribes` are only for `exec` nodes; a role's ports are its own (bind them with `remap`)",
        ));
    }
    if let Err(mut msg) = (spec.validate_params)(&node.params()) {
        if let Some(origins) = set_by.get(name) {
            msg = format!("{msg} (params set by {})", origins.join(", "));
        }
        let span = node
            .params
            .as_ref()
            .map(|p| p.span())
            .unwrap_or(node.name.span());
        return Err(loc.at(span, field("params"), msg));
    }
    Ok(Resolution::Role(*spec))
}

fn check_cpus(file: &GraphFile, cpus: &[usize], loc: &Locator) -> Result<(), GraphError> {
    for (i, node) in file.nodes.iter().enumerate() {
        let Some(cpu) = &node.cpu else { continue };
        if !cpus.contains(cpu.get_ref()) {
            let usable: Vec<String> = cpus.iter().map(usize::to_string).collect();
            return Err(loc.at(
                cpu.span(),
                format!("nodes[{i}].cpu"),
                format!(
                    "cpu {} is not one this machine lets reflex run on (cpus {}); \
                     `--no-pin` runs every node unpinned instead",
                    cpu.get_ref(),
                    usable.join(", ")
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actuation::{self, Actuation, Control};
    use crate::node::NodeError;
    use crate::ports::{Input, Output, PortSet};
    use crate::role::{ClockRole, Cx, LoopRole, Role, RoleError, RoleKind, Setup};
    use crate::samples::{SampleHeader, TrialResult};
    use crate::topic::Topic;
    use crate::topics;

    /// A world's command, as a world crate declares one.
    #[derive(Debug, Clone, Copy, Default, PartialEq, reflex_message::Message)]
    #[repr(C)]
    #[message(type_name = "reflex::RigCommand")]
    struct RigCommand {
        header: SampleHeader,
        speed: f64,
    }
    impl Actuation for RigCommand {
        const CONTROLS: &'static [Control] = &[Control {
            name: "speed",
            unit: "m/s",
            limit: 1.0,
        }];
        const DRIVE: usize = 0;
        fn get(&self, _: usize) -> f64 {
            self.speed
        }
        fn set(&mut self, _: usize, v: f64) {
            self.speed = v;
        }
    }
    type AppliedActuation = RigCommand;
    type ActuatorCommand = RigCommand;

    /// A world's state, as a world crate declares one.
    #[derive(Debug, Clone, Copy, Default, PartialEq, reflex_message::Message)]
    #[repr(C)]
    #[message(type_name = "reflex::TrailerState")]
    struct TrailerState {
        header: SampleHeader,
        goal_angle: f64,
    }
    const TRAILER_STATE: Topic<TrailerState> =
        Topic::new(topics::control_stream("trailer/state", 1));

    /// Params that take anything: the tests of overrides set arbitrary keys.
    #[derive(serde::Deserialize, schemars::JsonSchema)]
    struct AnyParams {
        #[serde(flatten)]
        _rest: BTreeMap<String, serde_json::Value>,
    }
    impl crate::role::Params for AnyParams {}

    struct Sim;
    impl Role for Sim {
        const NAME: &'static str = "sim";
        const SUMMARY: &'static str = "";
        type Params = AnyParams;
        type Ports = (
            Output<TrailerState>,
            Output<TrialResult>,
            Input<AppliedActuation>,
        );
        fn ports(p: &mut PortSet) -> Result<Self::Ports, NodeError> {
            Ok((
                p.output("state", TRAILER_STATE, "")?,
                p.output("trials", topics::WORLD_TRIALS, "")?,
                p.input("applied", actuation::applied(), "")?,
            ))
        }
        fn new(_: AnyParams, _: &mut Setup) -> Result<Self, RoleError> {
            Ok(Sim)
        }
    }
    impl ClockRole for Sim {
        type Actuation = AppliedActuation;
        fn actuation(p: &Self::Ports) -> &Input<AppliedActuation> {
            &p.2
        }
        fn start(&mut self) {}
        fn publish(&mut self, _: &mut Self::Ports, tick: u64) -> Result<u64, RoleError> {
            Ok(tick)
        }
        fn budget_spent(&self) -> bool {
            true
        }
        fn advance(&mut self, _: Option<&AppliedActuation>) {}
    }

    /// A loop role with the given ports, for the checks.
    macro_rules! loop_role {
        ($t:ident, $name:literal, $kind:expr, |$p:ident| $ports:expr, $ty:ty) => {
            struct $t;
            impl Role for $t {
                const NAME: &'static str = $name;
                const SUMMARY: &'static str = "";
                type Params = AnyParams;
                type Ports = $ty;
                fn ports($p: &mut PortSet) -> Result<Self::Ports, NodeError> {
                    Ok($ports)
                }
                fn new(_: AnyParams, _: &mut Setup) -> Result<Self, RoleError> {
                    Ok($t)
                }
            }
            impl LoopRole for $t {
                const KIND: RoleKind = $kind;
                fn on_wake(&mut self, _: &mut Self::Ports, _: &mut Cx) -> Result<(), RoleError> {
                    Ok(())
                }
            }
        };
    }
    loop_role!(
        Bridge,
        "bridge",
        RoleKind::Loop,
        |p| (
            p.input("command", actuation::approved(), "")?,
            p.output("applied", actuation::applied(), "")?
        ),
        (Input<ActuatorCommand>, Output<AppliedActuation>)
    );
    loop_role!(
        Supervisor,
        "supervisor",
        RoleKind::Loop,
        |p| (
            p.input("state", TRAILER_STATE, "")?,
            p.output("command", actuation::approved(), "")?
        ),
        (Input<TrailerState>, Output<ActuatorCommand>)
    );
    loop_role!(Rec, "rec", RoleKind::Background, |_p| (), ());

    fn roles() -> Vec<RoleSpec> {
        vec![
            RoleSpec::clock::<Sim>().for_world("w"),
            RoleSpec::of::<Bridge>(),
            RoleSpec::of::<Supervisor>().for_world("w"),
            RoleSpec::of::<Rec>(),
        ]
    }

    const GOOD: &str = r#"
name = "t"
[[nodes]]
name = "sim"
role = "sim"
[[nodes]]
name = "sup"
role = "supervisor"
[[nodes]]
name = "bridge"
role = "bridge"
"#;

    fn parse_str(text: &str) -> Result<Graph, GraphError> {
        parse("g.toml", text, &Overrides::default(), &roles(), &[0, 1])
    }

    #[test]
    fn good_graph_parses_with_defaults() {
        let g = parse_str(GOOD).unwrap();
        assert_eq!(g.mode(), ClockMode::Lockstep);
        assert_eq!(g.rate_hz(), DEFAULT_RATE_HZ);
        assert_eq!(g.clock_node, 0);
        assert_eq!(g.nodes().len(), 3);
    }

    #[test]
    fn realtime_priority_applies_to_loop_nodes_in_realtime_mode_only() {
        let lockstep = parse_str(GOOD).unwrap();
        assert_eq!(lockstep.realtime_priority(0), None);

        let realtime = Overrides {
            mode: Some(ClockMode::Realtime),
            prepend_nodes: vec![("recorder".into(), "rec".into())],
            ..Overrides::default()
        };
        let text = GOOD.replace("role = \"bridge\"", "role = \"bridge\"\npriority = 0");
        let g = parse("g.toml", &text, &realtime, &roles(), &[0, 1]).unwrap();
        let by_name = |name: &str| {
            let i = g.nodes().iter().position(|n| n.name() == name).unwrap();
            g.realtime_priority(i)
        };
        assert_eq!(by_name("sim"), Some(DEFAULT_REALTIME_PRIORITY));
        assert_eq!(by_name("sup"), Some(DEFAULT_REALTIME_PRIORITY));
        assert_eq!(by_name("bridge"), None, "priority = 0 opts out");
        assert_eq!(by_name("recorder"), None, "background roles stay normal");

        let text = GOOD.replace("name = \"t\"", "name = \"t\"\nrealtime_priority = 30");
        let g = parse("g.toml", &text, &realtime, &roles(), &[0, 1]).unwrap();
        assert_eq!(g.realtime_priority(1), Some(30));

        let e = parse_str(&GOOD.replace("name = \"t\"", "name = \"t\"\nrealtime_priority = 120"))
            .unwrap_err();
        assert_eq!(e.field, "realtime_priority");
        assert!(e.to_string().contains("1..=99"), "{e}");
        let e =
            parse_str(&GOOD.replace("role = \"sup", "priority = 100\nrole = \"sup")).unwrap_err();
        assert_eq!(e.field, "nodes[1].priority");
    }

    #[test]
    fn param_overrides_by_node_and_role() {
        let set = ParamOverride::parse_assignment("sim.units=6").unwrap();
        assert_eq!(set.value, toml::Value::Integer(6));
        let word = ParamOverride::parse_assignment("sim.start = pull-forward").unwrap();
        assert_eq!(word.key, "start");
        assert_eq!(word.value, toml::Value::String("pull-forward".into()));
        let by_role = ParamOverride {
            target: ParamTarget::Role("bridge".into()),
            key: "max_speed_mps".into(),
            value: toml::Value::Float(0.5),
            origin: "--test".into(),
        };
        let o = Overrides {
            params: vec![set, by_role],
            ..Overrides::default()
        };
        let g = parse("g.toml", GOOD, &o, &roles(), &[0, 1]).unwrap();
        assert_eq!(g.nodes()[0].params()["units"].as_integer(), Some(6));
        assert_eq!(g.nodes()[2].params()["max_speed_mps"].as_float(), Some(0.5));
        // The run directory's graph.toml carries them.
        assert!(g.to_toml().contains("units = 6"));

        for bad in ["sim", "sim=3", ".x=1", "sim.=1"] {
            let e = ParamOverride::parse_assignment(bad).unwrap_err();
            assert!(e.contains("node.key=value"), "{e}");
        }
        let o = Overrides {
            params: vec![ParamOverride::parse_assignment("nobody.x=1").unwrap()],
            ..Overrides::default()
        };
        let e = parse("g.toml", GOOD, &o, &roles(), &[0, 1])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--set nobody.x=1") && e.contains("sim, sup, bridge"),
            "{e}"
        );
    }

    #[test]
    fn a_set_reaches_the_launchers_own_node() {
        let o = Overrides {
            params: vec![ParamOverride::parse_assignment("recorder.every=3").unwrap()],
            prepend_nodes: vec![("recorder".into(), "rec".into())],
            ..Overrides::default()
        };
        let g = parse("g.toml", GOOD, &o, &roles(), &[0, 1]).unwrap();
        assert_eq!(g.nodes()[0].name(), "recorder");
        assert_eq!(g.nodes()[0].params()["every"].as_integer(), Some(3));
        // Without the recorder (--no-record) there is no such node.
        let o = Overrides {
            prepend_nodes: vec![],
            ..o
        };
        let e = parse("g.toml", GOOD, &o, &roles(), &[0, 1]).unwrap_err();
        assert!(e.to_string().contains("no node named \"recorder\""), "{e}");
    }

    #[test]
    fn overrides_apply() {
        let o = Overrides {
            mode: Some(ClockMode::Realtime),
            rate_hz: Some(1000.0),
            seed: Some(9),
            trials: Some(3),
            duration_s: None,
            params: vec![],
            prepend_nodes: vec![],
            ..Overrides::default()
        };
        let g = parse("g.toml", GOOD, &o, &roles(), &[0, 1]).unwrap();
        assert_eq!(
            (g.mode(), g.rate_hz(), g.seed(), g.trials()),
            (ClockMode::Realtime, 1000.0, 9, Some(3))
        );
        // The resolved file round-trips.
        let again = parse(
            "g.toml",
            &g.to_toml(),
            &Overrides::default(),
            &roles(),
            &[0, 1],
        )
        .unwrap();
        assert_eq!(again.trials(), Some(3));
    }

    #[test]
    fn unknown_key_names_line_and_key() {
        let e = parse_str(&GOOD.replace("role = \"bridge\"", "role = \"bridge\"\ncolour = 3"))
            .unwrap_err();
        assert_eq!(e.line, Some(12), "{e}");
        assert!(e.message.contains("colour"), "{e}");
    }

    #[test]
    fn duplicate_node_is_rejected() {
        let e = parse_str(&GOOD.replace("name = \"bridge\"", "name = \"sup\"")).unwrap_err();
        assert_eq!(e.field, "nodes[2].name");
        assert_eq!(e.line, Some(10));
        assert!(e.message.contains("duplicate"), "{e}");
    }

    #[test]
    fn missing_publisher_is_rejected() {
        let text = GOOD.replace("[[nodes]]\nname = \"bridge\"\nrole = \"bridge\"\n", "");
        let e = parse_str(&text).unwrap_err();
        assert!(e.message.contains("actuator/applied"), "{e}");
    }

    #[test]
    fn bad_rate_and_cpu_are_rejected() {
        let e =
            parse_str(&GOOD.replace("name = \"t\"", "name = \"t\"\nrate_hz = -5.0")).unwrap_err();
        assert_eq!(e.field, "rate_hz");
        assert_eq!(e.line, Some(3));
        let pinned = GOOD.replace("role = \"sim\"", "role = \"sim\"\ncpu = 7");
        let e = parse_str(&pinned).unwrap_err();
        assert_eq!(e.field, "nodes[0].cpu");
        assert!(e.to_string().starts_with("g.toml:6:"), "{e}");
        assert!(
            e.to_string().contains("`--no-pin`"),
            "the way out is named: {e}"
        );
        // `--no-pin` drops every pin, so the same file runs on this machine.
        let unpin = Overrides {
            unpin: true,
            ..Overrides::default()
        };
        let g = parse("g.toml", &pinned, &unpin, &roles(), &[0, 1]).unwrap();
        assert!(g.nodes().iter().all(|n| n.cpu.is_none()));
    }

    #[test]
    fn wait_strategies_follow_node_graph_and_mode_and_realtime_refuses_spinning() {
        let g = parse_str(GOOD).unwrap();
        assert_eq!(g.wait_strategy(0), WaitStrategy::Spin);
        let g = parse_str(&GOOD.replace("name = \"t\"", "name = \"t\"\nwait = \"futex\"")).unwrap();
        assert_eq!(g.wait_strategy(1), WaitStrategy::Futex);
        let g =
            parse_str(&GOOD.replace("role = \"bridge\"", "role = \"bridge\"\nwait = \"events\""))
                .unwrap();
        assert_eq!(
            (g.wait_strategy(1), g.wait_strategy(2)),
            (WaitStrategy::Spin, WaitStrategy::Events)
        );
        let realtime = Overrides {
            mode: Some(ClockMode::Realtime),
            ..Overrides::default()
        };
        let g = parse("g.toml", GOOD, &realtime, &roles(), &[0, 1]).unwrap();
        assert_eq!(g.wait_strategy(0), WaitStrategy::Events);
        // A lockstep file's own waits give way to `--mode realtime`.
        let futex = GOOD.replace("name = \"t\"", "name = \"t\"\nwait = \"futex\"");
        let g = parse("g.toml", &futex, &realtime, &roles(), &[0, 1]).unwrap();
        assert_eq!(g.wait_strategy(1), WaitStrategy::Events);
        let spinning = GOOD
            .replace("role = \"sup\"", "role = \"supervisor\"")
            .replace(
                "role = \"supervisor\"",
                "role = \"supervisor\"\nwait = \"spin\"",
            );
        // A realtime file that asks a node to spin is refused, naming the field.
        let realtime_file = format!("mode = \"realtime\"\n{spinning}");
        let e = parse_str(&realtime_file).unwrap_err();
        assert_eq!(e.field, "nodes[1].wait");
        assert!(e.message.contains("lockstep"), "{e}");
        // From a lockstep file, `--mode realtime` puts it on events.
        let g = parse("g.toml", &spinning, &realtime, &roles(), &[0, 1]).unwrap();
        assert_eq!(g.wait_strategy(1), WaitStrategy::Events);
        // `--wait` replaces every node's own.
        let all = Overrides {
            wait: Some(WaitStrategy::Futex),
            ..Overrides::default()
        };
        let g = parse("g.toml", &spinning, &all, &roles(), &[0, 1]).unwrap();
        assert_eq!(g.wait_strategy(1), WaitStrategy::Futex);
        let e = parse_str(&GOOD.replace("role = \"sim\"", "role = \"sim\"\nwait = \"busy\""))
            .unwrap_err();
        assert_eq!(e.field, "toml");
        assert!(e.message.contains("busy"), "{e}");
    }

    #[test]
    fn a_node_is_fed_from_its_own_core_when_it_and_its_publishers_share_one_cpu() {
        let pinned = |cpus: [usize; 3]| {
            let mut text = GOOD.to_string();
            for (role, cpu) in ["sim", "supervisor", "bridge"].iter().zip(cpus) {
                text = text.replace(
                    &format!("role = \"{role}\"\n"),
                    &format!("role = \"{role}\"\ncpu = {cpu}\n"),
                );
            }
            let g = parse_str(&text).unwrap();
            [0, 1, 2].map(|i| g.fed_from_own_core(i))
        };
        // Unpinned: nobody knows where its publishers run.
        let g = parse_str(GOOD).unwrap();
        assert_eq!([0, 1, 2].map(|i| g.fed_from_own_core(i)), [false; 3]);
        assert_eq!(pinned([0, 0, 0]), [true; 3]);
        // sim ← bridge (CPU 1), sup ← sim (CPU 0), bridge (CPU 1) ← sup (CPU 0).
        assert_eq!(pinned([0, 0, 1]), [false, true, false]);
        assert_eq!(pinned([1, 0, 1]), [true, false, false]);
    }

    #[test]
    fn futex_becomes_events_for_a_node_an_exec_node_feeds() {
        // GOOD with the bridge replaced by an exec node that publishes what it did.
        let text = GOOD
            .replace("name = \"t\"", "name = \"t\"\nwait = \"futex\"")
            .replace(
                "name = \"bridge\"\nrole = \"bridge\"",
                "name = \"driver\"\nexec = \"/bin/true\"\npublishes = [\"actuator/applied\"]",
            );
        let g = parse_str(&text).unwrap();
        // The sim's `applied` comes from the exec node, which may not ring doorbells.
        assert_eq!(g.wait_strategy(0), WaitStrategy::Events);
        assert_eq!(g.wait_strategy(1), WaitStrategy::Futex);
    }

    #[test]
    fn unknown_role_lists_the_known_ones() {
        let e = parse_str(&GOOD.replace("role = \"bridge\"", "role = \"brige\"")).unwrap_err();
        assert!(
            e.message.contains("brige") && e.message.contains("bridge"),
            "{e}"
        );
    }

    #[test]
    fn ports_bind_to_their_defaults_and_remap_is_checked() {
        let g = parse_str(GOOD).unwrap();
        assert_eq!(g.world.as_deref(), Some("w"));
        assert_eq!(g.role_of(1).unwrap().name, "supervisor");
        // An unknown port is named, with the ports there are.
        let e = parse_str(&GOOD.replace(
            "role = \"supervisor\"",
            "role = \"supervisor\"\nremap = { sate = \"trailer/state\" }",
        ))
        .unwrap_err();
        assert_eq!(e.field, "nodes[1].remap.sate");
        assert_eq!(e.line, Some(9), "{e}");
        assert!(
            e.message.contains("no port \"sate\"")
                && e.message.contains("state (input, reflex::TrailerState"),
            "{e}"
        );
        // A port bound to a topic of another type.
        let e = parse_str(&GOOD.replace(
            "role = \"supervisor\"",
            "role = \"supervisor\"\nremap = { state = \"actuator/applied\" }",
        ))
        .unwrap_err();
        assert_eq!(e.field, "nodes[1].remap.state");
        assert!(
            e.message.contains("reflex::TrailerState") && e.message.contains("reflex::RigCommand"),
            "{e}"
        );
        // A new topic name is fine once someone publishes it.
        let e = parse_str(&GOOD.replace(
            "role = \"supervisor\"",
            "role = \"supervisor\"\nremap = { state = \"rig/state\" }",
        ))
        .unwrap_err();
        assert!(
            e.message.contains("rig/state") && e.message.contains("no node"),
            "{e}"
        );
        let both = GOOD
            .replace(
                "role = \"supervisor\"",
                "role = \"supervisor\"\nremap = { state = \"rig/state\" }",
            )
            .replace(
                "role = \"sim\"",
                "role = \"sim\"\nremap = { state = \"rig/state\" }",
            );
        parse_str(&both).unwrap();
    }

    #[test]
    fn a_world_variant_is_found_only_for_its_world() {
        let mut only_other = roles();
        only_other[2] = only_other[2].for_world("elsewhere");
        let e = parse("g.toml", GOOD, &Overrides::default(), &only_other, &[0, 1]).unwrap_err();
        assert!(
            e.message.contains("no variant for this graph's world (w)")
                && e.message.contains("elsewhere"),
            "{e}"
        );
    }

    #[test]
    fn source_resolution() {
        let builtins = [("trailer", "name = \"trailer\"")];
        assert!(matches!(
            resolve_source("trailer", &builtins),
            Ok(GraphSource::Builtin("trailer", _))
        ));
        assert!(
            resolve_source("nope", &builtins)
                .unwrap_err()
                .contains("trailer")
        );
        assert!(
            resolve_source("./missing.toml", &builtins)
                .unwrap_err()
                .contains("does not exist")
        );
    }
}
