//! `reflex ps`: the launcher's process table, served over iceoryx2 request-response
//! (`reflex/<domain>/graph/ps`) like the hot-swap control service.

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;

use crate::swap::SwapError;

/// The service's name under the domain.
pub const PS_SERVICE: &str = "graph/ps";

/// Most processes one reply lists (the nodes plus a swap's incoming learner).
pub const PS_MAX_ENTRIES: usize = 17;

/// One process on the wire.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("reflex::PsEntry")]
pub struct PsEntry {
    /// Node name, NUL-padded.
    pub name: [u8; 64],
    /// Role, or `exec`, NUL-padded.
    pub role: [u8; 32],
    /// Process id (0 when not running).
    pub pid: u32,
    /// Incarnation.
    pub incarnation: u32,
    /// Restarts so far.
    pub restarts: u32,
    /// A [`ProcessState`] code.
    pub state: u32,
    /// Ticks handled, as of the node's last heartbeat (about once a second).
    pub ticks_processed: u64,
    /// 1 for a learner whose commands the supervisor follows, 0 otherwise.
    pub active_learner: u32,
    /// Reserved; always 0.
    pub reserved: u32,
}

/// What a listed process is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ProcessState {
    /// Started, not ready yet.
    Starting = 1,
    /// Ready and running.
    Running = 2,
    /// Waiting for its restart.
    Restarting = 3,
    /// Ended.
    Exited = 4,
    /// The incoming side of a hot-swap, in shadow mode.
    Shadow = 5,
}

impl ProcessState {
    /// The name `reflex ps` prints.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Starting => "starting",
            Self::Running => "running",
            Self::Restarting => "restarting",
            Self::Exited => "exited",
            Self::Shadow => "shadow",
        }
    }

    fn from_code(code: u32) -> Option<Self> {
        [
            Self::Starting,
            Self::Running,
            Self::Restarting,
            Self::Exited,
            Self::Shadow,
        ]
        .into_iter()
        .find(|s| *s as u32 == code)
    }
}

/// The reply: `count` entries.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("reflex::PsReply")]
pub struct PsReply {
    /// Entries in use.
    pub count: u32,
    /// Reserved; always 0.
    pub reserved: u32,
    /// The processes, in start order.
    pub entries: [PsEntry; PS_MAX_ENTRIES],
    /// The run directory, absolute, NUL-padded: tools find the run's topic table
    /// (`topics.json`) there.
    pub run_dir: [u8; 512],
}

/// A running graph as its launcher describes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PsTable {
    /// The processes, in start order.
    pub processes: Vec<ProcessView>,
    /// The run directory.
    pub run_dir: std::path::PathBuf,
}

/// One process, decoded.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ProcessView {
    /// Node name.
    pub name: String,
    /// Role, or `exec`.
    pub role: String,
    /// Process id.
    pub pid: u32,
    /// Incarnation.
    pub incarnation: u32,
    /// Restarts so far.
    pub restarts: u32,
    /// `starting`, `running`, `restarting`, `exited` or `shadow`.
    pub state: String,
    /// Ticks handled as of the last heartbeat.
    pub ticks_processed: u64,
    /// Whether the supervisor follows this learner.
    pub active_learner: bool,
}

fn put(buf: &mut [u8], text: &str) {
    let mut end = text.len().min(buf.len());
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    buf.fill(0);
    buf[..end].copy_from_slice(&text.as_bytes()[..end]);
}

fn get(buf: &[u8]) -> String {
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).into_owned()
}

impl ProcessView {
    fn encode(&self) -> PsEntry {
        let mut e = PsEntry {
            name: [0; 64],
            role: [0; 32],
            pid: self.pid,
            incarnation: self.incarnation,
            restarts: self.restarts,
            state: [
                ProcessState::Starting,
                ProcessState::Running,
                ProcessState::Restarting,
                ProcessState::Exited,
                ProcessState::Shadow,
            ]
            .into_iter()
            .find(|s| s.as_str() == self.state)
            .unwrap_or(ProcessState::Exited) as u32,
            ticks_processed: self.ticks_processed,
            active_learner: u32::from(self.active_learner),
            reserved: 0,
        };
        put(&mut e.name, &self.name);
        put(&mut e.role, &self.role);
        e
    }

    fn decode(e: &PsEntry) -> Self {
        Self {
            name: get(&e.name),
            role: get(&e.role),
            pid: e.pid,
            incarnation: e.incarnation,
            restarts: e.restarts,
            state: ProcessState::from_code(e.state)
                .map_or("unknown", ProcessState::as_str)
                .to_string(),
            ticks_processed: e.ticks_processed,
            active_learner: e.active_learner != 0,
        }
    }
}

fn encode_reply(views: &[ProcessView], run_dir: &std::path::Path) -> PsReply {
    let empty = ProcessView {
        name: String::new(),
        role: String::new(),
        pid: 0,
        incarnation: 0,
        restarts: 0,
        state: String::new(),
        ticks_processed: 0,
        active_learner: false,
    }
    .encode();
    let mut r = PsReply {
        count: views.len().min(PS_MAX_ENTRIES) as u32,
        reserved: 0,
        entries: [empty; PS_MAX_ENTRIES],
        run_dir: [0; 512],
    };
    put(&mut r.run_dir, &run_dir.display().to_string());
    for (slot, v) in r.entries.iter_mut().zip(views) {
        *slot = v.encode();
    }
    r
}

type PsService = iceoryx2::service::port_factory::request_response::PortFactory<
    ipc::Service,
    u32,
    (),
    PsReply,
    (),
>;

fn open_service(
    node: &Node<ipc::Service>,
    domain: &str,
    create: bool,
) -> Result<PsService, SwapError> {
    let full = crate::topic::service_name(domain, PS_SERVICE);
    let err = |reason: String| SwapError::Ipc {
        service: full.clone(),
        reason,
    };
    let name = ServiceName::new(&full).map_err(|e| err(format!("{e:?}")))?;
    let builder = node
        .service_builder(&name)
        .request_response::<u32, PsReply>()
        .max_servers(1)
        .max_clients(8)
        .max_nodes(16);
    if create {
        builder
            .create()
            .map_err(|e| err(format!("cannot create: {e:?}")))
    } else {
        builder
            .open()
            .map_err(|_| SwapError::NoGraph(domain.to_string()))
    }
}

/// The launcher's end.
pub struct PsServer {
    run_dir: std::path::PathBuf,
    _service: PsService,
    server: iceoryx2::port::server::Server<ipc::Service, u32, (), PsReply, ()>,
}

impl core::fmt::Debug for PsServer {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("PsServer").finish()
    }
}

impl PsServer {
    /// Creates the service for `domain`.
    pub fn create(
        node: &Node<ipc::Service>,
        domain: &str,
        run_dir: &std::path::Path,
    ) -> Result<Self, SwapError> {
        let service = open_service(node, domain, true)?;
        let server = service
            .server_builder()
            .create()
            .map_err(|e| SwapError::Ipc {
                service: crate::topic::service_name(domain, PS_SERVICE),
                reason: format!("server: {e:?}"),
            })?;
        Ok(Self {
            run_dir: std::path::absolute(run_dir).unwrap_or_else(|_| run_dir.to_path_buf()),
            _service: service,
            server,
        })
    }

    /// Answers every waiting request with `table()`.
    pub fn answer(&self, table: impl Fn() -> Vec<ProcessView>) {
        while let Ok(Some(request)) = self.server.receive() {
            let _ = request.send_copy(encode_reply(&table(), &self.run_dir));
        }
    }
}

/// Asks the launcher serving `domain` for its process table.
pub fn request(domain: &str, timeout: Duration) -> Result<Vec<ProcessView>, SwapError> {
    request_table(domain, timeout).map(|t| t.processes)
}

/// Asks the launcher serving `domain` for its process table and run directory.
pub fn request_table(domain: &str, timeout: Duration) -> Result<PsTable, SwapError> {
    let ipc = |reason: String| SwapError::Ipc {
        service: crate::topic::service_name(domain, PS_SERVICE),
        reason,
    };
    let node = crate::node::create_ipc_node(&format!("{domain}/ps-client"))
        .map_err(|e| ipc(e.to_string()))?;
    let service = open_service(&node, domain, false)?;
    let client = service
        .client_builder()
        .create()
        .map_err(|e| ipc(format!("client: {e:?}")))?;
    let pending = client
        .send_copy(0)
        .map_err(|e| ipc(format!("send: {e:?}")))?;
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(r) = pending
            .receive()
            .map_err(|e| ipc(format!("receive: {e:?}")))?
        {
            let n = (r.count as usize).min(PS_MAX_ENTRIES);
            return Ok(PsTable {
                processes: r.entries[..n].iter().map(ProcessView::decode).collect(),
                run_dir: get(&r.run_dir).into(),
            });
        }
        if Instant::now() >= deadline {
            return Err(SwapError::Timeout {
                domain: domain.to_string(),
                waited: timeout,
            });
        }
        // The launcher answers within its loop period (50 ms); no wake-up for responses.
        std::thread::sleep(Duration::from_millis(2));
    }
}
