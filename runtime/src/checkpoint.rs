//! Versioned learner checkpoints: a learner's whole state in one JSON file.
//!
//! A checkpoint is an envelope around the learner's serde state:
//!
//! ```json
//! { "format": "reflex-checkpoint", "learner": "hougen", "version": 1,
//!   "written_by": "reflex 0.1.0", "trials": 500, "state_crc32": 1234567890,
//!   "state": { ... } }
//! ```
//!
//! `learner` names the state's type and `version` its layout. A build reads the versions it
//! knows and rejects the rest with a message that says which version the file has and which
//! this build reads, instead of guessing at a layout it does not understand.
//!
//! `state_crc32` is the CRC-32 of the state in canonical form (compact JSON, keys sorted):
//! a flipped bit or an edited number is refused, not read as a slightly different learner.
//! A file without it (written before it existed) is read unchecked. Whether the state fits
//! the graph (a table's size, a network's widths) is the learner's check, after this.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// The `format` field of every checkpoint.
pub const CHECKPOINT_FORMAT: &str = "reflex-checkpoint";

/// A learner state that can be checkpointed.
pub trait Checkpointable: Serialize + DeserializeOwned {
    /// The `learner` field: which state type this is.
    const KIND: &'static str;
    /// The state layout's version; bump it when the serialized layout changes.
    const VERSION: u32;
    /// Trials learned so far, recorded in the envelope for people and tools.
    fn trials_learned(&self) -> u32;
}

/// Why a checkpoint could not be written or read. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file could not be read or written.
    #[error("checkpoint {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not a reflex checkpoint.
    #[error("{path} is not a reflex checkpoint: {reason}")]
    NotACheckpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The checkpoint holds another learner's state.
    #[error("checkpoint {path} holds a {found:?} learner, not {expected:?}")]
    WrongLearner {
        /// The file.
        path: PathBuf,
        /// Its `learner` field.
        found: String,
        /// What the caller wanted.
        expected: &'static str,
    },
    /// The checkpoint's layout version is not the one this build reads.
    #[error(
        "checkpoint {path} has {learner:?} state version {found} (written by {written_by}); this build reads version {supported}{hint}"
    )]
    UnsupportedVersion {
        /// The file.
        path: PathBuf,
        /// Its `learner` field.
        learner: String,
        /// Its `version` field.
        found: u32,
        /// The version this build reads.
        supported: u32,
        /// Its `written_by` field.
        written_by: String,
        /// Advice.
        hint: &'static str,
    },
    /// The state does not match the layout its version promises.
    #[error("checkpoint {path}: state does not match {learner:?} version {version}: {reason}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// Its `learner` field.
        learner: String,
        /// Its `version` field.
        version: u32,
        /// The deserializer's message, naming the field.
        reason: String,
    },
}

/// The most a checkpoint file may hold: far beyond any learner's state, short of a
/// device or a stray file that would exhaust memory.
pub const MAX_CHECKPOINT_BYTES: u64 = 1 << 30;

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Envelope<S> {
    format: String,
    learner: String,
    version: u32,
    written_by: String,
    trials: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    state_crc32: Option<u32>,
    state: S,
}

/// The CRC-32 of `state` in canonical form: compact JSON of the parsed value, whose maps
/// are sorted by key (and whose numbers print back exactly as they were read).
fn state_crc32(state: &serde_json::Value) -> u32 {
    crc32fast::hash(&serde_json::to_vec(state).unwrap_or_default())
}

/// What a checkpoint file says about itself, without decoding the state.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CheckpointInfo {
    /// The `learner` field.
    pub learner: String,
    /// The `version` field.
    pub version: u32,
    /// The `written_by` field.
    pub written_by: String,
    /// Trials learned when it was written.
    pub trials: u32,
}

/// Writes `state` to `path` atomically (a temporary file renamed over the target), so a
/// reader never sees half a checkpoint.
pub fn save<T: Checkpointable>(path: &Path, state: &T) -> Result<(), CheckpointError> {
    let io = |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    };
    let state_value =
        serde_json::to_value(state).map_err(|e| io(std::io::Error::other(e.to_string())))?;
    let envelope = Envelope {
        format: CHECKPOINT_FORMAT.into(),
        learner: T::KIND.into(),
        version: T::VERSION,
        written_by: concat!("reflex ", env!("CARGO_PKG_VERSION")).into(),
        trials: state.trials_learned(),
        state_crc32: Some(state_crc32(&state_value)),
        state: state_value,
    };
    let text = serde_json::to_string_pretty(&envelope)
        .map_err(|e| io(std::io::Error::other(e.to_string())))?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, text).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

fn read_envelope(path: &Path) -> Result<Envelope<serde_json::Value>, CheckpointError> {
    let io = |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    };
    let meta = std::fs::metadata(path).map_err(io)?;
    if !meta.is_file() || meta.len() > MAX_CHECKPOINT_BYTES {
        return Err(CheckpointError::NotACheckpoint {
            path: path.to_path_buf(),
            reason: if meta.is_file() {
                format!("{} bytes, more than {MAX_CHECKPOINT_BYTES}", meta.len())
            } else {
                "not a regular file".into()
            },
        });
    }
    let text = std::fs::read_to_string(path).map_err(io)?;
    let value: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| CheckpointError::NotACheckpoint {
            path: path.to_path_buf(),
            reason: format!("not JSON ({e})"),
        })?;
    if value.get("format").and_then(|f| f.as_str()) != Some(CHECKPOINT_FORMAT) {
        return Err(CheckpointError::NotACheckpoint {
            path: path.to_path_buf(),
            reason: format!("no \"format\": \"{CHECKPOINT_FORMAT}\" field"),
        });
    }
    let envelope: Envelope<serde_json::Value> =
        serde_json::from_value(value).map_err(|e| CheckpointError::NotACheckpoint {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
    if let Some(written) = envelope.state_crc32 {
        let found = state_crc32(&envelope.state);
        if found != written {
            return Err(CheckpointError::Corrupt {
                path: path.to_path_buf(),
                learner: envelope.learner,
                version: envelope.version,
                reason: format!(
                    "the state's CRC-32 is {found}, the file says {written}: it changed after it was written"
                ),
            });
        }
    }
    Ok(envelope)
}

/// Reads a checkpoint's envelope.
pub fn info(path: &Path) -> Result<CheckpointInfo, CheckpointError> {
    let e = read_envelope(path)?;
    Ok(CheckpointInfo {
        learner: e.learner,
        version: e.version,
        written_by: e.written_by,
        trials: e.trials,
    })
}

/// Reads a `T` checkpoint, rejecting other learners and other layout versions by name.
pub fn load<T: Checkpointable>(path: &Path) -> Result<T, CheckpointError> {
    let e = read_envelope(path)?;
    if e.learner != T::KIND {
        return Err(CheckpointError::WrongLearner {
            path: path.to_path_buf(),
            found: e.learner,
            expected: T::KIND,
        });
    }
    if e.version != T::VERSION {
        return Err(CheckpointError::UnsupportedVersion {
            path: path.to_path_buf(),
            learner: e.learner,
            found: e.version,
            supported: T::VERSION,
            written_by: e.written_by,
            hint: if e.version > T::VERSION {
                "; it was written by a newer reflex: upgrade to read it"
            } else {
                "; retrain, or read it with the reflex that wrote it"
            },
        });
    }
    serde_json::from_value(e.state).map_err(|err| CheckpointError::Corrupt {
        path: path.to_path_buf(),
        learner: T::KIND.into(),
        version: e.version,
        reason: err.to_string(),
    })
}

/// A copy of some learner's state, ready to be written: what a role hands the framework,
/// whatever its state type.
pub trait SavedState: Send + 'static {
    /// Writes it to `path` (atomically; see [`save`]).
    fn save_to(&self, path: &Path) -> Result<(), CheckpointError>;
    /// Trials learned, as the envelope records it.
    fn trials(&self) -> u32;
}

impl<T: Checkpointable + Send + 'static> SavedState for T {
    fn save_to(&self, path: &Path) -> Result<(), CheckpointError> {
        save(path, self)
    }
    fn trials(&self) -> u32 {
        self.trials_learned()
    }
}

impl SavedState for Box<dyn SavedState> {
    fn save_to(&self, path: &Path) -> Result<(), CheckpointError> {
        (**self).save_to(path)
    }
    fn trials(&self) -> u32 {
        (**self).trials()
    }
}

/// Writes checkpoints on a background thread, so that a control loop never waits on the
/// disk. The thread runs under the normal scheduler even when the loop is realtime.
///
/// [`submit`](Self::submit) hands over a copy of the state and returns at once. It waits in
/// a one-slot queue; a newer copy replaces one still waiting there, so a disk slower than
/// the trials costs intermediate checkpoints, never freshness: the next write is always
/// of the newest state. [`finish`](Self::finish) waits and writes the final state.
#[derive(Debug)]
pub struct CheckpointWriter<T: SavedState> {
    path: PathBuf,
    queue: Option<crossbeam_channel::Sender<T>>,
    // The queue's other end, to take back a copy that a newer one replaces.
    pending: crossbeam_channel::Receiver<T>,
    errors: crossbeam_channel::Receiver<CheckpointError>,
    thread: Option<std::thread::JoinHandle<()>>,
    superseded: u64,
}

impl<T: SavedState> CheckpointWriter<T> {
    /// A writer for `path`.
    pub fn new(path: PathBuf) -> Self {
        let (queue, jobs) = crossbeam_channel::bounded::<T>(1);
        let (report, errors) = crossbeam_channel::unbounded();
        let target = path.clone();
        let pending = jobs.clone();
        let thread = std::thread::Builder::new()
            .name("checkpoint-writer".into())
            .spawn(move || {
                crate::realtime::set_normal_for_this_thread();
                for state in jobs {
                    if let Err(e) = state.save_to(&target) {
                        let _ = report.send(e);
                    }
                }
            })
            .ok();
        Self {
            path,
            queue: Some(queue),
            pending,
            errors,
            thread,
            superseded: 0,
        }
    }

    /// Queues `state` for writing. Returns the error of an earlier write, if one failed.
    pub fn submit(&mut self, state: T) -> Result<(), CheckpointError> {
        if let Some(e) = self.errors.try_iter().next() {
            return Err(e);
        }
        match (&self.queue, &self.thread) {
            (Some(q), Some(_)) => {
                if let Err(crossbeam_channel::TrySendError::Full(state)) = q.try_send(state) {
                    // The disk is slower than the trials: drop the waiting copy for this one.
                    if self.pending.try_recv().is_ok() {
                        self.superseded += 1;
                    }
                    // The writer is the only other taker, so the slot is free now.
                    let _ = q.try_send(state);
                }
                Ok(())
            }
            // No thread (spawn failed): write in place rather than not at all.
            _ => state.save_to(&self.path),
        }
    }

    /// Checkpoints replaced by a newer one before the disk got to them.
    pub fn superseded(&self) -> u64 {
        self.superseded
    }

    /// Stops without writing anything more (a learner that has handed over to its
    /// replacement must not overwrite the replacement's checkpoints). Waits for a write in
    /// progress.
    pub fn abandon(mut self) {
        while self.pending.try_recv().is_ok() {}
        self.queue = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }

    /// Waits for queued writes, then writes `last` and returns the first error met.
    pub fn finish(mut self, last: &T) -> Result<(), CheckpointError> {
        // A copy still waiting is older than `last`; only the one being written is awaited.
        while self.pending.try_recv().is_ok() {}
        self.queue = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let earlier = self.errors.try_iter().next();
        last.save_to(&self.path)?;
        earlier.map_or(Ok(()), Err)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Toy {
        weights: Vec<f64>,
        trial: u32,
    }

    impl Checkpointable for Toy {
        const KIND: &'static str = "toy";
        const VERSION: u32 = 2;
        fn trials_learned(&self) -> u32 {
            self.trial
        }
    }

    /// A scratch directory, removed when the test ends.
    fn dir() -> tempfile::TempDir {
        tempfile::tempdir().unwrap()
    }

    #[test]
    fn round_trip_and_envelope() {
        let d = dir();
        let path = d.path().join("round.json");
        let toy = Toy {
            weights: vec![0.25, -1.5],
            trial: 7,
        };
        save(&path, &toy).unwrap();
        assert_eq!(load::<Toy>(&path).unwrap(), toy);
        let i = info(&path).unwrap();
        assert_eq!((i.learner.as_str(), i.version, i.trials), ("toy", 2, 7));
        assert!(i.written_by.starts_with("reflex "));
    }

    #[test]
    fn background_writer_writes_the_last_state_and_reports_failures() {
        let d = dir();
        let path = d.path().join("writer.json");
        let mut w = CheckpointWriter::new(path.clone());
        for trial in 1..=50 {
            w.submit(Toy {
                weights: vec![f64::from(trial)],
                trial,
            })
            .unwrap();
        }
        let last = Toy {
            weights: vec![99.0],
            trial: 51,
        };
        w.finish(&last).unwrap();
        assert_eq!(load::<Toy>(&path).unwrap(), last);

        // A directory where the file should go: every write fails, and the failure surfaces.
        let blocked = d.path().join("blocked");
        std::fs::create_dir_all(blocked.join("x.json")).unwrap();
        let toy = || Toy {
            weights: vec![],
            trial: 1,
        };
        let mut w = CheckpointWriter::new(blocked.join("x.json"));
        w.submit(toy()).unwrap();
        let e = w.finish(&toy()).unwrap_err().to_string();
        assert!(e.contains("x.json"), "{e}");
    }

    fn write_in(dir: &tempfile::TempDir, name: &str, text: &str) -> PathBuf {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn rejections_name_the_file_and_the_problem() {
        let d = dir();
        let write = |name: &str, text: &str| write_in(&d, name, text);
        let p = write("notjson.json", "weights = 3");
        let e = load::<Toy>(&p).unwrap_err().to_string();
        assert!(e.contains("notjson.json") && e.contains("not JSON"), "{e}");

        let p = write("other.json", r#"{"hello": 1}"#);
        let e = load::<Toy>(&p).unwrap_err().to_string();
        assert!(e.contains("not a reflex checkpoint"), "{e}");

        let env = |learner: &str, version: u32, state: &str| {
            format!(
                r#"{{"format":"reflex-checkpoint","learner":"{learner}","version":{version},"written_by":"reflex 9.0.0","trials":3,"state":{state}}}"#
            )
        };
        let p = write("wrong.json", &env("dqn", 2, "{}"));
        let e = load::<Toy>(&p).unwrap_err().to_string();
        assert!(e.contains("\"dqn\" learner, not \"toy\""), "{e}");

        let p = write("newer.json", &env("toy", 3, "{}"));
        let e = load::<Toy>(&p).unwrap_err().to_string();
        assert!(
            e.contains("version 3") && e.contains("reads version 2") && e.contains("newer"),
            "{e}"
        );

        let p = write("older.json", &env("toy", 1, "{}"));
        let e = load::<Toy>(&p).unwrap_err().to_string();
        assert!(e.contains("version 1") && e.contains("retrain"), "{e}");

        let p = write("corrupt.json", &env("toy", 2, r#"{"weights":[1.0]}"#));
        let e = load::<Toy>(&p).unwrap_err().to_string();
        assert!(e.contains("corrupt.json") && e.contains("trial"), "{e}");

        let e = load::<Toy>(&d.path().join("missing.json"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing.json"), "{e}");
    }
}
