//! The recorder's disk path as the payload grows: CDR-sized messages of a control sample,
//! a 360-beam scan and a 320 × 240 RGB image written through the same MCAP writer the
//! recorder uses (zstd chunks of 1 MiB, buffered file), in-process. Payload bytes are
//! pseudo-random, as sensor data is, so compression does not flatter the figures.

use std::time::Instant;

use serde::Serialize;

use crate::hop::BenchError;

/// One payload's throughput.
#[derive(Debug, Clone, Serialize)]
pub struct RecorderResult {
    /// What the payload stands for.
    pub payload: String,
    /// Bytes per message.
    pub bytes: usize,
    /// Messages written.
    pub messages: u64,
    /// Messages per second.
    pub messages_per_s: f64,
    /// Payload MiB per second.
    pub mib_per_s: f64,
    /// The rate such a stream has on a robot, messages/s.
    pub stream_hz: f64,
    /// `messages_per_s / stream_hz`: how many such streams one recorder thread keeps up with.
    pub headroom: f64,
    /// Bytes of the file per payload byte (after zstd).
    pub file_ratio: f64,
}

/// The payloads and the stream rate each is compared with.
pub fn payloads() -> Vec<(&'static str, usize, f64)> {
    vec![
        ("control state (trailer/state) at 1 kHz", 168, 1000.0),
        ("360-beam scan at 40 Hz", 24 + 360 * 4, 40.0),
        ("320×240 RGB image at 30 Hz", 24 + 320 * 240 * 3, 30.0),
    ]
}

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

/// Writes `mib` MiB (at least 200 messages) of each payload to a file in `dir`.
pub fn run(dir: &std::path::Path, mib: f64) -> Result<Vec<RecorderResult>, BenchError> {
    let mut out = Vec::new();
    for (i, (name, bytes, hz)) in payloads().into_iter().enumerate() {
        let path = dir.join(format!("recorder-bench-{i}.mcap"));
        let mut rec = reflex_recordings::mcap_file::McapRecording::create(&path)
            .map_err(|e| BenchError::Argument(e.to_string()))?;
        let channel = rec
            .add_topic(
                "bench/payload",
                "reflex_msgs/msg/BenchPayload",
                "uint8[] data\n",
                &Default::default(),
            )
            .map_err(|e| BenchError::Argument(e.to_string()))?;
        // Consecutive messages are consecutive slices of a 16 MiB random pool: nothing
        // repeats inside a 1 MiB chunk, so zstd sees what it would see in sensor data.
        const POOL: usize = 16 << 20;
        let pool = noise(POOL + bytes, i as u64);
        let count = ((mib * 1048576.0 / bytes as f64) as u64).max(200);
        let t = Instant::now();
        for n in 0..count {
            let at = (n as usize * bytes) % POOL;
            rec.write(channel, n, n * 1_000_000, &pool[at..at + bytes])
                .map_err(|e| BenchError::Argument(e.to_string()))?;
            rec.flush_if_due()
                .map_err(|e| BenchError::Argument(e.to_string()))?;
        }
        rec.finish()
            .map_err(|e| BenchError::Argument(e.to_string()))?;
        let secs = t.elapsed().as_secs_f64();
        let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        let _ = std::fs::remove_file(&path);
        let rate = count as f64 / secs;
        out.push(RecorderResult {
            payload: name.to_string(),
            bytes,
            messages: count,
            messages_per_s: rate,
            mib_per_s: rate * bytes as f64 / 1048576.0,
            stream_hz: hz,
            headroom: rate / hz,
            file_ratio: size as f64 / (count as f64 * bytes as f64),
        });
    }
    Ok(out)
}

/// The table.
pub fn markdown(r: &[RecorderResult]) -> String {
    let mut out = String::from(
        "The recorder's MCAP writer alone (zstd, 1 MiB chunks), pseudo-random payloads, one thread:\n\n\
         | payload | bytes | messages/s | MiB/s | file ÷ payload | streams of that rate one writer keeps up with |\n|---|---|---|---|---|---|\n",
    );
    for x in r {
        out.push_str(&format!(
            "| {} | {} | {:.0} | {:.0} | {:.2} | {:.0} |\n",
            x.payload, x.bytes, x.messages_per_s, x.mib_per_s, x.file_ratio, x.headroom
        ));
    }
    out
}
