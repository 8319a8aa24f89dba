//! The MCAP side of a recording: chunked, zstd-compressed, `ros2msg` schemas and `cdr`
//! messages, the graph file as an attachment and the run parameters as metadata.
//!
//! Crash safety: chunks are flushed to the file at least every [`FLUSH_INTERVAL`], and
//! a chunk is self-contained, so a recorder killed mid-run leaves a file whose every
//! flushed chunk reads with a streaming MCAP reader (`mcap::MessageStream`); only the
//! summary section, which indexes the file, is missing.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How long written messages may wait in memory before they reach the file.
pub const FLUSH_INTERVAL: Duration = Duration::from_millis(200);

/// Why the MCAP file could not be written.
#[derive(Debug, thiserror::Error)]
#[error("recording {path}: {reason}")]
pub struct McapError {
    /// The file.
    pub path: PathBuf,
    /// What failed.
    pub reason: String,
}

/// An MCAP file being written.
pub struct McapRecording {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    last_flush: Instant,
    messages: u64,
}

impl core::fmt::Debug for McapRecording {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("McapRecording")
            .field("path", &self.path)
            .field("messages", &self.messages)
            .finish()
    }
}

impl McapRecording {
    /// Creates `path`.
    pub fn create(path: &Path) -> Result<Self, McapError> {
        let err = |reason: String| McapError {
            path: path.to_path_buf(),
            reason,
        };
        let file = File::create(path).map_err(|e| err(e.to_string()))?;
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(1 << 20))
            .profile("ros2")
            .create(BufWriter::new(file))
            .map_err(|e| err(e.to_string()))?;
        Ok(Self {
            path: path.to_path_buf(),
            writer,
            last_flush: Instant::now(),
            messages: 0,
        })
    }

    fn err(&self, e: impl std::fmt::Display) -> McapError {
        McapError {
            path: self.path.clone(),
            reason: e.to_string(),
        }
    }

    /// Registers a topic whose messages have the ROS 2 type `schema_name`, defined by
    /// `definition` (`ros2msg`); returns its channel id.
    pub fn add_topic(
        &mut self,
        topic: &str,
        schema_name: &str,
        definition: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<u16, McapError> {
        let schema = self
            .writer
            .add_schema(schema_name, "ros2msg", definition.as_bytes())
            .map_err(|e| self.err(e))?;
        self.writer
            .add_channel(schema, topic, "cdr", metadata)
            .map_err(|e| self.err(e))
    }

    /// Writes one message; `log_time` is the sample's timestamp in ns.
    pub fn write(
        &mut self,
        channel: u16,
        sequence: u64,
        log_time: u64,
        cdr: &[u8],
    ) -> Result<(), McapError> {
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            // MCAP's sequence is 32 bits; the full one is in the message.
            sequence: sequence as u32,
            log_time,
            publish_time: log_time,
        };
        self.writer
            .write_to_known_channel(&header, cdr)
            .map_err(|e| self.err(e))?;
        self.messages += 1;
        Ok(())
    }

    /// Flushes the open chunk if [`FLUSH_INTERVAL`] has passed since the last flush.
    pub fn flush_if_due(&mut self) -> Result<(), McapError> {
        if self.last_flush.elapsed() >= FLUSH_INTERVAL {
            self.writer.flush().map_err(|e| self.err(e))?;
            self.last_flush = Instant::now();
        }
        Ok(())
    }

    /// Stores a file (the resolved graph) as an attachment.
    pub fn attach(&mut self, name: &str, media_type: &str, data: &[u8]) -> Result<(), McapError> {
        self.writer
            .attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: name.into(),
                media_type: media_type.into(),
                data: std::borrow::Cow::Borrowed(data),
            })
            .map_err(|e| self.err(e))
    }

    /// Stores a metadata record.
    pub fn metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), McapError> {
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: name.into(),
                metadata: entries,
            })
            .map_err(|e| self.err(e))
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Writes the summary and footer and closes the file.
    pub fn finish(mut self) -> Result<u64, McapError> {
        self.writer.finish().map_err(|e| self.err(e))?;
        Ok(self.messages)
    }
}
