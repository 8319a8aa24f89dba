//! Futex doorbells: how a node with `wait = "futex"` sleeps until a sample is published
//! for it, at the cost of one futex wake-up instead of an iceoryx2 event.
//!
//! The launcher makes one shared-memory page per run (a memfd every node inherits,
//! [`DOORBELLS_ENV`]) holding one bell per node: a counter and a count of sleepers. A
//! publisher in a graph process rings, after each send, the bells of the nodes the graph
//! says subscribe to its topic ([`install`] works that out once per process): an atomic
//! increment, and `FUTEX_WAKE` only if the node sleeps. A waiting node reads its bell,
//! looks at its queues, and sleeps in `FUTEX_WAIT` on the value it read, so a ring between
//! the look and the sleep ends the sleep at once.
//!
//! The same page holds one turn slot per CPU ([`CoreTurns`]): the node that last began a
//! spinning yield there. A spinning node learns from it that a peer on its core had a
//! turn while it yielded, and its sample is still not there: it is ahead of its place in
//! the core's yield rotation and sleeps on its bell, whose ring puts it right behind its
//! publisher ([`crate::wait::Spun::OutOfTurn`]).
//!
//! Its first line also says when the lockstep clock last held the loop for the recorder
//! ([`ClockHold`]), so that a watchdog can tell a held loop from a dead peer.
//!
//! A waiting node's looks read its bell first ([`QueueLooks`]): rung, a sample may wait
//! (its ring came after its send); quiet, none came from a publisher that rings, and
//! iceoryx2 need not be asked.
//!
//! Publishers outside the graph's processes (a `reflex replay` into a running graph,
//! `reflex estop`, a tool of one's own) and `exec` nodes in other languages do not ring.
//! So a futex wait never sleeps longer than [`POLL`]; a look still asks the queues
//! themselves once [`QUEUE_LOOK_EVERY`] has passed since it last did, and after
//! [`UNANNOUNCED_IN_A_ROW`] samples found that way in a row, every look does; a node with an `exec` publisher among its
//! feeders asks on every look from the start, and waits on events instead of `futex`
//! ([`crate::graph::Graph::wait_strategy`]).

use std::collections::BTreeMap;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crate::graph::Graph;
use crate::wait::{
    CoreTurns, SPIN_FOR, Spun, look_now, spin_in_turn_since, spin_pays, termination_requested,
};

/// Environment variable carrying the doorbell memfd's descriptor number to the nodes.
pub const DOORBELLS_ENV: &str = "REFLEX_DOORBELLS_FD";

/// The longest a futex wait sleeps before it looks at the queues again: the latency of a
/// sample from a publisher that does not ring, and how often a stop is looked for.
pub const POLL: Duration = Duration::from_millis(1);

/// How long a node whose bell stays quiet goes without asking its queues all the same:
/// what a sample from a publisher that does not ring waits at most in a spin (plus a
/// yield), until the node learns to ask on every look ([`QueueLooks`]); asleep on the
/// bell, up to [`POLL`] more.
pub const QUEUE_LOOK_EVERY: Duration = Duration::from_micros(250);

/// What a waiting node's looks need to know: whether a publisher rang its bell since the
/// last look. A ring follows its sample's send, so a rung bell means a sample may wait
/// (or was read already), and a quiet one that none came from a publisher that rings.
/// Asking iceoryx2 instead costs an update of each input's connections and a walk of its
/// slots, once a wait at least (about 3 % of the trailer loop's core with the clock's
/// first empty read).
///
/// Publishers that do not ring (module docs), and samples a role left unread, are found
/// by a look at the queues once [`QUEUE_LOOK_EVERY`] has passed since the last;
/// [`UNANNOUNCED_IN_A_ROW`] such finds in a row make every later look ask the queues, as
/// without bells. One alone does not: a ring can still be on its way (its publisher
/// preempted between the send and the ring), and a stray publisher (an e-stop from the
/// command line) costs only its own samples the wait.
#[derive(Debug)]
pub(crate) struct QueueLooks {
    /// The bell, while it is trusted to announce every sample.
    bell: core::cell::Cell<Option<&'static Bell>>,
    seen: core::cell::Cell<u32>,
    next_full: core::cell::Cell<Instant>,
    /// Looks at the queues behind a quiet bell in a row that found a sample.
    unannounced: core::cell::Cell<u32>,
}

/// Samples found behind a quiet bell, one look after another, after which a node stops
/// trusting its bell ([`QueueLooks`]).
pub const UNANNOUNCED_IN_A_ROW: u32 = 2;

impl QueueLooks {
    /// Node `node`'s looks; the first counts as rung. `announced`: every publisher of its
    /// inputs rings it ([`Graph::announced_by_its_bell`]).
    pub(crate) fn new(node: u32, announced: bool) -> Self {
        Self::on(
            ROUTE
                .get()
                .filter(|_| announced)
                .and_then(|r| r.bells.bell(node)),
        )
    }

    fn on(bell: Option<&'static Bell>) -> Self {
        let rung = bell.map_or(0, |b| b.rung.load(Ordering::SeqCst));
        Self {
            bell: core::cell::Cell::new(bell),
            seen: core::cell::Cell::new(rung.wrapping_sub(1)),
            next_full: core::cell::Cell::new(Instant::now()),
            unannounced: core::cell::Cell::new(0),
        }
    }

    /// Whether the bell rang since the last look (`None`: no bell, or not trusted), which
    /// this look takes in.
    fn rang(&self) -> Option<bool> {
        let rung = self.bell.get()?.rung.load(Ordering::SeqCst);
        Some(self.seen.replace(rung) != rung)
    }

    /// Whether the bell says nothing came since the last look (false without a bell).
    pub(crate) fn quiet(&self) -> bool {
        self.rang() == Some(false)
    }

    /// A wait's look: rung, or the queues say so (`pending`) when they are asked.
    pub(crate) fn ready(&self, pending: impl FnOnce() -> bool) -> bool {
        match self.rang() {
            Some(true) => true,
            Some(false) => {
                let now = crate::wait::looked_at();
                if now < self.next_full.get() {
                    return false;
                }
                self.next_full.set(now + QUEUE_LOOK_EVERY);
                let found = pending();
                let in_a_row = if found { self.unannounced.get() + 1 } else { 0 };
                self.unannounced.set(in_a_row);
                if in_a_row >= UNANNOUNCED_IN_A_ROW {
                    // A publisher that does not ring (a swapped-in `exec` learner), or
                    // samples left unread: the bell cannot be trusted any more.
                    self.bell.set(None);
                    UNTRUSTED.fetch_add(1, Ordering::Relaxed);
                }
                found
            }
            None => pending(),
        }
    }
}

/// This process's doorbell sleeps, and those that ended with the bell rung.
static SLEEPS: AtomicU64 = AtomicU64::new(0);
static RUNG: AtomicU64 = AtomicU64::new(0);
/// Looks in this process that stopped trusting their bell ([`QueueLooks`]).
static UNTRUSTED: AtomicU64 = AtomicU64::new(0);

/// Adds `doorbell_sleeps` and `doorbell_rung` (sleeps that ended with the bell rung rather
/// than by the [`POLL`] timeout) to a node's counters, if it slept on its bell, and
/// `doorbell_untrusted` if a look found a sample its bell had not announced.
pub fn record(counters: &mut BTreeMap<String, u64>) {
    let sleeps = SLEEPS.load(Ordering::Relaxed);
    if sleeps > 0 {
        counters.insert("doorbell_sleeps".into(), sleeps);
        counters.insert("doorbell_rung".into(), RUNG.load(Ordering::Relaxed));
    }
    let untrusted = UNTRUSTED.load(Ordering::Relaxed);
    if untrusted > 0 {
        counters.insert("doorbell_untrusted".into(), untrusted);
    }
}

/// One node's bell, alone on its cache line so that ringing one never slows another.
#[derive(Debug)]
#[repr(C, align(64))]
struct Bell {
    rung: AtomicU32,
    sleepers: AtomicU32,
}

/// The page's first line: how many bells and turn slots follow, and the lockstep clock's
/// holds for the recorder ([`ClockHold`]).
#[repr(C, align(64))]
struct Layout {
    bells: AtomicU32,
    cpus: AtomicU32,
    /// `CLOCK_MONOTONIC` ns at which the clock was last seen holding (0: never).
    clock_held_ns: AtomicU64,
}

/// One CPU's turn slot: 1 + the index of the node that last began a spinning yield on it
/// (0: none yet). Alone on its line: every yield on that CPU writes it.
#[repr(C, align(64))]
struct Turn {
    node: AtomicU32,
}

const LINE: usize = 64;
const _: () = assert!(size_of::<Bell>() == LINE && size_of::<Layout>() == LINE);
const _: () = assert!(size_of::<Turn>() == LINE);

/// The shared page of bells, one per node index, and of turn slots, one per CPU.
#[derive(Debug)]
pub struct Doorbells {
    base: *const u8,
    /// Lines mapped.
    lines: usize,
    bells: usize,
    cpus: usize,
    /// The memfd, kept open by the launcher for the children it starts.
    fd: OwnedFd,
}

// SAFETY: the mapping is only ever accessed through atomics.
unsafe impl Send for Doorbells {}
// SAFETY: as above.
unsafe impl Sync for Doorbells {}

fn map(fd: &OwnedFd, lines: usize) -> std::io::Result<*const u8> {
    // SAFETY: a shared mapping of the whole memfd, checked for failure; it is unmapped
    // in Drop and only accessed as aligned 64-byte lines of atomics.
    let ptr = unsafe {
        libc::mmap(
            core::ptr::null_mut(),
            lines * LINE,
            libc::PROT_READ | libc::PROT_WRITE,
            libc::MAP_SHARED,
            fd.as_raw_fd(),
            0,
        )
    };
    if ptr == libc::MAP_FAILED {
        return Err(std::io::Error::last_os_error());
    }
    Ok(ptr.cast())
}

/// The CPUs the kernel may ever run this machine's tasks on (configured, not only online).
fn possible_cpus() -> usize {
    // SAFETY: sysconf has no preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_CONF) };
    usize::try_from(n).unwrap_or(1).max(1)
}

impl Doorbells {
    /// Makes the bells of a graph of `nodes` nodes (the launcher). The memfd is inherited
    /// by every child: pass [`Doorbells::env_value`] in [`DOORBELLS_ENV`].
    pub fn create(nodes: usize) -> std::io::Result<Self> {
        let (bells, cpus) = (nodes.max(1), possible_cpus());
        // SAFETY: a plain memfd_create; without MFD_CLOEXEC, so children inherit it.
        let raw = unsafe { libc::memfd_create(c"reflex-doorbells".as_ptr(), 0) };
        if raw < 0 {
            return Err(std::io::Error::last_os_error());
        }
        // SAFETY: a descriptor just returned to us, owned from here on.
        let fd = unsafe { OwnedFd::from_raw_fd(raw) };
        let lines = 1 + bells + cpus;
        // SAFETY: sizing the memfd we own; zero-filled by the kernel.
        if unsafe { libc::ftruncate(fd.as_raw_fd(), (lines * LINE) as libc::off_t) } < 0 {
            return Err(std::io::Error::last_os_error());
        }
        let base = map(&fd, lines)?;
        let made = Self {
            base,
            lines,
            bells,
            cpus,
            fd,
        };
        made.layout().bells.store(bells as u32, Ordering::SeqCst);
        made.layout().cpus.store(cpus as u32, Ordering::SeqCst);
        Ok(made)
    }

    /// The value of [`DOORBELLS_ENV`] for the children: the descriptor number.
    pub fn env_value(&self) -> String {
        self.fd.as_raw_fd().to_string()
    }

    /// The bells the launcher passed down, if it did and they can be mapped.
    fn from_env() -> Option<Self> {
        let raw: i32 = std::env::var(DOORBELLS_ENV).ok()?.parse().ok()?;
        // Only the launcher's memfd: a descriptor number inherited further down (a child
        // of a node) may name another file by now.
        let target = std::fs::read_link(format!("/proc/self/fd/{raw}")).ok()?;
        if !target
            .to_string_lossy()
            .starts_with("/memfd:reflex-doorbells")
        {
            return None;
        }
        // SAFETY: fstat on a descriptor number; a bad one fails and is refused.
        let mut st: libc::stat = unsafe { core::mem::zeroed() };
        if unsafe { libc::fstat(raw, &mut st) } < 0 {
            return None;
        }
        let lines = st.st_size as usize / LINE;
        if lines == 0 {
            return None;
        }
        // SAFETY: the launcher's memfd, inherited; this process owns its copy of it.
        let fd = unsafe { OwnedFd::from_raw_fd(raw) };
        let base = map(&fd, lines).ok()?;
        let mut found = Self {
            base,
            lines,
            bells: 0,
            cpus: 0,
            fd,
        };
        let (bells, cpus) = (
            found.layout().bells.load(Ordering::SeqCst) as usize,
            found.layout().cpus.load(Ordering::SeqCst) as usize,
        );
        // A page that does not hold what its first line says is not used at all.
        (1 + bells + cpus <= lines).then(|| {
            (found.bells, found.cpus) = (bells, cpus);
            found
        })
    }

    fn layout(&self) -> &Layout {
        // SAFETY: the first line of the mapping, which lives as long as self.
        unsafe { &*self.base.cast::<Layout>() }
    }

    fn bell(&self, node: u32) -> Option<&Bell> {
        let i = node as usize;
        // SAFETY: in bounds (line 1 + i of the mapping), which lives as long as self.
        (i < self.bells).then(|| unsafe { &*self.base.add((1 + i) * LINE).cast::<Bell>() })
    }

    fn turn(&self, cpu: usize) -> Option<&Turn> {
        // SAFETY: in bounds (after the bells), inside the mapping that lives as long as self.
        (cpu < self.cpus)
            .then(|| unsafe { &*self.base.add((1 + self.bells + cpu) * LINE).cast::<Turn>() })
    }

    /// Node `node`'s view of the turn slots.
    pub fn turns(&self, node: u32) -> NodeTurns<'_> {
        NodeTurns { bells: self, node }
    }

    /// Rings node `node`'s bell: wakes it if it sleeps on it.
    pub fn ring(&self, node: u32) {
        let Some(b) = self.bell(node) else { return };
        b.rung.fetch_add(1, Ordering::SeqCst);
        // SeqCst on both sides: either the sleeper's count is seen here, or the sleeper's
        // futex_wait sees the new value and does not sleep.
        if b.sleepers.load(Ordering::SeqCst) > 0 {
            futex(&b.rung, libc::FUTEX_WAKE, i32::MAX as u32, None);
        }
    }

    /// Waits on node `node`'s bell until `ready`, `deadline` or a termination request.
    pub fn wait(
        &self,
        node: u32,
        mut ready: impl FnMut() -> bool,
        deadline: Option<Instant>,
    ) -> Spun {
        let Some(b) = self.bell(node) else {
            return poll(ready, deadline);
        };
        loop {
            let seen = b.rung.load(Ordering::SeqCst);
            let sleep = match look(&mut ready, deadline) {
                Ok(sleep) => sleep,
                Err(end) => return end,
            };
            b.sleepers.fetch_add(1, Ordering::SeqCst);
            futex(&b.rung, libc::FUTEX_WAIT, seen, Some(sleep));
            b.sleepers.fetch_sub(1, Ordering::SeqCst);
            SLEEPS.fetch_add(1, Ordering::Relaxed);
            if b.rung.load(Ordering::SeqCst) != seen {
                RUNG.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// One node's use of the turn slots ([`CoreTurns`]).
#[derive(Debug, Clone, Copy)]
pub struct NodeTurns<'a> {
    bells: &'a Doorbells,
    node: u32,
}

fn current_cpu() -> Option<usize> {
    // SAFETY: no preconditions; glibc answers from rseq or the vDSO, without a system call.
    usize::try_from(unsafe { libc::sched_getcpu() }).ok()
}

impl CoreTurns for NodeTurns<'_> {
    fn claim(&self) -> Option<usize> {
        let cpu = current_cpu()?;
        self.bells
            .turn(cpu)?
            .node
            .store(self.node + 1, Ordering::Relaxed);
        Some(cpu)
    }

    fn taken(&self, cpu: usize) -> bool {
        // Moved to another CPU: whoever ran on this one says nothing about the order there.
        current_cpu() == Some(cpu)
            && self
                .bells
                .turn(cpu)
                .is_some_and(|t| t.node.load(Ordering::Relaxed) != self.node + 1)
    }
}

impl Drop for Doorbells {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `map`, no longer referenced.
        unsafe { libc::munmap(self.base as *mut libc::c_void, self.lines * LINE) };
    }
}

fn futex(word: &AtomicU32, op: libc::c_int, value: u32, timeout: Option<Duration>) {
    let ts = timeout.map(|t| libc::timespec {
        tv_sec: t.as_secs() as libc::time_t,
        tv_nsec: t.subsec_nanos() as libc::c_long,
    });
    let tsp = ts
        .as_ref()
        .map_or(core::ptr::null(), |t| t as *const libc::timespec);
    // SAFETY: FUTEX_WAIT/FUTEX_WAKE on an aligned u32 in a live shared mapping (not
    // FUTEX_PRIVATE: the waiters are in other processes); a relative timeout or none.
    // EAGAIN, EINTR and ETIMEDOUT all mean "look again", which the caller does.
    unsafe {
        libc::syscall(libc::SYS_futex, word.as_ptr(), op, value, tsp);
    }
}

/// This process's doorbells and, per topic, the nodes to ring when it publishes.
#[derive(Debug)]
pub struct DoorbellRoute {
    bells: Doorbells,
    subscribers: BTreeMap<String, Vec<u32>>,
    /// The nodes whose spins watch their core's turn slot
    /// ([`Graph::fed_from_own_core`]).
    turn_takers: Vec<u32>,
}

static ROUTE: OnceLock<DoorbellRoute> = OnceLock::new();

/// Sets up this node process's doorbells from the launcher's memfd and the graph's topic
/// table. Without them (a node started by hand) publishers ring nobody, futex waits fall
/// back to polling every [`POLL`], and a clock's holds go unmarked ([`ClockHold`]).
/// Returns whether there are bells.
pub fn install(graph: &Graph) -> bool {
    let Some(bells) = Doorbells::from_env() else {
        return false;
    };
    let index: BTreeMap<&str, u32> = graph
        .nodes()
        .iter()
        .enumerate()
        .map(|(i, n)| (n.name(), i as u32))
        .collect();
    let subscribers = graph
        .topics()
        .iter()
        .map(|t| {
            let nodes = t
                .subscribers
                .iter()
                .filter_map(|s| index.get(s.as_str()).copied())
                // The recorder polls on its own timer: ringing it would wake it per sample.
                .filter(|&i| graph.rung(i as usize))
                .collect();
            (t.name.clone(), nodes)
        })
        .collect();
    let turn_takers = (0..graph.nodes().len())
        .filter(|&i| graph.fed_from_own_core(i))
        .map(|i| i as u32)
        .collect();
    let _ = ROUTE.set(DoorbellRoute {
        bells,
        subscribers,
        turn_takers,
    });
    true
}

/// The bells a publisher on `topic` (relative name) rings, if any.
pub(crate) fn ringer(topic: &str) -> Option<Ringer> {
    let route = ROUTE.get()?;
    let nodes = route.subscribers.get(topic)?.clone();
    (!nodes.is_empty()).then_some(Ringer { route, nodes })
}

/// A publisher's bells to ring.
#[derive(Debug)]
pub(crate) struct Ringer {
    route: &'static DoorbellRoute,
    nodes: Vec<u32>,
}

impl Ringer {
    /// Rings every subscriber's bell.
    pub(crate) fn ring(&self) {
        for &n in &self.nodes {
            self.route.bells.ring(n);
        }
    }
}

/// A lockstep clock's hold for the recorder, marked on the run's page while it lasts: no
/// sample moves in the loop meanwhile, and a watchdog that measures silence in wall time
/// must not count it ([`clock_last_held_ns`]). The mark is a time, refreshed while the
/// hold lasts, so a holder that dies stops holding within one refresh.
#[derive(Debug)]
#[must_use = "the hold is marked only while the value lives"]
pub struct ClockHold(&'static DoorbellRoute);

impl ClockHold {
    /// Marks a hold as begun. `None` without the page.
    pub fn begin() -> Option<Self> {
        let hold = Self(ROUTE.get()?);
        hold.refresh();
        Some(hold)
    }

    /// Marks the hold as lasting now; its holder calls this at least every few tens of
    /// milliseconds (the clock: every wait slice).
    pub fn refresh(&self) {
        let now = crate::clock::monotonic_ns();
        self.0
            .bells
            .layout()
            .clock_held_ns
            .fetch_max(now, Ordering::SeqCst);
    }
}

impl Drop for ClockHold {
    fn drop(&mut self) {
        self.refresh();
    }
}

/// `CLOCK_MONOTONIC` ns at which the clock was last seen holding the loop for the recorder
/// (0: never); `None` without the page.
pub fn clock_last_held_ns() -> Option<u64> {
    Some(
        ROUTE
            .get()?
            .bells
            .layout()
            .clock_held_ns
            .load(Ordering::SeqCst),
    )
}

/// Waits on this process's bell for node `node` (see [`Doorbells::wait`]); polls every
/// [`POLL`] where there are no bells.
pub(crate) fn wait(node: u32, ready: impl FnMut() -> bool, deadline: Option<Instant>) -> Spun {
    match ROUTE.get() {
        Some(r) => r.bells.wait(node, ready, deadline),
        None => poll(ready, deadline),
    }
}

/// `wait = "spin"`: yields for [`SPIN_FOR`], then sleeps on node `node`'s doorbell; sleeps
/// at once while the node's core is contested ([`crate::wait::spin_pays`]); and a node fed
/// from its own core ([`Graph::fed_from_own_core`]) as soon as a peer there had a turn
/// before its sample came ([`Spun::OutOfTurn`]).
pub(crate) fn spin_then_sleep(
    node: u32,
    mut ready: impl FnMut() -> bool,
    deadline: Option<Instant>,
) -> Spun {
    let now = Instant::now();
    if !spin_pays(now) {
        return wait(node, ready, deadline);
    }
    let spin_end = Some(deadline.map_or(now + SPIN_FOR, |d| d.min(now + SPIN_FOR)));
    let spun = match ROUTE.get() {
        Some(r) if r.turn_takers.contains(&node) => {
            spin_in_turn_since(now, &mut ready, spin_end, &r.bells.turns(node))
        }
        _ => spin_in_turn_since(now, &mut ready, spin_end, &crate::wait::NoTurns),
    };
    let ended = matches!(spun, Spun::Deadline | Spun::Contested | Spun::OutOfTurn).then(look_now);
    match spun {
        // Marked: a wait that ends at its deadline leaves `looked_at` past it, so the
        // role sees the deadline as passed.
        Spun::Deadline | Spun::Contested | Spun::OutOfTurn
            if ended.is_some_and(|now| deadline.is_none_or(|d| now < d)) =>
        {
            wait(node, ready, deadline)
        }
        Spun::Contested | Spun::OutOfTurn => Spun::Deadline,
        other => other,
    }
}

/// One look before a sleep: how the wait ends, or how long to sleep before the next look.
fn look(ready: &mut impl FnMut() -> bool, deadline: Option<Instant>) -> Result<Duration, Spun> {
    // Marked before `ready`, which may gate a look on it ([`crate::wait::looked_at`]).
    let now = look_now();
    if ready() {
        return Err(Spun::Ready);
    }
    if deadline.is_some_and(|d| now >= d) {
        return Err(Spun::Deadline);
    }
    if termination_requested() {
        return Err(Spun::Terminated);
    }
    Ok(deadline.map_or(POLL, |d| POLL.min(d - now)))
}

fn poll(mut ready: impl FnMut() -> bool, deadline: Option<Instant>) -> Spun {
    loop {
        match look(&mut ready, deadline) {
            Ok(sleep) => std::thread::sleep(sleep),
            Err(end) => return end,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;

    #[test]
    fn a_ring_wakes_a_sleeper_well_before_its_poll() {
        let bells = Arc::new(Doorbells::create(4).unwrap());
        let flag = Arc::new(AtomicBool::new(false));
        let waiter = {
            let (bells, flag) = (bells.clone(), flag.clone());
            std::thread::spawn(move || {
                let deadline = Instant::now() + Duration::from_secs(10);
                bells.wait(2, || flag.load(Ordering::SeqCst), Some(deadline))
            })
        };
        // Until the waiter sleeps on the bell, a ring cannot show that it wakes it.
        let t = Instant::now();
        while bells.bell(2).unwrap().sleepers.load(Ordering::SeqCst) == 0 {
            assert!(t.elapsed() < Duration::from_secs(10), "never slept");
            std::thread::yield_now();
        }
        flag.store(true, Ordering::SeqCst);
        bells.ring(2);
        assert_eq!(waiter.join().unwrap(), Spun::Ready);
    }

    #[test]
    fn a_turn_slot_tells_a_node_that_a_peer_began_a_yield_on_its_core() {
        // Both "nodes" on this thread, pinned: the same CPU for each claim.
        let cpu = *crate::node::usable_cpus().last().expect("a CPU");
        crate::node::pin_to_cpus(&[cpu]).unwrap();
        let bells = Doorbells::create(3).unwrap();
        let (a, b) = (bells.turns(0), bells.turns(2));
        assert_eq!(a.claim(), Some(cpu));
        assert!(!a.taken(cpu), "its own claim is not a peer's");
        assert_eq!(b.claim(), Some(cpu));
        assert!(a.taken(cpu));
        assert!(!b.taken(cpu));
        // Another CPU's slot says nothing about this one.
        assert!(!a.taken(cpu + 1));
        // The bells and the turn slots do not overlap.
        bells.ring(0);
        bells.ring(2);
        assert!(a.taken(cpu) && !b.taken(cpu));
        assert_eq!(bells.bell(2).unwrap().rung.load(Ordering::SeqCst), 1);
    }

    #[test]
    fn a_look_trusts_a_rung_bell_and_asks_the_queues_of_a_quiet_one_only_now_and_then() {
        let bells: &'static Doorbells = Box::leak(Box::new(Doorbells::create(2).unwrap()));
        let looks = QueueLooks::on(bells.bell(1));
        let asked = core::cell::Cell::new(0);
        let queues = |there: bool| {
            asked.set(asked.get() + 1);
            there
        };
        // The first look counts as rung: what came before the node's first wait is read.
        assert!(looks.ready(|| queues(false)));
        assert_eq!(asked.get(), 0);
        // Quiet: the queues are asked once, then not again within QUEUE_LOOK_EVERY (on the
        // time of the thread's last look, which stands still here).
        look_now();
        assert!(!looks.ready(|| queues(false)));
        assert!(!looks.ready(|| queues(true)));
        assert_eq!(asked.get(), 1);
        // A ring (another node's bell does not count) needs no look at the queues.
        bells.ring(0);
        assert!(looks.quiet());
        bells.ring(1);
        assert!(looks.ready(|| queues(false)));
        assert!(!looks.ready(|| queues(false)));
        assert_eq!(asked.get(), 1);
        // A look that found the bell rung takes the ring in.
        bells.ring(1);
        assert!(!looks.quiet());
        assert!(looks.quiet());
        // Once QUEUE_LOOK_EVERY has passed, a quiet look asks the queues again.
        std::thread::sleep(QUEUE_LOOK_EVERY);
        look_now();
        assert!(!looks.ready(|| queues(false)));
        assert_eq!(asked.get(), 2);
        // A sample the bell never announced, alone (a stray publisher): still trusted.
        let gate_passes = || {
            std::thread::sleep(QUEUE_LOOK_EVERY);
            look_now();
        };
        gate_passes();
        assert!(
            looks.ready(|| queues(true)),
            "a publisher that does not ring"
        );
        gate_passes();
        assert!(!looks.ready(|| queues(false)));
        assert!(looks.quiet());
        assert_eq!(asked.get(), 4);
        // Found that way twice in a row: from then on every look asks the queues.
        for _ in 0..UNANNOUNCED_IN_A_ROW {
            gate_passes();
            assert!(looks.ready(|| queues(true)));
        }
        assert!(!looks.ready(|| queues(false)));
        assert!(!looks.ready(|| queues(false)));
        assert_eq!(asked.get(), 4 + UNANNOUNCED_IN_A_ROW + 2);
        assert!(!looks.quiet(), "an untrusted bell says nothing");
    }

    #[test]
    fn without_a_bell_every_look_asks_the_queues() {
        let looks = QueueLooks::on(None);
        assert!(!looks.quiet());
        assert!(!looks.ready(|| false));
        assert!(looks.ready(|| true));
        // A node that does not wait on its bell is not trusted to have one.
        assert!(QueueLooks::new(0, false).bell.get().is_none());
    }

    #[test]
    fn a_wait_ends_at_its_deadline_and_out_of_range_bells_are_ignored() {
        let bells = Doorbells::create(1).unwrap();
        bells.ring(7);
        let t = Instant::now();
        let r = bells.wait(0, || false, Some(t + Duration::from_millis(5)));
        assert_eq!(r, Spun::Deadline);
        assert!(t.elapsed() >= Duration::from_millis(5));
    }
}
