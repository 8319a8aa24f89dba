//! `reflex fake-turtlebot`: a stand-in for a TurtleBot3 on ROS 2 Jazzy with rmw_zenoh,
//! for trying (and testing) a robot graph without the robot. It speaks rmw_zenoh's keys,
//! attachments and liveliness tokens with the zenoh crate, as the robot's own nodes
//! would: it listens like the robot's router (`rmw_zenohd`), takes `/cmd_vel`, drives a
//! simulated burger in a stage's arena (the `turtlebot-sim` world's walls and ray-cast
//! LiDAR, no noise), and publishes `/odom` and a 360-ray `/scan` (LDS-01: 1° rays from
//! straight ahead, 0.12–3.5 m). A wall stops the robot; it does not drive through.
//!
//! It is not ROS: it is what a reflex graph sees of one, and what the tests check the
//! link's wire format against from the other side.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use glam::DVec2;
use serde::Serialize;
use zenoh::Wait;

use reflex_runtime::standard_samples::{LaserScan, Odometry};
use reflex_turtlebot::world::{TurtleConfig, TurtleWorld};
use reflex_zenoh::ros2::codec::{odometry_to_cdr, scan_to_cdr, twist_from_cdr};
use reflex_zenoh::ros2::endpoints::{gid_of, system_ns};
use reflex_zenoh::ros2::{
    EntityKind, LASER_SCAN, ODOMETRY, Qos, RmwAttachment, RosNode, RosType, TWIST, TWIST_STAMPED,
    data_key,
};

/// `reflex fake-turtlebot` options.
#[derive(Debug, clap::Args)]
pub struct FakeRobotArgs {
    /// The endpoint it listens on, as the robot's router does.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    listen: String,
    /// `ROS_DOMAIN_ID`.
    #[arg(long, default_value_t = 0)]
    domain_id: u32,
    /// The arena: the machine-learning stage, 1 to 4.
    #[arg(long, default_value_t = 1)]
    stage: u32,
    /// Where the robot stands at start, `x,y,heading` (m, m, rad) in the arena; its
    /// odometry counts from the stage's start, as if it had driven there.
    #[arg(long, value_parser = parse_pose, default_value = "0,0,0")]
    start: [f64; 3],
    /// `/odom` rate, Hz; the robot is moved at this rate too.
    #[arg(long, default_value_t = 50.0)]
    odom_hz: f64,
    /// `/scan` rate, Hz (LDS-01: 5).
    #[arg(long, default_value_t = 5.0)]
    scan_hz: f64,
    /// Take `/cmd_vel` as `geometry_msgs/msg/Twist` (`enable_stamped_cmd_vel: false`)
    /// instead of Jazzy's default TwistStamped.
    #[arg(long)]
    unstamped: bool,
    /// Write what it saw (commands, liveliness tokens, pose) here as JSON when it stops.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Stop after this many seconds (default: on Ctrl-C or SIGTERM).
    #[arg(long)]
    seconds: Option<f64>,
}

fn parse_pose(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{s:?}: {e}; give x,y,heading"))?;
    <[f64; 3]>::try_from(v).map_err(|_| format!("{s:?}: give three numbers, x,y,heading"))
}

/// The burger's half-width and LiDAR offset, roughly: nearer than this to a wall, it
/// touches it (ours; the footprint is 138 × 178 mm).
const BUMP_M: f64 = 0.09;

/// What the fake robot saw, written on exit.
#[derive(Debug, Default, Serialize)]
struct Report {
    /// `/cmd_vel` samples taken.
    commands: u64,
    /// Samples without a valid rmw_zenoh attachment, dropped as rmw_zenoh does.
    dropped_without_attachment: u64,
    /// Samples whose CDR was not the expected type.
    undecodable: u64,
    first_sequence: Option<i64>,
    last_sequence: Option<i64>,
    /// Sequence numbers missing between consecutive commands (per publisher GID).
    sequence_gaps: u64,
    /// The publishers' GIDs, hex.
    gids: Vec<String>,
    /// The last command: forward m/s, yaw rad/s.
    last_command: Option<[f64; 2]>,
    /// The most forward speed ever commanded.
    max_linear: f64,
    /// Pose in the arena at the end.
    pose: [f64; 3],
    /// Times a wall stopped it.
    bumps: u64,
    /// The nearest return it ever saw, m.
    nearest: f64,
    odom_sent: u64,
    scan_sent: u64,
    /// Liveliness tokens of other sessions seen under `@ros2_lv/<domain>/**`.
    tokens: Vec<String>,
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::Relaxed);
}

fn catch_signals() -> anyhow::Result<()> {
    use nix::sys::signal::{SaFlags, SigAction, SigHandler, SigSet, Signal, sigaction};
    let action = SigAction::new(
        SigHandler::Handler(on_signal),
        SaFlags::empty(),
        SigSet::empty(),
    );
    for s in [Signal::SIGINT, Signal::SIGTERM] {
        // SAFETY: the handler only stores to an atomic.
        unsafe { sigaction(s, &action) }.context("installing a signal handler")?;
    }
    Ok(())
}

/// Runs the fake robot until stopped.
pub fn run(args: &FakeRobotArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.odom_hz > 0.0 && args.scan_hz > 0.0,
        "--odom-hz and --scan-hz must be positive"
    );
    catch_signals()?;
    let mut config = zenoh::Config::default();
    for (key, value) in [
        ("mode", "\"router\"".to_string()),
        ("listen/endpoints", format!("[{:?}]", args.listen)),
        ("scouting/multicast/enabled", "false".to_string()),
    ] {
        config
            .insert_json5(key, &value)
            .map_err(|e| anyhow::anyhow!("{key} = {value}: {e}"))?;
    }
    let session = zenoh::open(config)
        .wait()
        .map_err(|e| anyhow::anyhow!("listening on {}: {e}", args.listen))?;
    let robot = FakeRobot::new(args, &session)?;
    println!(
        "fake-turtlebot: listening on {} (ROS domain {})",
        args.listen, args.domain_id
    );
    let report = robot.drive(args)?;
    if let Some(path) = &args.report {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let _ = session.close().wait();
    Ok(())
}

/// What the `/cmd_vel` callback shares with the loop.
#[derive(Debug, Default)]
struct Commands {
    latest: Option<[f64; 2]>,
    report: Report,
    next_sequence: std::collections::BTreeMap<String, i64>,
}

struct FakeRobot {
    world: TurtleWorld,
    origin: DVec2,
    commands: Arc<Mutex<Commands>>,
    tokens: Arc<Mutex<Vec<String>>>,
    _entities: Vec<Box<dyn std::any::Any>>,
    odom: (zenoh::pubsub::Publisher<'static>, [u8; 16]),
    scan: (zenoh::pubsub::Publisher<'static>, [u8; 16]),
}

impl FakeRobot {
    fn new(args: &FakeRobotArgs, session: &zenoh::Session) -> anyhow::Result<Self> {
        let config = TurtleConfig {
            stage: args.stage,
            beams: 360,
            range_noise_m: 0.0,
            step_s: 1.0 / args.odom_hz,
            ..TurtleConfig::default()
        };
        let mut world = TurtleWorld::new(config, 0).map_err(|e| anyhow::anyhow!("{e}"))?;
        let origin = world.start_position();
        let [x, y, heading] = args.start;
        world.place(DVec2::new(x, y), heading);
        let node = RosNode {
            domain: args.domain_id,
            zid: session.zid().to_string(),
            id: 0,
            enclave: "/".into(),
            namespace: "/".into(),
            name: "turtlebot3_node".into(),
        };
        let cmd_type = if args.unstamped { TWIST } else { TWIST_STAMPED };
        let token = |id, kind, topic, ty: &RosType, qos: &Qos| {
            node.endpoint_token(id, kind, topic, ty, qos)
        };
        let tokens = [
            node.node_token(),
            token(
                1,
                EntityKind::Subscription,
                "/cmd_vel",
                &cmd_type,
                &Qos::KEEP_LAST_10,
            ),
            token(
                2,
                EntityKind::Publisher,
                "/odom",
                &ODOMETRY,
                &Qos::KEEP_LAST_10,
            ),
            token(
                3,
                EntityKind::Publisher,
                "/scan",
                &LASER_SCAN,
                &Qos::SENSOR_DATA,
            ),
        ];
        let mut entities: Vec<Box<dyn std::any::Any>> = Vec::new();
        for t in &tokens {
            let declared = session.liveliness().declare_token(t.clone()).wait();
            entities.push(Box::new(declared.map_err(|e| anyhow::anyhow!("{t}: {e}"))?));
        }
        let commands = Arc::new(Mutex::new(Commands::default()));
        let shared = commands.clone();
        let stamped = !args.unstamped;
        let sub = session
            .declare_subscriber(data_key(args.domain_id, "/cmd_vel", &cmd_type))
            .callback(move |sample| {
                let att = sample.attachment().map(|a| a.to_bytes().into_owned());
                let cdr = sample.payload().to_bytes();
                take_command(&shared, att.as_deref(), &cdr, stamped);
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("/cmd_vel: {e}"))?;
        entities.push(Box::new(sub));
        let seen = Arc::new(Mutex::new(Vec::new()));
        let (seen_by, own) = (seen.clone(), session.zid().to_string());
        let lv = session
            .liveliness()
            .declare_subscriber(format!("@ros2_lv/{}/**", args.domain_id))
            .history(true)
            .callback(move |s| {
                let key = s.key_expr().as_str().to_string();
                let mut seen = seen_by.lock().unwrap_or_else(|e| e.into_inner());
                if !key.contains(&own) && !seen.contains(&key) {
                    seen.push(key);
                }
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("liveliness: {e}"))?;
        entities.push(Box::new(lv));
        let publisher = |topic: &str, ty: &RosType, token: &str| -> anyhow::Result<_> {
            let key = data_key(args.domain_id, topic, ty);
            let p = session
                .declare_publisher(key.clone())
                .wait()
                .map_err(|e| anyhow::anyhow!("{key}: {e}"))?;
            Ok((p, gid_of(token)))
        };
        Ok(Self {
            odom: publisher("/odom", &ODOMETRY, &tokens[2])?,
            scan: publisher("/scan", &LASER_SCAN, &tokens[3])?,
            world,
            origin,
            commands,
            tokens: seen,
            _entities: entities,
        })
    }

    /// Moves and publishes at the odometry rate until stopped; returns the report.
    fn drive(mut self, args: &FakeRobotArgs) -> anyhow::Result<Report> {
        let period = Duration::from_secs_f64(1.0 / args.odom_hz);
        let scan_every = (args.odom_hz / args.scan_hz).round().max(1.0) as u64;
        let end = args
            .seconds
            .map(|s| Instant::now() + Duration::from_secs_f64(s));
        let (mut seq_odom, mut seq_scan, mut bumps, mut nearest) = (1i64, 1i64, 0u64, f64::MAX);
        let mut next = Instant::now();
        let mut step = 0u64;
        while !STOP.load(Ordering::Relaxed) && end.is_none_or(|e| Instant::now() < e) {
            let cmd = self.lock().latest.unwrap_or([0.0, 0.0]);
            let before = self.world.pose().0;
            self.world.step_velocity(cmd[0], cmd[1]);
            if self.world.nearest().1 < BUMP_M {
                // The wall stops it; it can still turn where it stands.
                let heading = self.world.pose().1;
                self.world.place(before, heading);
                bumps += 1;
            }
            nearest = nearest.min(self.world.nearest().1);
            let now = system_ns();
            self.put_odom(cmd, now, &mut seq_odom)?;
            if step.is_multiple_of(scan_every) {
                self.put_scan(args.scan_hz, now, &mut seq_scan)?;
            }
            step += 1;
            next += period;
            std::thread::sleep(next.saturating_duration_since(Instant::now()));
        }
        let (p, h) = self.world.pose();
        let mut c = std::mem::take(&mut *self.lock());
        c.report.pose = [p.x, p.y, h];
        c.report.bumps = bumps;
        c.report.nearest = nearest;
        c.report.odom_sent = (seq_odom - 1) as u64;
        c.report.scan_sent = (seq_scan - 1) as u64;
        c.report.tokens = self
            .tokens
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        Ok(c.report)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Commands> {
        self.commands.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn put_odom(&self, cmd: [f64; 2], now: u64, seq: &mut i64) -> anyhow::Result<()> {
        let (p, heading) = self.world.pose();
        let at = p - self.origin;
        let o = Odometry {
            stamp_ns: now,
            position: [at.x, at.y, 0.0],
            orientation: Odometry::planar_orientation(heading),
            linear: [cmd[0], 0.0, 0.0],
            angular: [0.0, 0.0, cmd[1]],
            ..Odometry::default()
        };
        let cdr = odometry_to_cdr(&o, "odom", "base_footprint")?;
        put(&self.odom, cdr, now, seq)
    }

    fn put_scan(&self, hz: f64, now: u64, seq: &mut i64) -> anyhow::Result<()> {
        let rays = self.world.scan();
        let mut s = LaserScan {
            stamp_ns: now,
            angle_min: 0.0,
            angle_increment: std::f32::consts::TAU / rays.len() as f32,
            angle_max: std::f32::consts::TAU * (rays.len() - 1) as f32 / rays.len() as f32,
            scan_time: (1.0 / hz) as f32,
            range_min: 0.12,
            range_max: 3.5,
            count: rays.len() as u32,
            ..LaserScan::default()
        };
        s.ranges[..rays.len()].copy_from_slice(rays);
        put(&self.scan, scan_to_cdr(&s, "base_scan")?, now, seq)
    }
}

fn put(
    (publisher, gid): &(zenoh::pubsub::Publisher<'static>, [u8; 16]),
    cdr: Vec<u8>,
    now: u64,
    seq: &mut i64,
) -> anyhow::Result<()> {
    let att = RmwAttachment {
        sequence: *seq,
        timestamp_ns: now as i64,
        gid: *gid,
    };
    publisher
        .put(cdr)
        .attachment(att.encode().to_vec())
        .wait()
        .map_err(|e| anyhow::anyhow!("{}: {e}", publisher.key_expr()))?;
    *seq += 1;
    Ok(())
}

/// The `/cmd_vel` callback: a sample without rmw_zenoh's attachment is dropped, as
/// rmw_zenoh's subscription drops it.
fn take_command(shared: &Mutex<Commands>, att: Option<&[u8]>, cdr: &[u8], stamped: bool) {
    let mut c = shared.lock().unwrap_or_else(|e| e.into_inner());
    let Some(att) = att.and_then(RmwAttachment::decode) else {
        c.report.dropped_without_attachment += 1;
        return;
    };
    let Ok(t) = twist_from_cdr(cdr, stamped) else {
        c.report.undecodable += 1;
        return;
    };
    let gid: String = att.gid.iter().map(|b| format!("{b:02x}")).collect();
    if let Some(want) = c.next_sequence.get(&gid).copied() {
        c.report.sequence_gaps += u64::try_from(att.sequence - want).unwrap_or(0);
    } else {
        c.report.gids.push(gid.clone());
    }
    c.next_sequence.insert(gid, att.sequence + 1);
    let r = &mut c.report;
    r.commands += 1;
    r.first_sequence.get_or_insert(att.sequence);
    r.last_sequence = Some(att.sequence);
    r.last_command = Some([t.linear[0], t.angular[2]]);
    r.max_linear = r.max_linear.max(t.linear[0]);
    c.latest = Some([t.linear[0], t.angular[2]]);
}
