//! Replay: a recording's streams published back into iceoryx2 under their original topic
//! names and sample types, with their original headers, so a learner, supervisor or
//! recorder can run against recorded data in place of the simulation.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use reflex_runtime::node::create_ipc_node;
use reflex_runtime::samples::Stamped;
use reflex_runtime::topic::{Topic, TopicPublisher};
use reflex_runtime::topics;

use crate::recorder_node::MCAP_FILE;
use crate::ros::{self, RecordedSample};

/// Source index replay publishers claim; the original source node stays in each header.
const REPLAY_SOURCE: u32 = 1 << 20;

/// How to pace a replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pace {
    /// Keep the recorded spacing, sped up by this factor.
    Speed(f64),
    /// No waiting between messages.
    AsFastAsPossible,
}

/// What to replay and where.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayOptions {
    /// The iceoryx2 domain to publish into.
    pub domain: String,
    /// Pacing.
    pub pace: Pace,
    /// Topics to replay (relative names); empty means all recorded ones.
    pub topics: Vec<String>,
    /// How long to wait for every replayed topic to have a subscriber before starting.
    pub wait_for_subscribers: Duration,
}

/// What a replay did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReplaySummary {
    /// The MCAP file read.
    pub file: PathBuf,
    /// Messages published.
    pub published: u64,
    /// Topics replayed.
    pub topics: Vec<String>,
    /// Replayed topics that had no subscriber when the replay started.
    pub unsubscribed: Vec<String>,
    /// Whether the file ended early (a recorder that was killed); what was readable was
    /// replayed.
    pub truncated: bool,
    /// Schemas recorded with another version's definition (see [`Recording`]).
    pub other_definitions: Vec<String>,
}

/// Why a replay failed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file could not be read.
    #[error("cannot read {path}: {reason}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A requested topic is not in the recording.
    #[error("{path} has no topic {topic:?}; it has {available:?}")]
    UnknownTopic {
        /// The file.
        path: PathBuf,
        /// The topic asked for.
        topic: String,
        /// What the file has.
        available: Vec<String>,
    },
    /// Publishing failed.
    #[error("replay into domain {domain:?}: {reason}")]
    Publish {
        /// The domain.
        domain: String,
        /// Why.
        reason: String,
    },
}

/// `dir/recording.mcap` for a run directory, the path itself for a file.
pub fn recording_path(target: &Path) -> PathBuf {
    if target.is_dir() {
        target.join(MCAP_FILE)
    } else {
        target.to_path_buf()
    }
}

struct Publishers {
    domain: String,
    state: Option<TopicPublisher<reflex_runtime::samples::TrailerState>>,
    learner: Option<TopicPublisher<reflex_runtime::samples::SteeringCommand>>,
    command: Option<TopicPublisher<reflex_runtime::samples::ActuatorCommand>>,
    applied: Option<TopicPublisher<reflex_runtime::samples::AppliedActuation>>,
    trials: Option<TopicPublisher<reflex_runtime::samples::TrialResult>>,
    status: Option<TopicPublisher<reflex_runtime::samples::NodeStatus>>,
    control: Option<TopicPublisher<reflex_runtime::samples::GraphControl>>,
    partition: Option<TopicPublisher<reflex_runtime::samples::LearnerPartition>>,
    safety: Option<TopicPublisher<reflex_runtime::samples::SafetyEvent>>,
    estop: Option<TopicPublisher<reflex_runtime::samples::EStop>>,
    // Last: dropped after the ports it made.
    ipc: iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
}

fn open<T: Stamped>(
    p: &Publishers,
    wanted: &BTreeSet<String>,
    topic: &Topic<T>,
) -> Result<Option<TopicPublisher<T>>, ReplayError> {
    if !wanted.contains(topic.spec.name) {
        return Ok(None);
    }
    TopicPublisher::open(&p.ipc, &p.domain, topic, REPLAY_SOURCE)
        .map(Some)
        .map_err(|e| ReplayError::Publish {
            domain: p.domain.clone(),
            reason: e.to_string(),
        })
}

impl Publishers {
    fn subscribers(&self) -> Vec<(&'static str, usize)> {
        let mut v = Vec::new();
        macro_rules! count {
            ($($f:ident),*) => {$(
                if let Some(p) = &self.$f {
                    v.push((p.topic(), p.subscribers()));
                }
            )*};
        }
        count!(
            state, learner, command, applied, trials, status, control, partition, safety, estop
        );
        v
    }

    fn publish(&mut self, sample: RecordedSample) -> Result<bool, String> {
        let sent = match sample {
            RecordedSample::TrailerState(s) => self.state.as_mut().map(|p| p.publish_recorded(s)),
            RecordedSample::SteeringCommand(s) => {
                self.learner.as_mut().map(|p| p.publish_recorded(s))
            }
            RecordedSample::ActuatorCommand(s) => {
                self.command.as_mut().map(|p| p.publish_recorded(s))
            }
            RecordedSample::AppliedActuation(s) => {
                self.applied.as_mut().map(|p| p.publish_recorded(s))
            }
            RecordedSample::TrialResult(s) => self.trials.as_mut().map(|p| p.publish_recorded(s)),
            RecordedSample::NodeStatus(s) => self.status.as_mut().map(|p| p.publish_recorded(s)),
            RecordedSample::GraphControl(s) => self.control.as_mut().map(|p| p.publish_recorded(s)),
            RecordedSample::SafetyEvent(s) => self.safety.as_mut().map(|p| p.publish_recorded(s)),
            RecordedSample::EStop(s) => self.estop.as_mut().map(|p| p.publish_recorded(s)),
            RecordedSample::LearnerPartition(s) => {
                self.partition.as_mut().map(|p| p.publish_recorded(*s))
            }
            // Replay feeds trailer graphs; navigation and TurtleBot3 streams are not replayed.
            RecordedSample::NavState(_)
            | RecordedSample::TdLearnerStatus(_)
            | RecordedSample::TurtleState(_)
            | RecordedSample::DqnLearnerStatus(_) => None,
        };
        match sent {
            None => Ok(false),
            Some(r) => r.map(|_| true).map_err(|e| e.to_string()),
        }
    }
}

/// A recording's messages, decoded, in sample-time order.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// `(topic, sample)` pairs, topics relative (`trailer/state`).
    pub messages: Vec<(String, RecordedSample)>,
    /// Whether the file ended early (a recorder that was killed); what was readable is here.
    pub truncated: bool,
    /// Schemas whose recorded definition is not this reflex's (a recording made by another
    /// version): their messages were decoded with this version's layout.
    pub other_definitions: Vec<String>,
}

/// The current definition of a reflex schema, if `name` is one.
fn current_definition(name: &str) -> Option<&'static str> {
    ros::definitions().find(|(n, _)| *n == name).map(|(_, d)| d)
}

/// Reads and decodes every message of an MCAP recording, tolerating a file cut short.
pub fn read_recording(file: &Path) -> Result<Recording, ReplayError> {
    let read_err = |reason: String| ReplayError::Read {
        path: file.to_path_buf(),
        reason,
    };
    let bytes = std::fs::read(file).map_err(|e| read_err(e.to_string()))?;
    let stream =
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(|e| read_err(format!("not an MCAP file ({e})")))?;
    let mut messages: Vec<(String, RecordedSample)> = Vec::new();
    let mut truncated = false;
    let mut other_definitions: Vec<String> = Vec::new();
    for m in stream {
        let m = match m {
            Ok(m) => m,
            Err(_) => {
                // A recorder killed mid-run: everything before the cut is replayed.
                truncated = true;
                break;
            }
        };
        let Some(schema) = m.channel.schema.as_ref() else {
            continue;
        };
        // Standard-type copies of a stream (LaserScan, Odometry of `turtlebot/state`) are
        // for other tools; the lossless reflex_msgs channel is the one read back.
        if !schema.name.starts_with("reflex_msgs/") {
            continue;
        }
        if current_definition(&schema.name).is_some_and(|d| d.as_bytes() != &schema.data[..])
            && !other_definitions.contains(&schema.name)
        {
            other_definitions.push(schema.name.clone());
        }
        let sample = ros::decode(&schema.name, &m.data)
            .map_err(|e| read_err(format!("{}: {e}", m.channel.topic)))?;
        let topic = m.channel.topic.trim_start_matches('/').to_string();
        messages.push((topic, sample));
    }
    // The recorder writes topic by topic each poll; replay in sample-time order. The sort
    // is stable, so each topic keeps its recorded order.
    messages.sort_by_key(|(_, s)| s.header().timestamp_ns);
    Ok(Recording {
        messages,
        truncated,
        other_definitions,
    })
}

/// Replays `file` (an MCAP recording) with `options`.
pub fn replay(file: &Path, options: &ReplayOptions) -> Result<ReplaySummary, ReplayError> {
    let Recording {
        messages,
        truncated,
        other_definitions,
    } = read_recording(file)?;

    let available: BTreeSet<String> = messages.iter().map(|(t, _)| t.clone()).collect();
    let wanted: BTreeSet<String> = if options.topics.is_empty() {
        available.clone()
    } else {
        let mut w = BTreeSet::new();
        for t in &options.topics {
            if !available.contains(t) {
                return Err(ReplayError::UnknownTopic {
                    path: file.to_path_buf(),
                    topic: t.clone(),
                    available: available.iter().cloned().collect(),
                });
            }
            w.insert(t.clone());
        }
        w
    };

    let publish_err = |reason: String| ReplayError::Publish {
        domain: options.domain.clone(),
        reason,
    };
    let ipc = create_ipc_node(&format!("{}/replay", options.domain))
        .map_err(|e| publish_err(e.to_string()))?;
    let mut p = Publishers {
        domain: options.domain.clone(),
        state: None,
        learner: None,
        command: None,
        applied: None,
        trials: None,
        status: None,
        control: None,
        partition: None,
        safety: None,
        estop: None,
        ipc,
    };
    p.state = open(&p, &wanted, &topics::TRAILER_STATE)?;
    p.learner = open(&p, &wanted, &topics::LEARNER_COMMAND)?;
    p.command = open(&p, &wanted, &topics::ACTUATOR_COMMAND)?;
    p.applied = open(&p, &wanted, &topics::ACTUATOR_APPLIED)?;
    p.trials = open(&p, &wanted, &topics::WORLD_TRIALS)?;
    p.status = open(&p, &wanted, &topics::GRAPH_STATUS)?;
    p.control = open(&p, &wanted, &topics::GRAPH_CONTROL)?;
    p.partition = open(&p, &wanted, &topics::LEARNER_PARTITION)?;
    p.safety = open(&p, &wanted, &topics::SAFETY_EVENTS)?;
    p.estop = open(&p, &wanted, &topics::SAFETY_ESTOP)?;

    // Bounded wait for the consumers: a sample published before anyone subscribes is gone.
    let deadline = Instant::now() + options.wait_for_subscribers;
    let unsubscribed = loop {
        let missing: Vec<String> = p
            .subscribers()
            .into_iter()
            .filter(|(_, n)| *n == 0)
            .map(|(t, _)| t.to_string())
            .collect();
        if missing.is_empty() || Instant::now() >= deadline {
            break missing;
        }
        std::thread::sleep(Duration::from_millis(10));
    };

    let started = Instant::now();
    let first = messages.first().map_or(0, |(_, s)| s.header().timestamp_ns);
    let mut published = 0;
    for (_, sample) in messages {
        if let Pace::Speed(speed) = options.pace {
            let offset = sample.header().timestamp_ns.saturating_sub(first) as f64 / speed;
            let due = started + Duration::from_secs_f64(offset * 1e-9);
            let now = Instant::now();
            if due > now {
                // Pacing a replay, not waiting for a process.
                std::thread::sleep(due - now);
            }
        }
        if p.publish(sample).map_err(publish_err)? {
            published += 1;
        }
    }
    Ok(ReplaySummary {
        file: file.to_path_buf(),
        published,
        topics: wanted.into_iter().collect(),
        unsubscribed,
        truncated,
        other_definitions,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mcap_file::McapRecording;
    use crate::ros::RosMessage;
    use reflex_runtime::samples::TrailerState;

    fn one_state(path: &Path, definition: &str) {
        let mut f = McapRecording::create(path).unwrap();
        let ch = f
            .add_topic("/trailer/state", TrailerState::SCHEMA_NAME, definition)
            .unwrap();
        let s = TrailerState {
            trial: 4,
            ..TrailerState::default()
        };
        f.write(ch, 0, 1, &s.to_cdr().unwrap()).unwrap();
        f.finish().unwrap();
    }

    #[test]
    fn a_recording_made_with_another_definition_is_named() {
        let dir = tempfile_dir();
        let current = dir.join("current.mcap");
        one_state(&current, TrailerState::DEFINITION);
        let r = read_recording(&current).unwrap();
        assert!(r.other_definitions.is_empty());
        let old = dir.join("old.mcap");
        one_state(&old, "uint32 trial\n");
        let r = read_recording(&old).unwrap();
        assert_eq!(r.other_definitions, ["reflex_msgs/msg/TrailerState"]);
        assert!(matches!(&r.messages[0].1, RecordedSample::TrailerState(s) if s.trial == 4));
        let _ = std::fs::remove_dir_all(dir);
    }

    fn tempfile_dir() -> PathBuf {
        let d = std::env::temp_dir().join(format!("reflex-replay-test-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }
}
