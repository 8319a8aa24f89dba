//! `reflex bench net`: what the Zenoh link costs, against the local iceoryx2 hop in the
//! same run.
//!
//! - Round trip by payload, 64 B to a 320×240 RGB image, over Zenoh on loopback TCP (the
//!   bridge's transport: express, blocking congestion control), and over iceoryx2, with
//!   the same placement: driver on CPU 0, peer on CPU 1.
//! - The lockstep trailer graph with its learner on the "offboard" side of a link
//!   (examples/two-hosts) against the one-host graph, runs alternating, medians.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use serde::Serialize;
use zenoh::Wait;
use zenoh::qos::CongestionControl;

use crate::graph_bench::median;
use crate::hop::{BenchError, HopArgs, Transport, quantile, run_driver};

/// Payloads of the sweep: a control sample, 1 KiB, a 360-beam scan's order of size, and a
/// 320×240 RGB image.
pub const SIZES: [usize; 4] = [64, 1024, 16 << 10, 320 * 240 * 3];

/// Warm-up round trips (connection set-up, first allocations).
const WARMUP: usize = 50;

fn zenoh_err(what: &str) -> impl Fn(zenoh::Error) -> BenchError + '_ {
    move |e| BenchError::Ipc(format!("zenoh {what}: {e}"))
}

/// A Zenoh peer session on loopback: listening on `port`, or connecting to it.
fn session(port: u16, listen: bool) -> Result<zenoh::Session, BenchError> {
    let mut c = zenoh::Config::default();
    let key = if listen {
        "listen/endpoints"
    } else {
        "connect/endpoints"
    };
    for (k, v) in [
        ("mode", "\"peer\"".to_string()),
        (key, format!("[\"tcp/127.0.0.1:{port}\"]")),
        ("scouting/multicast/enabled", "false".to_string()),
    ] {
        c.insert_json5(k, &v).map_err(zenoh_err("config"))?;
    }
    zenoh::open(c).wait().map_err(zenoh_err("open"))
}

/// The port a Zenoh hop's tag carries (`<name>-p<port>`).
fn port_of(tag: &str) -> Result<u16, BenchError> {
    tag.rsplit_once("-p")
        .and_then(|(_, p)| p.parse().ok())
        .ok_or_else(|| BenchError::Argument(format!("tag {tag:?} names no port")))
}

/// Waits until `publisher` has a subscriber on the link.
fn wait_matched(publisher: &zenoh::pubsub::Publisher<'_>) -> Result<(), BenchError> {
    let deadline = Instant::now() + crate::hop::DEADLINE;
    loop {
        let status = publisher
            .matching_status()
            .wait()
            .map_err(zenoh_err("matching"))?;
        if status.matching() {
            return Ok(());
        }
        if Instant::now() > deadline {
            return Err(BenchError::Timeout(crate::hop::DEADLINE));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// The echoing side of a Zenoh hop (`reflex bench-peer --transport zenoh`).
pub fn run_zenoh_peer(args: &HopArgs) -> Result<(), BenchError> {
    let s = session(port_of(&args.tag)?, false)?;
    let ping = s
        .declare_subscriber(format!("reflex-bench/{}/ping", args.tag))
        .wait()
        .map_err(zenoh_err("subscriber"))?;
    let pong = s
        .declare_publisher(format!("reflex-bench/{}/pong", args.tag))
        .congestion_control(CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(zenoh_err("publisher"))?;
    wait_matched(&pong)?;
    for _ in 0..args.iterations + WARMUP {
        let sample = ping
            .recv_timeout(crate::hop::DEADLINE)
            .map_err(zenoh_err("receive"))?
            .ok_or(BenchError::Timeout(crate::hop::DEADLINE))?;
        pong.put(sample.payload().clone())
            .wait()
            .map_err(zenoh_err("put"))?;
    }
    Ok(())
}

/// Round trips over Zenoh: starts `peer`, returns the round-trip times in µs, sorted.
fn zenoh_round_trips(args: &HopArgs, mut peer: Command) -> Result<Vec<f64>, BenchError> {
    let s = session(port_of(&args.tag)?, true)?;
    let pong = s
        .declare_subscriber(format!("reflex-bench/{}/pong", args.tag))
        .wait()
        .map_err(zenoh_err("subscriber"))?;
    let ping = s
        .declare_publisher(format!("reflex-bench/{}/ping", args.tag))
        .congestion_control(CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(zenoh_err("publisher"))?;
    let mut child = peer.spawn().map_err(|source| BenchError::Io {
        what: "start the peer".into(),
        source,
    })?;
    wait_matched(&ping)?;
    let payload = vec![7u8; args.size];
    let mut rtts = Vec::with_capacity(args.iterations);
    for i in 0..args.iterations + WARMUP {
        let t = Instant::now();
        ping.put(payload.clone()).wait().map_err(zenoh_err("put"))?;
        pong.recv_timeout(crate::hop::DEADLINE)
            .map_err(zenoh_err("receive"))?
            .ok_or(BenchError::Timeout(crate::hop::DEADLINE))?;
        if i >= WARMUP {
            rtts.push(t.elapsed().as_secs_f64() * 1e6);
        }
    }
    let status = child.wait().map_err(|source| BenchError::Io {
        what: "wait for the peer".into(),
        source,
    })?;
    if !status.success() {
        return Err(BenchError::Argument(format!(
            "the peer ended with {status}"
        )));
    }
    rtts.sort_by(f64::total_cmp);
    Ok(rtts)
}

/// One payload's round trips over both transports.
#[derive(Debug, Clone, Serialize)]
pub struct NetHop {
    /// Payload bytes.
    pub size: usize,
    /// Zenoh over loopback TCP, round trip p50 / p99, µs.
    pub zenoh_p50_us: f64,
    /// p99.
    pub zenoh_p99_us: f64,
    /// iceoryx2, the same placement, round trip p50 / p99, µs.
    pub iceoryx2_p50_us: f64,
    /// p99.
    pub iceoryx2_p99_us: f64,
}

/// The trailer loop across a link against one host.
#[derive(Debug, Clone, Serialize)]
pub struct NetLoop {
    /// Trials per run.
    pub trials: u32,
    /// Steps per second of each run, one host.
    pub one_host: Vec<f64>,
    /// Steps per second of each run, learner offboard.
    pub offboard: Vec<f64>,
    /// Medians.
    pub one_host_median: f64,
    /// Median with the learner offboard.
    pub offboard_median: f64,
    /// Whether every two-host run's trial outcomes were the one-host run's.
    pub same_outcomes: bool,
}

/// Everything `reflex bench net` measured.
#[derive(Debug, Clone, Serialize)]
pub struct NetReport {
    /// The CPU model.
    pub cpu: String,
    /// Round trips by payload.
    pub hops: Vec<NetHop>,
    /// The lockstep trailer across the link.
    pub lockstep: NetLoop,
}

fn free_port() -> Result<u16, BenchError> {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .map_err(|source| BenchError::Io {
            what: "find a free port".into(),
            source,
        })
}

/// Measures round trips for every payload of `sizes`. `peer(args)` builds the command
/// that runs the echoing side.
pub fn run_hops(
    sizes: &[usize],
    iterations: usize,
    peer: impl Fn(&HopArgs) -> Command,
    mut progress: impl FnMut(&str),
) -> Result<Vec<NetHop>, BenchError> {
    let mut out = Vec::new();
    for &size in sizes {
        let tag = |t: &str| {
            format!(
                "net{}{t}{size}-p{}",
                std::process::id(),
                free_port().unwrap_or(0)
            )
        };
        let z = HopArgs {
            transport: Transport::Zenoh,
            size,
            iterations,
            tag: tag("z"),
        };
        let zenoh = zenoh_round_trips(&z, peer(&z))?;
        let i = HopArgs {
            transport: Transport::Iceoryx2,
            size,
            iterations,
            tag: tag("i"),
        };
        let ice = run_driver(&i, "cross-core", peer(&i))?;
        let hop = NetHop {
            size,
            zenoh_p50_us: quantile(&zenoh, 0.5),
            zenoh_p99_us: quantile(&zenoh, 0.99),
            // run_driver reports one-way latency; the round trip is twice that.
            iceoryx2_p50_us: ice.p50_us * 2.0,
            iceoryx2_p99_us: ice.p99_us * 2.0,
        };
        progress(&format!(
            "net {size:>7} B: zenoh round trip p50 {:.1} µs, iceoryx2 {:.1} µs",
            hop.zenoh_p50_us, hop.iceoryx2_p50_us
        ));
        out.push(hop);
    }
    Ok(out)
}

/// How to launch graphs for the lockstep comparison.
#[derive(Debug)]
pub struct Graphs<'a> {
    /// The reflex binary.
    pub exe: &'a Path,
    /// Where the runs go.
    pub out: &'a Path,
    /// The two halves, as text (examples/two-hosts).
    pub robot: &'a str,
    /// The offboard half.
    pub offboard: &'a str,
}

fn launch(g: &Graphs<'_>, graph: &str, name: &str, extra: &[String]) -> Command {
    let mut c = Command::new(g.exe);
    c.args(["launch", graph, "--no-record", "-q", "--domain"])
        .arg(format!("bench-{name}-{}", std::process::id()))
        .arg("--out")
        .arg(g.out.join(name))
        .args(extra)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
    c
}

fn summary(dir: &Path) -> Result<serde_json::Value, BenchError> {
    let path = dir.join("summary.json");
    let text = std::fs::read_to_string(&path).map_err(|source| BenchError::Io {
        what: format!("read {}", path.display()),
        source,
    })?;
    serde_json::from_str(&text)
        .map_err(|e| BenchError::Argument(format!("{}: {e}", path.display())))
}

fn run_ok(mut c: Command, what: &str) -> Result<(), BenchError> {
    let status = c.status().map_err(|source| BenchError::Io {
        what: what.into(),
        source,
    })?;
    if status.success() {
        Ok(())
    } else {
        Err(BenchError::Argument(format!("{what} ended with {status}")))
    }
}

/// One two-host run; returns its summary.
fn two_hosts(g: &Graphs<'_>, n: usize, trials: u32) -> Result<serde_json::Value, BenchError> {
    let port = free_port()?;
    let write = |name: &str, text: &str| -> Result<String, BenchError> {
        let path = g.out.join(format!("{name}.toml"));
        std::fs::write(&path, text).map_err(|source| BenchError::Io {
            what: format!("write {}", path.display()),
            source,
        })?;
        Ok(path.display().to_string())
    };
    let (robot, offboard) = (write("robot", g.robot)?, write("offboard", g.offboard)?);
    let (rn, on) = (format!("robot{n}"), format!("offboard{n}"));
    let dom = |name: &str| format!("bench-{name}-{}", std::process::id());
    let set = |key: &str, value: String| ["--set".to_string(), format!("link.{key}={value}")];
    let endpoint = format!("[\"tcp/127.0.0.1:{port}\"]");
    let mut off_args = set("connect", endpoint.clone()).to_vec();
    off_args.extend(set("peer_domain", format!("{:?}", dom(&rn))));
    let mut remote = launch(g, &offboard, &on, &off_args)
        .spawn()
        .map_err(|source| BenchError::Io {
            what: "start the offboard graph".into(),
            source,
        })?;
    let mut robot_args = set("listen", endpoint).to_vec();
    robot_args.extend(set("peer_domain", format!("{:?}", dom(&on))));
    robot_args.extend(["--trials".to_string(), trials.to_string()]);
    let ran = run_ok(launch(g, &robot, &rn, &robot_args), "the robot graph");
    let status = remote.wait().map_err(|source| BenchError::Io {
        what: "wait for the offboard graph".into(),
        source,
    })?;
    ran?;
    if !status.success() {
        return Err(BenchError::Argument(format!(
            "the offboard graph ended with {status}"
        )));
    }
    summary(&g.out.join(rn))
}

/// The lockstep trailer, `repetitions` times each way, alternating.
pub fn run_lockstep(
    g: &Graphs<'_>,
    trials: u32,
    repetitions: usize,
    mut progress: impl FnMut(&str),
) -> Result<NetLoop, BenchError> {
    let (mut one_host, mut offboard) = (Vec::new(), Vec::new());
    let mut same = true;
    for n in 0..repetitions {
        let name = format!("one{n}");
        let extra = ["--trials".to_string(), trials.to_string()];
        run_ok(launch(g, "trailer", &name, &extra), "the one-host graph")?;
        let one = summary(&g.out.join(&name))?;
        let two = two_hosts(g, n, trials)?;
        same &= one["trial_outcomes"] == two["trial_outcomes"];
        let steps = |s: &serde_json::Value| s["loop_steps_per_s"].as_f64().unwrap_or(f64::NAN);
        one_host.push(steps(&one));
        offboard.push(steps(&two));
        progress(&format!(
            "net lockstep run {}: one host {:.0} steps/s, learner offboard {:.0} steps/s",
            n + 1,
            steps(&one),
            steps(&two)
        ));
    }
    Ok(NetLoop {
        trials,
        one_host_median: median(&one_host),
        offboard_median: median(&offboard),
        one_host,
        offboard,
        same_outcomes: same,
    })
}

/// The report as Markdown.
pub fn markdown(r: &NetReport) -> String {
    let mut s = format!(
        "### Zenoh link on loopback against the local iceoryx2 hop ({}; driver on CPU 0, peer on CPU 1)\n\n\
         | payload | Zenoh round trip p50 / p99 (µs) | iceoryx2 round trip p50 / p99 (µs) | ratio (p50) |\n\
         |---:|---:|---:|---:|\n",
        r.cpu
    );
    for h in &r.hops {
        s += &format!(
            "| {} B | {:.1} / {:.1} | {:.1} / {:.1} | {:.1}× |\n",
            h.size,
            h.zenoh_p50_us,
            h.zenoh_p99_us,
            h.iceoryx2_p50_us,
            h.iceoryx2_p99_us,
            h.zenoh_p50_us / h.iceoryx2_p50_us
        );
    }
    let l = &r.lockstep;
    s += &format!(
        "\n### Lockstep trailer, learner offboard over the link ({} trials, {} runs each, alternating)\n\n\
         | graph | steps/s (median) | runs |\n|---|---:|---|\n\
         | one host | {:.0} | {} |\n| learner offboard (two domains, Zenoh on loopback) | {:.0} | {} |\n\n\
         Offboard / one host: {:.3}. Same trial outcomes in every run: {}.\n",
        l.trials,
        l.one_host.len(),
        l.one_host_median,
        join(&l.one_host),
        l.offboard_median,
        join(&l.offboard),
        l.offboard_median / l.one_host_median,
        if l.same_outcomes { "yes" } else { "no" }
    );
    s
}

fn join(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:.0}"))
        .collect::<Vec<_>>()
        .join(", ")
}
