//! A ROS 2 robot through its own topics: `reflex fake-turtlebot` stands in for a
//! TurtleBot3 on ROS 2 Jazzy with rmw_zenoh (a router on a TCP port, rmw_zenoh's keys,
//! attachments and liveliness tokens), and the real-robot graph
//! (examples/turtlebot3-robot) drives it through `/cmd_vel` and learns from its `/scan`
//! and `/odom`, with the safety supervisor in between.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::Stdio;

use serde_json::Value;

use reflex_turtlebot::{TurtleCommand, TurtleState};
use reflex_zenoh::ros2::endpoints::gid_of;

mod common;
use common::{
    all, domain, failed, free_port, launch, official_report, read_mcap, reflex, refused, stderr,
};

fn example() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/turtlebot3-robot/robot.toml")
        .display()
        .to_string()
}

fn node_stats(dir: &Path, node: &str) -> Value {
    let text = std::fs::read_to_string(dir.join("nodes").join(format!("{node}.json")))
        .unwrap_or_else(|e| panic!("{node}.json: {e}"));
    serde_json::from_str(&text).unwrap()
}

/// The fake robot, listening on `port`, 0.3 m short of the arena's +x wall (its inner
/// face at 1.85 m) and facing it: the DQN's constant forward speed takes it into the
/// supervisor's 0.16 m proximity zone in about 20 ticks.
fn fake_robot(port: u16, report: &Path) -> std::process::Child {
    let mut child = reflex()
        .args([
            "fake-turtlebot",
            "--listen",
            &format!("tcp/127.0.0.1:{port}"),
        ])
        .args([
            "--start",
            "1.55,0,0",
            "--odom-hz",
            "100",
            "--scan-hz",
            "20",
            "--report",
        ])
        .arg(report)
        .stdout(Stdio::piped())
        .spawn()
        .expect("reflex runs");
    // It says so once it listens; a failure to start ends the stream instead.
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert!(line.contains("listening"), "fake-turtlebot: {line:?}");
    child
}

#[test]
fn a_graph_drives_a_ros2_robot_through_its_own_topics_with_the_supervisor_in_between() {
    let tmp = tempfile::tempdir().unwrap();
    let (out, report) = (tmp.path().join("run"), tmp.path().join("robot.json"));
    let port = free_port();
    let mut robot = fake_robot(port, &report);
    let connect = format!("link.connect=[\"tcp/127.0.0.1:{port}\"]");
    let graph = example();
    let args = [
        graph.as_str(),
        "--rate",
        "20",
        "--trials",
        "2",
        "--set",
        "robot.max_steps=40",
        "--set",
        "link.mode=\"client\"",
        "--set",
        &connect,
    ];
    // Meanwhile a stranger on the robot's router sends /scan samples that rmw_zenoh would
    // drop: one without the attachment, one that is not a LaserScan.
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stranger = std::thread::spawn({
        let done = done.clone();
        move || send_bad_scans(port, &done)
    });
    let o = launch(&args, &domain("ros2-robot"), &out);
    done.store(true, std::sync::atomic::Ordering::Relaxed);
    let bad_sent = stranger.join().unwrap();
    common::kill(robot.id() as i32, nix::sys::signal::Signal::SIGTERM);
    assert!(robot.wait().unwrap().success());
    assert!(o.status.success(), "{}", stderr(&o));
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    eprintln!("fake robot: {r}");

    // Every command came as rmw_zenoh sends one: the attachment, numbered from 1 without
    // a gap, from one publisher, and a TwistStamped on Jazzy's key.
    let ticks = 80;
    assert!(r["commands"].as_u64().unwrap() >= ticks - 5, "{r}");
    assert_eq!(r["dropped_without_attachment"], 0);
    assert_eq!(r["undecodable"], 0);
    assert_eq!(r["sequence_gaps"], 0);
    assert_eq!(r["first_sequence"], 1);
    assert_eq!(r["gids"].as_array().unwrap().len(), 1);
    // The graph stopped the robot when it ended.
    assert_eq!(r["last_command"], serde_json::json!([0.0, 0.0]));

    // `ros2 node list` / `topic list` would see the link: a node and its three endpoints,
    // with TurtleBot3's own QoS; the command's GID is its token's XXH3-128.
    let tokens: Vec<&str> = r["tokens"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap())
        .collect();
    let find = |part: &str| tokens.iter().find(|t| t.contains(part)).copied();
    assert!(
        find("/0/0/NN/%/%/reflex_link").is_some_and(|t| t.ends_with("reflex_link")),
        "{tokens:?}"
    );
    let cmd = find("/MP/%/%/reflex_link/%cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64/").unwrap_or_else(|| panic!("{tokens:?}"));
    assert!(cmd.ends_with("/::,10:,:,:,,"), "{cmd}");
    let gid: String = gid_of(cmd).iter().map(|b| format!("{b:02x}")).collect();
    assert_eq!(r["gids"][0], gid);
    assert!(
        find("/MS/%/%/reflex_link/%scan/sensor_msgs::msg::dds_::LaserScan_/")
            .is_some_and(|t| t.ends_with("/2::,5:,:,:,,")),
        "{tokens:?}"
    );
    assert!(
        find("/MS/%/%/reflex_link/%odom/nav_msgs::msg::dds_::Odometry_/").is_some(),
        "{tokens:?}"
    );

    // The supervisor kept the robot off the wall: the learner asked for the forward speed
    // near it, and what reached /cmd_vel was a turn on the spot.
    assert!(
        r["max_linear"].as_f64().unwrap() > 0.1,
        "it never drove: {r}"
    );
    assert_eq!(r["bumps"], 0, "{r}");
    assert!(r["nearest"].as_f64().unwrap() > 0.13, "{r}");
    let rec = read_mcap(&out.join("recording.mcap"), true);
    let asked: Vec<TurtleCommand> = all(&rec["/learner/command"]);
    let approved: Vec<TurtleCommand> = all(&rec["/actuator/command"]);
    let stopped = approved
        .iter()
        .filter(|a| {
            a.linear_velocity == 0.0
                && asked
                    .iter()
                    .any(|l| l.header.tick == a.header.tick && l.linear_velocity > 0.1)
        })
        .count();
    assert!(
        stopped > 0,
        "the supervisor never took the forward speed away"
    );

    // The learner's state is the robot's: its odometry's pose, in the arena, and its
    // scan, resampled to the world's 24 beams.
    let states: Vec<TurtleState> = all(&rec["/turtlebot/state"]);
    assert!(states.len() as u64 >= ticks, "{} states", states.len());
    let first = &states[0];
    assert!(
        (first.pose.x - 1.55).abs() < 0.02 && first.pose.y.abs() < 0.02,
        "{:?}",
        first.pose
    );
    assert_eq!(first.beam_count, 24);
    // Straight ahead: the wall's inner face.
    assert!((first.ranges[0] - 0.3).abs() < 0.01, "{}", first.ranges[0]);
    let last = states.last().unwrap();
    let end = &r["pose"];
    let (dx, dy) = (
        last.pose.x - end[0].as_f64().unwrap(),
        last.pose.y - end[1].as_f64().unwrap(),
    );
    assert!(
        dx.hypot(dy) < 0.05,
        "last state {:?}, robot at {end}",
        last.pose
    );
    assert!(!rec["/robot/scan"].is_empty() && !rec["/robot/odom"].is_empty());
    // The official MCAP reader (mcap-ros2-support) decodes the robot's streams with their
    // derived schemas, and the state's standard LaserScan copy.
    let report = official_report(&out.join("recording.mcap"), &[]);
    let odom = &report["channels"]["/robot/odom"];
    assert_eq!(odom["schema"], "reflex_msgs/msg/Odometry", "{odom}");
    assert_eq!(odom["count"], rec["/robot/odom"].len());
    let x = odom["first"]["position"][0].as_f64().unwrap();
    assert!((x - 1.55).abs() < 0.02, "{odom}");
    let rays = report["channels"]["/robot/scan"]["first"]["ranges"]
        .as_array()
        .map(Vec::len);
    assert_eq!(rays, Some(360), "a bounded sequence of the rays in use");
    assert_eq!(
        report["channels"]["/turtlebot/scan"]["schema"],
        "sensor_msgs/msg/LaserScan"
    );

    let link = node_stats(&out, "link");
    let c = &link["counters"];
    assert!(c["imported.robot/scan"].as_u64().unwrap() > 0, "{link}");
    assert!(c["imported.robot/odom"].as_u64().unwrap() > 0, "{link}");
    // What the stranger sent was refused, never published.
    let refused = c["refused.robot/scan"].as_u64().unwrap_or(0);
    assert!(
        bad_sent >= 2 && refused >= 2,
        "{bad_sent} sent, {refused} refused: {link}"
    );
    let recorded = rec["/robot/scan"].len() as u64;
    assert!(
        recorded <= r["scan_sent"].as_u64().unwrap(),
        "{recorded} scans recorded"
    );
}

/// Sends, every 100 ms until `done`, a /scan sample without an attachment and one with an
/// attachment whose payload is not a LaserScan; returns how many were sent.
fn send_bad_scans(port: u16, done: &std::sync::atomic::AtomicBool) -> u64 {
    use reflex_zenoh::ros2::{LASER_SCAN, RmwAttachment, data_key};
    use zenoh::Wait;
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"client\"").unwrap();
    c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .unwrap();
    let session = zenoh::open(c).wait().unwrap();
    let key = data_key(0, "/scan", &LASER_SCAN);
    let attachment = RmwAttachment {
        sequence: 1,
        timestamp_ns: 0,
        gid: [7; 16],
    };
    let mut sent = 0;
    while !done.load(std::sync::atomic::Ordering::Relaxed) {
        session
            .put(&key, vec![0u8, 1, 0, 0, 1, 2, 3])
            .wait()
            .unwrap();
        session
            .put(&key, vec![0u8, 1, 0, 0, 9])
            .attachment(attachment.encode().to_vec())
            .wait()
            .unwrap();
        sent += 2;
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let _ = session.close().wait();
    sent
}

#[test]
fn a_robot_that_sends_nothing_fails_the_start_naming_the_topic_and_the_router() {
    let tmp = tempfile::tempdir().unwrap();
    let port = free_port();
    let connect = format!("link.connect=[\"tcp/127.0.0.1:{port}\"]");
    let graph = example();
    let args = [
        graph.as_str(),
        "--set",
        "link.peer_timeout_s=1",
        "--set",
        &connect,
    ];
    let e = failed(&launch(
        &args,
        &domain("ros2-no-robot"),
        &tmp.path().join("run"),
    ));
    assert!(
        e.contains("nothing on 0/scan/sensor_msgs::msg::dds_::LaserScan_/RIHS01_")
            && e.contains(&format!("tcp/127.0.0.1:{port}"))
            && e.contains("rmw_zenohd"),
        "{e}"
    );
}

#[test]
fn a_ros_type_the_link_does_not_carry_is_named_before_anything_starts() {
    let text = std::fs::read_to_string(example())
        .unwrap()
        .replace("sensor_msgs/msg/LaserScan", "sensor_msgs/msg/PointCloud2");
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("bad.toml");
    std::fs::write(&path, text).unwrap();
    let e = refused(reflex().arg("check").arg(&path));
    assert!(
        e.contains("ros2.subscribe[0].ros_type")
            && e.contains("PointCloud2")
            && e.contains("nav_msgs/msg/Odometry"),
        "{e}"
    );
}
