//! The MCAP side of a recording: chunked, zstd-compressed, `ros2msg` schemas and `cdr`
//! messages, the graph file as an attachment and the run parameters as metadata.
//!
//! Crash safety: chunks are flushed to the file at least every [`FLUSH_INTERVAL`], and
//! a chunk is self-contained, so a recorder killed mid-run leaves a file whose every
//! flushed chunk reads with a streaming MCAP reader (`mcap::MessageStream`); only the
//! summary section, which indexes the file, is missing.
//!
//! Full disk: the file always owns enough space past its end to be closed — the open
//! chunk, the summary section and the footer ([`disk_space::hold`], renewed at every
//! flush; a write that could outgrow it flushes first). When the disk cannot give that any more, the next flush fails with
//! [`McapError::disk_full`] and [`McapRecording::finish`] closes the file in the space it
//! holds: a complete, indexed MCAP of everything up to that point.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use reflex_runtime::disk_space;

/// How long written messages may wait in memory before they reach the file.
pub const FLUSH_INTERVAL: Duration = Duration::from_millis(200);

/// Uncompressed bytes after which the writer starts a new chunk.
const CHUNK_SIZE: u64 = 1 << 20;

/// The least space a recording holds past its end: a chunk's worth, and an index.
pub const MIN_RESERVE: u64 = 1 << 20;

/// The most a message adds to the file beyond its bytes: its record header (31 bytes)
/// and its entry in the chunk's message index (16), with margin for chunk headers.
const MESSAGE_OVERHEAD: u64 = 64;

/// Why the MCAP file could not be written.
#[derive(Debug, thiserror::Error)]
#[error("recording {path}: {reason}")]
pub struct McapError {
    /// The file.
    pub path: PathBuf,
    /// What failed.
    pub reason: String,
    /// Whether it failed because the disk is full.
    pub disk_full: bool,
}

/// An MCAP file being written.
pub struct McapRecording {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    /// The same open file, for holding space and reading its length.
    space: File,
    last_flush: Instant,
    messages: u64,
    /// The first and last messages' log times, ns.
    log_times: Option<(u64, u64)>,
    /// The file's length after the last flush: where its last complete chunk ends.
    flushed_len: u64,
    /// The space held past `flushed_len`.
    held: u64,
    /// The most the file can grow by at the next flush: the messages written since the
    /// last one, uncompressed, with their record overhead.
    pending: u64,
    flushes: u64,
    /// Message bytes written (uncompressed), and schema and channel bytes.
    message_bytes: u64,
    schema_bytes: u64,
    channels: u64,
}

impl core::fmt::Debug for McapRecording {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("McapRecording")
            .field("path", &self.path)
            .field("messages", &self.messages)
            .finish()
    }
}

fn io_disk_full(e: &mcap::McapError) -> bool {
    matches!(e, mcap::McapError::Io(io) if disk_space::is_disk_full(io))
}

/// How a recording's chunks are compressed. Every MCAP reader (the `mcap` Python package,
/// rosbag2's MCAP storage, Foxglove) reads all of them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChunkCompression {
    /// zstd at this level (0: zstd's default, 3).
    Zstd(u32),
    /// LZ4 frames.
    Lz4,
}

impl ChunkCompression {
    /// The name in tables: `zstd-1`, `zstd-3` (zstd's default), `lz4`.
    pub fn name(self) -> String {
        match self {
            Self::Zstd(0) => "zstd-3".into(),
            Self::Zstd(level) => format!("zstd-{level}"),
            Self::Lz4 => "lz4".into(),
        }
    }
}

/// The recorder's choice of [`ChunkCompression`] (its `mcap_compression` parameter).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum McapCompression {
    /// [`COMPRESSION`]: zstd at level 1.
    #[default]
    Zstd,
    /// LZ4 frames.
    Lz4,
}

impl From<McapCompression> for ChunkCompression {
    fn from(c: McapCompression) -> Self {
        match c {
            McapCompression::Zstd => COMPRESSION,
            McapCompression::Lz4 => ChunkCompression::Lz4,
        }
    }
}

/// What the recorder writes with: zstd at level 1. A trailer run's real messages
/// compress to 0.274 of their size at level 1 and 0.272 at zstd's default (3), and level 1
/// compresses them 2.8× as fast; LZ4 is faster again but leaves 0.41 (`reflex bench
/// recorder`, BENCHMARKS.md).
pub const COMPRESSION: ChunkCompression = ChunkCompression::Zstd(1);

impl McapRecording {
    /// Creates `path` with the recorder's [`COMPRESSION`], holding [`MIN_RESERVE`] for
    /// closing it.
    pub fn create(path: &Path) -> Result<Self, McapError> {
        Self::create_with(path, COMPRESSION)
    }

    /// [`create`](Self::create) with chunks compressed by `compression`.
    pub fn create_with(path: &Path, compression: ChunkCompression) -> Result<Self, McapError> {
        let err = |reason: String, disk_full: bool| McapError {
            path: path.to_path_buf(),
            reason,
            disk_full,
        };
        let io_err = |e: std::io::Error| err(e.to_string(), disk_space::is_disk_full(&e));
        let file = File::create(path).map_err(io_err)?;
        let space = file.try_clone().map_err(io_err)?;
        disk_space::hold(&space, 0, MIN_RESERVE).map_err(|e| {
            let free = disk_space::free_bytes(path.parent().unwrap_or(Path::new(".")));
            err(
                format!(
                    "no room to start a recording ({e}): {} bytes free, {MIN_RESERVE} needed",
                    free.map_or("?".to_string(), |f| f.to_string())
                ),
                true,
            )
        })?;
        let (codec, level) = match compression {
            ChunkCompression::Zstd(level) => (mcap::Compression::Zstd, level),
            ChunkCompression::Lz4 => (mcap::Compression::Lz4, 0),
        };
        let writer = mcap::WriteOptions::new()
            .compression(Some(codec))
            .compression_level(level)
            // In the writer thread itself: zstd's worker threads (one per physical CPU by
            // default) cost more per message than they save on 1 MiB chunks, and they
            // would share the recorder's CPUs (`reflex bench recorder`).
            .compression_threads(0)
            .chunk_size(Some(CHUNK_SIZE))
            .profile("ros2")
            .create(BufWriter::new(file))
            .map_err(|e| err(e.to_string(), io_disk_full(&e)))?;
        Ok(Self {
            path: path.to_path_buf(),
            writer,
            space,
            last_flush: Instant::now(),
            messages: 0,
            log_times: None,
            flushed_len: 0,
            held: MIN_RESERVE,
            pending: 0,
            flushes: 0,
            message_bytes: 0,
            schema_bytes: 0,
            channels: 0,
        })
    }

    /// The space the file holds past its end: room for the open chunk (writes flush
    /// before they would outgrow it) and twice the summary section, which grows with the
    /// chunks and channels.
    fn reserve_needed(&self) -> u64 {
        MIN_RESERVE + 2 * self.summary_estimate()
    }

    /// An upper bound on the summary section and footer.
    fn summary_estimate(&self) -> u64 {
        let chunks = self.flushes + self.message_bytes / CHUNK_SIZE + 1;
        4096 + 2 * self.schema_bytes + chunks * (128 + 16 * self.channels)
    }

    /// After a write failed: cuts the file back to its last complete chunk, so that a
    /// streaming reader reads everything before the failure.
    fn cut_to_last_chunk(&self, e: mcap::McapError) -> McapError {
        let cut = self.space.set_len(self.flushed_len);
        McapError {
            path: self.path.clone(),
            reason: format!(
                "{e}; the file ends at its last complete chunk (byte {}{}), without an index",
                self.flushed_len,
                if cut.is_err() { ", not cut" } else { "" }
            ),
            disk_full: io_disk_full(&e),
        }
    }

    fn err(&self, e: impl std::fmt::Display) -> McapError {
        McapError {
            path: self.path.clone(),
            reason: e.to_string(),
            disk_full: false,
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
        self.schema_bytes += (topic.len() + schema_name.len() + definition.len() + 64) as u64;
        self.channels += 1;
        let schema = self
            .writer
            .add_schema(schema_name, "ros2msg", definition.as_bytes())
            .map_err(|e| self.err(e))?;
        self.writer
            .add_channel(schema, topic, "cdr", metadata)
            .map_err(|e| self.err(e))
    }

    /// Writes one message; `log_time` is the sample's timestamp in ns.
    ///
    /// Flushes first when the message could take the file past the space it holds: the
    /// file never grows into space it does not own, however fast messages arrive or
    /// however late [`flush_if_due`](Self::flush_if_due) runs.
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
        let grows_by = cdr.len() as u64 + MESSAGE_OVERHEAD;
        if self.pending + grows_by + self.summary_estimate() > self.held {
            self.flush()?;
        }
        if let Err(e) = self.writer.write_to_known_channel(&header, cdr) {
            return Err(self.cut_to_last_chunk(e));
        }
        self.pending += grows_by;
        self.messages += 1;
        self.message_bytes += cdr.len() as u64;
        let first = self.log_times.map_or(log_time, |(f, _)| f);
        self.log_times = Some((first, log_time));
        Ok(())
    }

    /// Flushes the open chunk if [`FLUSH_INTERVAL`] has passed since the last flush, and
    /// holds the space to close the file. Fails with [`McapError::disk_full`] when the
    /// disk cannot give that space: [`finish`](Self::finish) then closes the file in the
    /// space it still holds.
    pub fn flush_if_due(&mut self) -> Result<(), McapError> {
        if self.last_flush.elapsed() < FLUSH_INTERVAL {
            return Ok(());
        }
        self.flush()
    }

    /// Ends the open chunk, writes it out and holds the space to close the file.
    fn flush(&mut self) -> Result<(), McapError> {
        if let Err(e) = self.writer.flush() {
            return Err(self.cut_to_last_chunk(e));
        }
        self.last_flush = Instant::now();
        self.flushes += 1;
        let len = self.space.metadata().map_err(|e| self.err(e))?.len();
        self.flushed_len = len;
        self.pending = 0;
        let need = self.reserve_needed();
        disk_space::hold(&self.space, len, need).map_err(|e| McapError {
            path: self.path.clone(),
            reason: format!(
                "the disk is full ({e}): {need} bytes are needed to keep closing the \
                 recording safely; it was closed, complete and indexed, with {} messages \
                 covering {:.1} s",
                self.messages,
                self.log_times
                    .map_or(0.0, |(f, l)| l.saturating_sub(f) as f64 * 1e-9)
            ),
            disk_full: true,
        })?;
        self.held = need;
        Ok(())
    }

    /// Stores a file (the resolved graph) as an attachment.
    pub fn attach(&mut self, name: &str, media_type: &str, data: &[u8]) -> Result<(), McapError> {
        self.pending += data.len() as u64 + MESSAGE_OVERHEAD;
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

    /// Writes the summary and footer, closes the file and gives back the space it held.
    pub fn finish(mut self) -> Result<u64, McapError> {
        let finished = self.writer.finish();
        let _ = disk_space::release(&self.space);
        match finished {
            Ok(_) => Ok(self.messages),
            Err(e) => Err(self.cut_to_last_chunk(e)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// However fast messages arrive and however late the time-based flush comes, the
    /// file never grows past the space it holds: a full disk can't fail a write.
    #[test]
    fn the_file_never_grows_past_the_space_it_holds() {
        let dir = std::env::temp_dir().join(format!("reflex-mcap-held-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("held.mcap");
        let mut f = McapRecording::create(&path).unwrap();
        let ch = f
            .add_topic("t", "std_msgs/msg/Empty", "", &BTreeMap::new())
            .unwrap();
        // Incompressible payloads, so the compressed chunks are as large as they can be.
        let mut x = 0x9E37_79B9_7F4A_7C15_u64;
        let mut payload = vec![0u8; 900];
        for i in 0..20_000 {
            for b in payload.iter_mut() {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                *b = x as u8;
            }
            f.write(ch, i, i, &payload).unwrap();
            let len = f.space.metadata().unwrap().len();
            assert!(
                len <= f.flushed_len + f.held,
                "message {i}: the file is {len} bytes, past the {} it holds",
                f.flushed_len + f.held
            );
        }
        assert!(
            f.flushes > 10,
            "the writes themselves flushed: {}",
            f.flushes
        );
        assert_eq!(f.finish().unwrap(), 20_000);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
