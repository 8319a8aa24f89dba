//! Helpers shared by the end-to-end tests: running `reflex`, reading its summaries, and
//! following a launched graph's stderr.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::sync::{OnceLock, mpsc};
use std::time::{Duration, Instant};

use std::collections::BTreeMap;
use std::path::PathBuf;

use reflex_recordings::ros::{self, Decoded};
use serde_json::Value;

/// The `reflex` binary under test: this build's, or `REFLEX_TEST_BIN` (to run a test
/// against another build, e.g. to see whether an old one had a bug).
pub fn reflex() -> Command {
    Command::new(std::env::var_os("REFLEX_TEST_BIN").unwrap_or(env!("CARGO_BIN_EXE_reflex").into()))
}

/// A free TCP port on the loopback interface.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap()
}

pub fn domain(test: &str) -> String {
    format!("test-{test}-{}", std::process::id())
}

pub fn summary(dir: &Path) -> Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json exists");
    serde_json::from_str(&text).expect("summary.json is JSON")
}

/// `launch` arguments for `graph` in realtime at `rate` Hz for `secs` seconds.
pub fn realtime<'a>(graph: &'a str, rate: &'a str, secs: &'a str) -> Vec<&'a str> {
    vec![
        graph,
        "--mode",
        "realtime",
        "--rate",
        rate,
        "--duration",
        secs,
    ]
}

pub fn launch(args: &[&str], dom: &str, out: &Path) -> Output {
    reflex()
        .arg("launch")
        .args(args)
        .args(["--domain", dom, "--out"])
        .arg(out)
        .output()
        .expect("reflex runs")
}

/// A node's record in `summary.json`, by name.
pub fn node<'a>(s: &'a Value, name: &str) -> &'a Value {
    s["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|n| n["name"] == name)
        .unwrap_or_else(|| panic!("no node {name:?} in {s}"))
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The stderr of a command that must have failed (bad input, refused before anything
/// starts); the test fails, showing what the command printed, if it succeeded.
pub fn failed(o: &Output) -> String {
    let e = stderr(o);
    assert!(
        !o.status.success(),
        "expected a failure, got {}: {e}",
        o.status
    );
    e
}

/// Runs `cmd`, which must fail, and returns its stderr ([`failed`]).
pub fn refused(cmd: &mut Command) -> String {
    failed(&cmd.output().unwrap())
}

/// A launched graph with its stderr lines arriving on a channel.
pub struct Running {
    /// The launcher process.
    pub child: Child,
    lines: mpsc::Receiver<String>,
    seen: Vec<String>,
}

impl Running {
    pub fn start(args: &[&str], dom: &str, out: &Path) -> Self {
        let mut cmd = reflex();
        cmd.arg("launch").args(args);
        Self::spawn(cmd, dom, out)
    }

    /// Runs `cmd` (a `launch` command line, without its domain and run directory).
    pub fn spawn(mut cmd: Command, dom: &str, out: &Path) -> Self {
        let mut child = cmd
            .args(["--domain", dom, "--out"])
            .arg(out)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let (tx, lines) = mpsc::channel();
        let err = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self {
            child,
            lines,
            seen: vec![],
        }
    }

    /// Waits, up to `limit`, for a stderr line containing `needle`.
    pub fn wait_for(&mut self, needle: &str, limit: Duration) -> String {
        let deadline = Instant::now() + limit;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    self.seen.push(line.clone());
                    if line.contains(needle) {
                        return line;
                    }
                }
                Err(_) => panic!(
                    "no line with {needle:?} within {limit:?}; saw:\n{}",
                    self.seen.join("\n")
                ),
            }
        }
    }

    /// The node processes: children of the launcher, by node name.
    pub fn node_pid(&self, node: &str) -> i32 {
        let pid = self.child.id();
        let children = std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children")).unwrap();
        for c in children.split_whitespace() {
            let cmdline = std::fs::read(format!("/proc/{c}/cmdline")).unwrap_or_default();
            let args: Vec<&[u8]> = cmdline.split(|b| *b == 0).collect();
            if args
                .windows(2)
                .any(|w| w[0] == b"--node" && w[1] == node.as_bytes())
            {
                return c.parse().unwrap();
            }
        }
        panic!("no node {node:?} among the launcher's children {children:?}");
    }

    /// Stops the graph as Ctrl-C would (SIGTERM to the launcher) and asserts that it ends
    /// cleanly within `limit`.
    pub fn stop(self, limit: Duration) {
        kill(self.child.id() as i32, nix::sys::signal::Signal::SIGTERM);
        assert!(
            self.wait(limit).success(),
            "the launcher did not end cleanly"
        );
    }

    pub fn wait(mut self, limit: Duration) -> std::process::ExitStatus {
        let deadline = Instant::now() + limit;
        loop {
            if let Some(st) = self.child.try_wait().unwrap() {
                return st;
            }
            // Drain stderr meanwhile so the launcher never blocks on a full pipe.
            match self.lines.recv_timeout(Duration::from_millis(100)) {
                Ok(line) => self.seen.push(line),
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    return self.child.wait().unwrap();
                }
            }
            if Instant::now() > deadline {
                let stuck = where_blocked(self.child.id());
                let _ = self.child.kill();
                panic!(
                    "launcher still running after {limit:?}; saw:\n{}\nwhere each process waits:\n{stuck}",
                    self.seen.join("\n")
                );
            }
        }
    }
}

/// The kernel wait channel of every thread of `pid` and of its children, for a test that
/// gives up on a process: where it was blocked is the first clue.
pub fn where_blocked(pid: u32) -> String {
    let mut pids = vec![pid];
    if let Ok(children) = std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children")) {
        pids.extend(
            children
                .split_whitespace()
                .filter_map(|p| p.parse::<u32>().ok()),
        );
    }
    let mut out = String::new();
    for p in pids {
        let cmd = std::fs::read_to_string(format!("/proc/{p}/cmdline"))
            .unwrap_or_default()
            .replace('\0', " ");
        out += &format!("pid {p}: {}\n", cmd.chars().take(120).collect::<String>());
        if let Ok(tasks) = std::fs::read_dir(format!("/proc/{p}/task")) {
            for t in tasks.flatten() {
                let dir = t.path();
                let read = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap_or_default();
                out += &format!(
                    "  thread {} {}: wchan {} {}\n",
                    t.file_name().to_string_lossy(),
                    read("comm").trim(),
                    read("wchan").trim(),
                    read("stat")
                        .split(") ")
                        .nth(1)
                        .and_then(|r| r.split(' ').next())
                        .unwrap_or("?")
                );
            }
        }
    }
    out
}

pub fn kill(pid: i32, sig: nix::sys::signal::Signal) {
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), sig).unwrap();
}

/// Every message of an MCAP file, by topic, decoded with its channel's schema. Reads
/// messages until the first unreadable record (a file cut short by a kill ends there).
pub fn read_mcap(path: &Path, whole: bool) -> BTreeMap<String, Vec<Decoded>> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let stream = if whole {
        mcap::MessageStream::new(&bytes)
    } else {
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
    }
    .expect("MCAP header");
    let mut by_topic: BTreeMap<String, Vec<Decoded>> = BTreeMap::new();
    for m in stream {
        let m = match m {
            Ok(m) => m,
            Err(e) if !whole => {
                eprintln!("stream ends: {e}");
                break;
            }
            Err(e) => panic!("{}: {e}", path.display()),
        };
        let schema = m
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        assert_eq!(schema.encoding, "ros2msg");
        assert_eq!(m.channel.message_encoding, "cdr");
        // Standard-type copies (LaserScan, Odometry) are read with `read_channel`.
        if !schema.name.starts_with("reflex_msgs/") {
            continue;
        }
        let ty = ros::channel_type(&schema.name, &m.channel.metadata)
            .unwrap_or_else(|e| panic!("{}: {e}", m.channel.topic));
        let bytes = reflex_runtime::message::cdr::decode(&ty, &m.data)
            .unwrap_or_else(|e| panic!("{}: {e}", m.channel.topic));
        let sample = Decoded::new(m.channel.topic.trim_start_matches('/'), ty, bytes);
        assert_eq!(
            m.log_time,
            sample.header().timestamp_ns,
            "log_time is the sample time"
        );
        by_topic
            .entry(m.channel.topic.clone())
            .or_default()
            .push(sample);
    }
    by_topic
}

/// Every message of one MCAP channel: its schema name and its CDR bytes.
pub fn read_channel(path: &Path, topic: &str) -> Vec<(String, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    mcap::MessageStream::new(&bytes)
        .expect("MCAP header")
        .map(|m| m.unwrap_or_else(|e| panic!("{}: {e}", path.display())))
        .filter(|m| m.channel.topic == topic)
        .map(|m| {
            let schema = m.channel.schema.as_ref().expect("schema");
            (schema.name.clone(), m.data.to_vec())
        })
        .collect()
}

/// Waits, up to `limit`, until `n` samples of `topic` in domain `dom` satisfy `pred`,
/// subscribing from now on (event-driven, no polling sleeps).
pub fn wait_for_samples<T: reflex_runtime::samples::Stamped>(
    dom: &str,
    topic: &reflex_runtime::topic::Topic<T>,
    n: usize,
    limit: Duration,
    mut pred: impl FnMut(&T) -> bool,
) {
    use reflex_runtime::iceoryx2::prelude::{CallbackProgression, LogLevel, set_log_level};
    set_log_level(LogLevel::Error);
    let ipc = reflex_runtime::node::create_ipc_node(&format!("{dom}/test-watcher")).unwrap();
    let sub = reflex_runtime::topic::TopicSubscriber::open(&ipc, dom, topic).unwrap();
    let ws = reflex_runtime::node::waitset().unwrap();
    let _guard = ws.attach_notification(sub.listener()).unwrap();
    let deadline = Instant::now() + limit;
    let mut seen = 0;
    while seen < n {
        assert!(
            Instant::now() < deadline,
            "only {seen} of {n} matching {} samples within {limit:?}",
            topic.name()
        );
        ws.wait_and_process_once_with_timeout(
            |_| CallbackProgression::Continue,
            Duration::from_millis(100),
        )
        .unwrap();
        sub.drain(|s| {
            if pred(s) {
                seen += 1;
            }
        })
        .unwrap();
    }
}

/// Entity paths of every data chunk in an `.rrd` file, decoded with Rerun's own decoder;
/// stops at the first undecodable message (a file cut short by a kill ends there).
pub fn rrd_entities(path: &Path) -> BTreeMap<String, usize> {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut entities = BTreeMap::new();
    for msg in re_log_encoding::DecoderApp::decode_lazy(std::io::BufReader::new(file)) {
        let msg = match msg {
            Ok(m) => m,
            Err(e) => {
                eprintln!("rrd stream ends: {e}");
                break;
            }
        };
        if let re_log_types::LogMsg::ArrowMsg(_, arrow) = &msg {
            let chunk = re_chunk::Chunk::from_arrow_msg(arrow).expect("a valid chunk");
            *entities.entry(chunk.entity_path().to_string()).or_default() += chunk.num_rows();
        }
    }
    entities
}

/// A Python virtual environment with the packages of `requirements` (a file under
/// `python/`) installed, made on first use under the target directory and kept there:
/// the suite installs what it needs itself. Returns its `python`.
pub fn python_venv(requirements: &str) -> PathBuf {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let file = repo.join("python").join(requirements);
    let text = std::fs::read_to_string(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    // Keyed by the requirements' content, so a changed pin makes a new environment.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h = (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
    }
    let stem = requirements.trim_end_matches(".txt");
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("python-venv-{stem}-{h:016x}"));
    let py = dir.join("bin/python");
    let ready = dir.join(".installed");
    if ready.is_file() {
        return py;
    }
    // Test binaries run one after another, but tests within one run in parallel: a lock
    // file keeps two from installing into the same directory at once.
    std::fs::create_dir_all(dir.parent().unwrap()).unwrap();
    let lock = std::fs::File::create(dir.with_extension("lock")).unwrap();
    nix::fcntl::Flock::lock(lock, nix::fcntl::FlockArg::LockExclusive)
        .map(|guard| {
            if !ready.is_file() {
                let run = |c: &mut Command| {
                    let o = c.output().unwrap();
                    assert!(
                        o.status.success(),
                        "python set-up failed: {:?}\n{}",
                        c,
                        String::from_utf8_lossy(&o.stderr)
                    );
                };
                let _ = std::fs::remove_dir_all(&dir);
                run(Command::new("python3").args(["-m", "venv"]).arg(&dir));
                run(Command::new(&py)
                    .args([
                        "-m",
                        "pip",
                        "install",
                        "--quiet",
                        "--disable-pip-version-check",
                        "-r",
                    ])
                    .arg(&file));
                std::fs::write(&ready, "").unwrap();
            }
            drop(guard);
        })
        .map_err(|(_, e)| e)
        .expect("lock the venv directory");
    py
}

/// Every message of a recorded topic as `T`; panics on a message of another type.
pub fn all<T: reflex_runtime::message::Message>(messages: &[Decoded]) -> Vec<T> {
    messages
        .iter()
        .map(|m| {
            m.get::<T>().unwrap_or_else(|| {
                panic!(
                    "a {} on {}, not the type asked for",
                    m.message_type().type_name,
                    m.topic
                )
            })
        })
        .collect()
}

pub fn tools_python() -> &'static Path {
    static VENV: OnceLock<PathBuf> = OnceLock::new();
    VENV.get_or_init(|| python_venv("requirements-tools.txt"))
}

/// The `rerun` CLI that `rerun-sdk` installs beside the venv's Python.
pub fn rerun_cli() -> PathBuf {
    tools_python().with_file_name("rerun")
}

/// A process started in a process group of its own, killed with everything it started
/// when dropped (a passing test, a failing one alike). The venv's `rerun` is a Python
/// entry point that runs the real binary as its child: killing the script alone left the
/// server running.
pub struct ProcessGroup(Child);

impl ProcessGroup {
    /// Spawns `cmd` as the leader of a new process group.
    pub fn spawn(cmd: &mut Command) -> Self {
        use std::os::unix::process::CommandExt;
        Self(cmd.process_group(0).spawn().unwrap())
    }
}

impl Drop for ProcessGroup {
    fn drop(&mut self) {
        let group = nix::unistd::Pid::from_raw(self.0.id() as i32);
        let _ = nix::sys::signal::killpg(group, nix::sys::signal::Signal::SIGKILL);
        let _ = self.0.wait();
    }
}

/// The official reader's report on `mcap` (see `python/tools/mcap_ros2_check.py`), with
/// every message of the topics `all`.
pub fn official_report(mcap: &Path, all: &[&str]) -> Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/tools/mcap_ros2_check.py");
    let o = Command::new(tools_python())
        .arg(script)
        .arg(mcap)
        .args(all.iter().flat_map(|t| ["--all", t]))
        .output()
        .unwrap();
    let report: Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|e| {
        panic!(
            "no JSON report from the official reader ({e}):\n{}",
            String::from_utf8_lossy(&o.stderr)
        )
    });
    let bad: Vec<_> = report["schemas"]
        .as_object()
        .unwrap()
        .iter()
        .filter(|(_, v)| *v != "ok")
        .collect();
    assert!(
        bad.is_empty(),
        "{}: schemas refused: {bad:?}",
        mcap.display()
    );
    for (topic, c) in report["channels"].as_object().unwrap() {
        assert_eq!(c["errors"], Value::Array(vec![]), "{topic}: {c}");
    }
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    report
}
