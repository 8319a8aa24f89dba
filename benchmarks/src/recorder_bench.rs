//! The recorder's disk path as the payload grows: CDR-sized messages of a control sample,
//! a 360-beam scan and a 320 × 240 RGB image written through the same MCAP writer the
//! recorder uses (1 MiB chunks, buffered file), in-process, with each chunk compression
//! in turn. Payload bytes are pseudo-random, as sensor data is, so compression does not
//! flatter the figures; one more control payload varies smoothly, as a recorded state
//! does, to show what each compression makes of that.

use std::time::Instant;

use serde::Serialize;

use reflex_recordings::mcap_file::{COMPRESSION, ChunkCompression, McapRecording};

use crate::graph_bench::median;
use crate::hop::BenchError;

/// One payload's throughput.
#[derive(Debug, Clone, Serialize)]
pub struct RecorderResult {
    /// What the payload stands for.
    pub payload: String,
    /// The chunk compression (`zstd-1`, `zstd-3`, `lz4`).
    pub compression: String,
    /// Whether it is what the recorder writes with.
    pub recorder_default: bool,
    /// Bytes per message.
    pub bytes: usize,
    /// Messages written, per repetition.
    pub messages: u64,
    /// Messages per second, median of the repetitions.
    pub messages_per_s: f64,
    /// Each repetition's (the compressions alternate).
    pub repetitions: Vec<f64>,
    /// Payload MiB per second.
    pub mib_per_s: f64,
    /// The rate such a stream has on a robot, messages/s.
    pub stream_hz: f64,
    /// `messages_per_s / stream_hz`: how many such streams one recorder thread keeps up with.
    pub headroom: f64,
    /// Bytes of the file per payload byte (after zstd).
    pub file_ratio: f64,
}

/// How a payload's bytes are made.
#[derive(Debug, Clone, Copy)]
enum Content {
    /// Pseudo-random: nothing to compress.
    Noise,
    /// A header counting up, then f64 fields: half held for a 500-message trial (its
    /// goal, its parameters), half moving smoothly, as a recorded state. It compresses to
    /// about 0.56 with zstd; a trailer run's real messages, whose fields repeat more, to
    /// 0.27.
    Smooth,
}

/// The payloads and the stream rate each is compared with.
fn payloads() -> Vec<(&'static str, usize, f64, Content)> {
    vec![
        (
            "control state (trailer/state) at 1 kHz",
            168,
            1000.0,
            Content::Noise,
        ),
        (
            "control state at 1 kHz, smooth values",
            168,
            1000.0,
            Content::Smooth,
        ),
        ("360-beam scan at 40 Hz", 24 + 360 * 4, 40.0, Content::Noise),
        (
            "320×240 RGB image at 30 Hz",
            24 + 320 * 240 * 3,
            30.0,
            Content::Noise,
        ),
    ]
}

/// The compressions compared, the recorder's first.
const COMPRESSIONS: [ChunkCompression; 3] = [
    COMPRESSION,
    ChunkCompression::Zstd(0),
    ChunkCompression::Lz4,
];

/// Repetitions of each compression, alternating.
const REPETITIONS: usize = 3;

fn noise(len: usize, seed: u64) -> Vec<u8> {
    // splitmix64: fast and reproducible; incompressible enough for zstd.
    let mut z = seed;
    (0..len)
        .map(|_| {
            z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut x = z;
            x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            (x ^ (x >> 31)) as u8
        })
        .collect()
}

/// `count` messages of `bytes` each, back to back: tick, sequence and time counting up,
/// then f64 fields, alternately held per 500-message trial and a slow sine of the
/// message number.
fn smooth(bytes: usize, count: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(bytes * count);
    for n in 0..count {
        let start = out.len();
        for v in [n as u64, n as u64, n as u64 * 1_000_000] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        let trial = (n / 500) as f64;
        let mut k = 0u32;
        while out.len() + 8 <= start + bytes {
            k += 1;
            let v = if k % 2 == 1 {
                (trial * f64::from(k)).sin()
            } else {
                (n as f64 * 1e-3 * f64::from(k)).sin()
            };
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.resize(start + bytes, 0);
    }
    out
}

/// One timed write of `count` messages of `bytes` from `pool` (slices of it, wrapping)
/// with `compression`: messages/s and file bytes per payload byte.
fn write_once(
    path: &std::path::Path,
    compression: ChunkCompression,
    pool: &[u8],
    bytes: usize,
    count: u64,
) -> Result<(f64, f64), BenchError> {
    let fail = |e: reflex_recordings::mcap_file::McapError| BenchError::Argument(e.to_string());
    let mut rec = McapRecording::create_with(path, compression).map_err(fail)?;
    let channel = rec
        .add_topic(
            "bench/payload",
            "reflex_msgs/msg/BenchPayload",
            "uint8[] data\n",
            &Default::default(),
        )
        .map_err(fail)?;
    let slots = (pool.len() / bytes).max(1);
    let t = Instant::now();
    for n in 0..count {
        let at = (n as usize % slots) * bytes;
        rec.write(channel, n, n * 1_000_000, &pool[at..at + bytes])
            .map_err(fail)?;
        rec.flush_if_due().map_err(fail)?;
    }
    rec.finish().map_err(fail)?;
    let secs = t.elapsed().as_secs_f64();
    let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    let _ = std::fs::remove_file(path);
    Ok((
        count as f64 / secs,
        size as f64 / (count as f64 * bytes as f64),
    ))
}

/// Writes `mib` MiB (at least 200 messages) of each payload with each compression, the
/// compressions alternating over [`REPETITIONS`], to files in `dir`.
pub fn run(dir: &std::path::Path, mib: f64) -> Result<Vec<RecorderResult>, BenchError> {
    let mut out = Vec::new();
    for (i, (name, bytes, hz, content)) in payloads().into_iter().enumerate() {
        // Consecutive messages are consecutive slices of a 16 MiB pool: nothing repeats
        // inside a 1 MiB chunk, so zstd sees what it would see in sensor data.
        const POOL: usize = 16 << 20;
        let pool = match content {
            Content::Noise => noise(POOL + bytes, i as u64),
            Content::Smooth => smooth(bytes, POOL / bytes),
        };
        let count = ((mib * 1048576.0 / bytes as f64 / REPETITIONS as f64) as u64).max(200);
        let mut rates = vec![Vec::new(); COMPRESSIONS.len()];
        let mut ratios = vec![0.0; COMPRESSIONS.len()];
        for _ in 0..REPETITIONS {
            for (c, compression) in COMPRESSIONS.iter().enumerate() {
                let path = dir.join(format!("recorder-bench-{i}-{c}.mcap"));
                let (rate, ratio) = write_once(&path, *compression, &pool, bytes, count)?;
                rates[c].push(rate);
                ratios[c] = ratio;
            }
        }
        for (c, compression) in COMPRESSIONS.iter().enumerate() {
            let rate = median(&rates[c]);
            out.push(RecorderResult {
                payload: name.to_string(),
                compression: compression.name(),
                recorder_default: c == 0,
                bytes,
                messages: count,
                messages_per_s: rate,
                repetitions: rates[c].clone(),
                mib_per_s: rate * bytes as f64 / 1048576.0,
                stream_hz: hz,
                headroom: rate / hz,
                file_ratio: ratios[c],
            });
        }
    }
    Ok(out)
}

/// The table.
pub fn markdown(r: &[RecorderResult]) -> String {
    let mut out = String::from(
        "The recorder's MCAP writer alone (1 MiB chunks), one thread, by chunk compression (* the recorder's), median of alternating repetitions:\n\n\
         | payload | bytes | compression | messages/s | MiB/s | file ÷ payload | streams of that rate one writer keeps up with |\n|---|---|---|---|---|---|---|\n",
    );
    for x in r {
        out.push_str(&format!(
            "| {} | {} | {}{} | {:.0} | {:.0} | {:.2} | {:.0} |\n",
            x.payload,
            x.bytes,
            x.compression,
            if x.recorder_default { " *" } else { "" },
            x.messages_per_s,
            x.mib_per_s,
            x.file_ratio,
            x.headroom
        ));
    }
    out
}
