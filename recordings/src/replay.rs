//! Replay: a recording's streams published back into iceoryx2 under their original topic
//! names and sample types, with their original headers, so a learner, supervisor or
//! recorder can run against recorded data in place of the simulation.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use std::collections::BTreeMap;
use std::sync::Arc;

use reflex_runtime::message::{MessageType, cdr};
use reflex_runtime::node::create_ipc_node;
use reflex_runtime::raw_topic::RawPublisher;
use reflex_runtime::topic::TopicSpec;
use reflex_runtime::topics;

use crate::recorder_node::MCAP_FILE;
use crate::ros::{self, Decoded};

/// The limits a replayed topic is opened with: those `known` gives for it (a running
/// graph opens it with the same), or for a topic this build does not define, a lossy
/// control stream's.
fn replay_spec(topic: &str, known: &[TopicSpec]) -> TopicSpec {
    let known = known.iter().find(|s| s.name == topic).copied();
    topics::spec(topic).copied().or(known).unwrap_or_else(|| {
        // Leaked once per replayed topic, for the life of the replay process.
        topics::control_stream(Box::leak(topic.to_string().into_boxed_str()), 1)
    })
}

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
    /// The limits of the topics this binary declares (its catalogue's): a replayed topic
    /// must be opened with the limits a running graph opens it with.
    pub specs: Vec<TopicSpec>,
    /// Replay even into a domain where a graph is running. Its control and safety topics
    /// ([`never_into_a_running_graph`]) are still never replayed there.
    pub into_running_graph: bool,
}

/// Topics a replay never publishes into a running graph: the launcher's (`graph/*`), the
/// one only the supervisor may command the actuators on, and the operators' e-stop.
pub fn never_into_a_running_graph(topic: &str) -> bool {
    topic.starts_with("graph/")
        || topic == reflex_runtime::actuation::ACTUATOR_COMMAND.name
        || topic == reflex_runtime::topics::SAFETY_ESTOP.name()
}

/// How long a replay waits for a running graph's launcher to answer.
const RUNNING_GRAPH_PROBE: Duration = Duration::from_secs(1);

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
    /// Where and why the file stopped being readable (cut short by a killed recorder,
    /// a corrupted chunk), if it did; what was readable before was replayed.
    pub truncated: Option<String>,
    /// Schemas recorded with another version's definition (see [`Recording`]).
    pub other_definitions: Vec<String>,
    /// Recorded topics left out because a graph is running in the domain
    /// ([`never_into_a_running_graph`]).
    pub withheld: Vec<String>,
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
    /// A graph is running in the domain, and the replay was not asked to go into it.
    #[error(
        "a graph is running in domain {domain:?} (see `reflex ps --domain {domain}`): its nodes would take recorded samples for their own; replay into another domain, or pass --into-running-graph"
    )]
    GraphRunning {
        /// The domain.
        domain: String,
    },
    /// A topic asked for is one a replay never publishes into a running graph.
    #[error(
        "{topic:?} is never replayed into a running graph (domain {domain:?}): only the launcher, the safety supervisor and operators publish the graph's control, actuator command and e-stop topics"
    )]
    Protected {
        /// The domain.
        domain: String,
        /// The topic asked for.
        topic: String,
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

/// A recording's messages, decoded, in sample-time order.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// The messages, each with its topic (relative: `trailer/state`) and type.
    pub messages: Vec<Decoded>,
    /// Where and why the file stopped being readable (cut short by a killed recorder, a
    /// corrupted chunk), if it did; what was readable before is here.
    pub truncated: Option<String>,
    /// Schemas whose recorded definition is not this reflex's (a recording made by another
    /// version): their messages were decoded with this version's layout.
    pub other_definitions: Vec<String>,
}

/// Whether a channel of a built-in type was recorded with another layout of it.
fn other_layout(schema_name: &str, recorded: &MessageType) -> bool {
    ros::known_type(schema_name).is_some_and(|t| t.layout_hash() != recorded.layout_hash())
}

/// Records at least this long are read from any file; past it (and 64 times the file's
/// size) a record's length is taken as corruption.
pub const MAX_RECORD_BYTES: u64 = 256 << 20;

/// Reads and decodes every message of an MCAP recording, tolerating a file cut short or
/// damaged: what is readable is returned, and [`Recording::truncated`] says where and why
/// reading stopped.
pub fn read_recording(file: &Path) -> Result<Recording, ReplayError> {
    let read_err = |reason: String| ReplayError::Read {
        path: file.to_path_buf(),
        reason,
    };
    // A device or a directory given by mistake is refused, not read until memory runs out.
    match std::fs::metadata(file) {
        Ok(m) if m.is_file() => {}
        Ok(_) => return Err(read_err("not a regular file".into())),
        Err(e) => return Err(read_err(e.to_string())),
    }
    let bytes = std::fs::read(file).map_err(|e| read_err(e.to_string()))?;
    let (mut recording, read) = decode_stream(&bytes, &read_err)?;
    // A damaged record can hide a whole chunk from a linear reader and leave the rest of
    // the file well-formed (a flipped opcode bit did, when fuzzed): the summary's count
    // tells.
    let indexed = mcap::Summary::read(&bytes)
        .ok()
        .flatten()
        .and_then(|s| s.stats)
        .map(|s| s.message_count);
    if let (None, Some(n)) = (&recording.truncated, indexed) {
        if read < n {
            recording.truncated = Some(format!(
                "{read} of the {n} messages its summary counts: a damaged part of the file was skipped"
            ));
        }
    }
    // The recorder writes topic by topic each poll; replay in sample-time order. The sort
    // is stable, so each topic keeps its recorded order.
    recording.messages.sort_by_key(|d| d.header().timestamp_ns);
    Ok(recording)
}

/// Decodes the messages of `bytes` in file order, up to where the file stops being
/// readable; also returns how many messages the stream held (standard-type copies
/// included).
fn decode_stream(
    bytes: &[u8],
    read_err: &dyn Fn(String) -> ReplayError,
) -> Result<(Recording, u64), ReplayError> {
    // Chunk CRCs checked first, and no record longer than the file could hold even
    // compressed: a corrupted length is an error, never an allocation of exabytes (as
    // `mcap::MessageStream`, which sets no such limit inside chunks, tried when fuzzed).
    let limit = usize::try_from(
        (bytes.len() as u64)
            .saturating_mul(64)
            .max(MAX_RECORD_BYTES),
    )
    .unwrap_or(usize::MAX);
    let stream = mcap::io::MessageReader::new_with_options(
        std::io::Cursor::new(bytes),
        // The end magic is expected: a file cut at a record boundary (a killed recorder's,
        // or a copy cut short) then says so after its last message, instead of reading as
        // complete, as it did when fuzzed.
        mcap::sans_io::LinearReaderOptions::default()
            // Before any of a chunk's messages is handed out: a corrupted chunk yields
            // none, rather than made-up messages and then the error.
            .with_validate_chunk_crcs(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(limit),
    );
    let mut read = 0u64;
    let mut messages: Vec<Decoded> = Vec::new();
    let mut truncated = None;
    let mut other_definitions: Vec<String> = Vec::new();
    let mut types: BTreeMap<u16, Arc<MessageType>> = BTreeMap::new();
    for m in stream {
        // Whatever stops the reading (a cut, a corrupted chunk or message), everything
        // before it is replayed, and the summary says where it stopped.
        let stop = |why: String| {
            let last = messages.last().map(|d: &Decoded| d.header().timestamp_ns);
            Some(format!(
                "message {}{}: {why}",
                messages.len() + 1,
                last.map_or(String::new(), |t| format!(" (after sample time {t} ns)"))
            ))
        };
        let m = match m {
            Ok(m) => {
                read += 1;
                m
            }
            Err(e @ mcap::McapError::BadMagic) if messages.is_empty() => {
                return Err(read_err(format!("not an MCAP file ({e})")));
            }
            Err(e) => {
                truncated = stop(e.to_string());
                break;
            }
        };
        let Some(schema) = m.channel.schema.as_ref() else {
            continue;
        };
        // Standard-type copies of a stream (LaserScan, Odometry of `turtlebot/state`) are
        // for other tools; the lossless reflex channel is the one read back.
        if !m.channel.metadata.contains_key(ros::MESSAGE_TYPE_KEY)
            && ros::known_type(&schema.name).is_none()
        {
            continue;
        }
        let ty = match types.get(&m.channel.id) {
            Some(t) => t.clone(),
            None => match ros::channel_type(&schema.name, &m.channel.metadata) {
                Ok(t) => {
                    if other_layout(&schema.name, &t) && !other_definitions.contains(&schema.name) {
                        other_definitions.push(schema.name.clone());
                    }
                    types.insert(m.channel.id, t.clone());
                    t
                }
                Err(e) => {
                    truncated = stop(format!("{}: {e}", m.channel.topic));
                    break;
                }
            },
        };
        let bytes = match cdr::decode(&ty, &m.data) {
            Ok(b) => b,
            Err(e) => {
                truncated = stop(format!("{}: {e}", m.channel.topic));
                break;
            }
        };
        let topic = m.channel.topic.trim_start_matches('/').to_string();
        messages.push(Decoded::new(topic, ty, bytes));
    }
    Ok((
        Recording {
            messages,
            truncated,
            other_definitions,
        },
        read,
    ))
}

/// Replays `file` (an MCAP recording) with `options`.
pub fn replay(file: &Path, options: &ReplayOptions) -> Result<ReplaySummary, ReplayError> {
    let Recording {
        messages,
        truncated,
        other_definitions,
    } = read_recording(file)?;

    let available: BTreeSet<String> = messages.iter().map(|d| d.topic.to_string()).collect();
    let running = reflex_runtime::ps::request_table(&options.domain, RUNNING_GRAPH_PROBE).is_ok();
    if running && !options.into_running_graph {
        return Err(ReplayError::GraphRunning {
            domain: options.domain.clone(),
        });
    }
    let guarded = |t: &str| running && never_into_a_running_graph(t);
    if let Some(t) = options.topics.iter().find(|t| guarded(t)) {
        return Err(ReplayError::Protected {
            domain: options.domain.clone(),
            topic: t.clone(),
        });
    }
    let withheld: Vec<String> = available.iter().filter(|t| guarded(t)).cloned().collect();
    let wanted: BTreeSet<String> = if options.topics.is_empty() {
        available.iter().filter(|t| !guarded(t)).cloned().collect()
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
    let mut publishers: BTreeMap<String, RawPublisher> = BTreeMap::new();
    for d in &messages {
        if !wanted.contains(&*d.topic) || publishers.contains_key(&*d.topic) {
            continue;
        }
        let spec = replay_spec(&d.topic, &options.specs);
        let p = RawPublisher::open(&ipc, &options.domain, &spec, d.message_type())
            .map_err(|e| publish_err(e.to_string()))?;
        publishers.insert(d.topic.to_string(), p);
    }

    // Bounded wait for the consumers: a sample published before anyone subscribes is gone.
    let deadline = Instant::now() + options.wait_for_subscribers;
    let unsubscribed = loop {
        let missing: Vec<String> = publishers
            .values()
            .filter(|p| p.subscribers() == 0)
            .map(|p| p.topic().to_string())
            .collect();
        if missing.is_empty() || Instant::now() >= deadline {
            break missing;
        }
        std::thread::sleep(Duration::from_millis(10));
    };

    let started = Instant::now();
    let first = messages.first().map_or(0, |d| d.header().timestamp_ns);
    let mut published = 0;
    for d in messages {
        let Some(p) = publishers.get_mut(&*d.topic) else {
            continue;
        };
        if let Pace::Speed(speed) = options.pace {
            let offset = d.header().timestamp_ns.saturating_sub(first) as f64 / speed;
            let due = started + Duration::from_secs_f64(offset * 1e-9);
            let now = Instant::now();
            if due > now {
                // Pacing a replay, not waiting for a process.
                std::thread::sleep(due - now);
            }
        }
        p.publish(d.bytes())
            .map_err(|e| publish_err(e.to_string()))?;
        published += 1;
    }
    Ok(ReplaySummary {
        file: file.to_path_buf(),
        published,
        topics: wanted.into_iter().collect(),
        unsubscribed,
        truncated,
        other_definitions,
        withheld: if options.topics.is_empty() {
            withheld
        } else {
            Vec::new()
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mcap_file::McapRecording;
    use reflex_runtime::message::Described;
    use reflex_runtime::samples::TrialResult;

    fn one_state(path: &Path, ty: &MessageType) {
        let mut f = McapRecording::create(path).unwrap();
        let ch = ros::add_channel(&mut f, "world/trials", ty).unwrap();
        let s = TrialResult {
            trial: 4,
            ..TrialResult::default()
        };
        let bytes = reflex_runtime::message::bytes_of(&s);
        f.write(ch, 0, 1, &cdr::encode(ty, bytes).unwrap()).unwrap();
        f.finish().unwrap();
    }

    #[test]
    fn a_recording_made_with_another_layout_is_named_and_read_by_its_own() {
        let dir = tempfile_dir();
        let current = dir.join("current.mcap");
        one_state(&current, TrialResult::message_type());
        let r = read_recording(&current).unwrap();
        assert!(r.other_definitions.is_empty());
        assert_eq!(r.messages[0].get::<TrialResult>().unwrap().trial, 4);
        // Same bytes, a field renamed: another layout of the type, read by its own
        // description.
        let mut renamed = TrialResult::message_type().clone();
        renamed.fields[1].name = "attempt".into();
        renamed.fields[1].ros_name = "attempt".into();
        let old = dir.join("old.mcap");
        one_state(&old, &renamed);
        let r = read_recording(&old).unwrap();
        assert_eq!(r.other_definitions, ["reflex_msgs/msg/TrialResult"]);
        assert_eq!(r.messages[0].json()["attempt"], 4);
        let _ = std::fs::remove_dir_all(dir);
    }

    fn tempfile_dir() -> PathBuf {
        let d = std::env::temp_dir().join(format!("reflex-replay-test-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }
}
