//! Every stream's numbers as plots, whatever its type: the entity `/<topic>` in the
//! `.rrd` holds one time series per scalar field of the message (nested structs and short
//! fixed arrays flattened; the header, bounded sequences and long arrays left out), each
//! named after its field. One entity per stream keeps the file small: a row's time and id
//! are stored once for all its fields. Rows are buffered per stream and sent as columns,
//! so a 20 kHz stream costs one Rerun call every few thousand samples.

use std::collections::BTreeMap;
use std::sync::Arc;

use reflex_runtime::message::{FieldType, MessageType, Primitive, SampleHeader};

use crate::ros::Decoded;

/// Fixed arrays longer than this are not plotted element by element.
const MAX_ARRAY_PLOTTED: usize = 4;
/// At most this many series per stream.
const MAX_SERIES: usize = 48;
/// Rows buffered per stream before they are sent.
const ROWS_PER_SEND: usize = 4096;

/// One plotted number: its name and where it is in the sample.
#[derive(Debug, Clone, PartialEq)]
struct Series {
    name: String,
    offset: usize,
    kind: Primitive,
}

fn series_of(ty: &MessageType) -> Vec<Series> {
    fn walk(ty: &FieldType, name: String, offset: usize, out: &mut Vec<Series>) {
        match ty {
            FieldType::Primitive(p) => out.push(Series {
                name,
                offset,
                kind: *p,
            }),
            FieldType::Message(m) => {
                for (i, f) in m.fields.iter().enumerate() {
                    if f.count.is_none() && !m.is_count(i) {
                        walk(
                            &f.ty,
                            format!("{name}/{}", f.ros_name),
                            offset + f.offset,
                            out,
                        );
                    }
                }
            }
            FieldType::Array { elem, len } if *len <= MAX_ARRAY_PLOTTED => {
                for i in 0..*len {
                    walk(elem, format!("{name}/{i}"), offset + i * elem.size(), out);
                }
            }
            FieldType::Array { .. } | FieldType::Time => {}
        }
    }
    let mut out = Vec::new();
    for (i, f) in ty.fields.iter().enumerate() {
        if f.name == "header" || f.count.is_some() || ty.is_count(i) {
            continue;
        }
        walk(&f.ty, f.ros_name.clone(), f.offset, &mut out);
    }
    out.truncate(MAX_SERIES);
    out
}

/// The rows of one stream not sent yet.
#[derive(Debug, Default)]
struct Pending {
    series: Vec<Series>,
    ticks: Vec<i64>,
    times: Vec<f64>,
    /// Row after row, one value per series.
    values: Vec<f64>,
    named: bool,
}

/// The plots of every stream of a recording.
#[derive(Debug, Default)]
pub struct StreamPlots {
    streams: BTreeMap<Arc<str>, Pending>,
    first_ns: Option<u64>,
}

impl StreamPlots {
    /// Adds one sample's numbers; sends the stream's rows once enough have gathered.
    pub fn add(
        &mut self,
        rec: &rerun::RecordingStream,
        d: &Decoded,
    ) -> rerun::RecordingStreamResult<()> {
        let h = d.header();
        let time = self.sample_time(h.timestamp_ns);
        let p = self.pending(&d.topic, || Pending {
            series: series_of(d.message_type()),
            ..Pending::default()
        });
        if p.series.is_empty() {
            return Ok(());
        }
        p.ticks.push(h.tick as i64);
        p.times.push(time);
        let bytes = d.bytes();
        for s in &p.series {
            p.values.push(s.kind.read_f64(&bytes[s.offset..]));
        }
        if p.ticks.len() >= ROWS_PER_SEND {
            send(rec, &d.topic, p)?;
        }
        Ok(())
    }

    /// Adds one derived number to entity `entity` (a view's `signals/goal_angle_deg`), at
    /// `h`'s tick and time; buffered and sent in columns like the streams' own numbers.
    pub fn scalar(
        &mut self,
        rec: &rerun::RecordingStream,
        entity: &str,
        h: &SampleHeader,
        value: f64,
    ) -> rerun::RecordingStreamResult<()> {
        let time = self.sample_time(h.timestamp_ns);
        let p = self.pending(entity, || Pending {
            series: vec![Series {
                name: entity.rsplit('/').next().unwrap_or(entity).to_string(),
                offset: 0,
                kind: Primitive::F64,
            }],
            ..Pending::default()
        });
        p.ticks.push(h.tick as i64);
        p.times.push(time);
        p.values.push(value);
        if p.ticks.len() >= ROWS_PER_SEND {
            send(rec, entity, p)?;
        }
        Ok(())
    }

    /// Seconds from the recording's first sample to `timestamp_ns`: the `sample_time`
    /// timeline of the plots and of every row logged beside them.
    pub(crate) fn sample_time(&mut self, timestamp_ns: u64) -> f64 {
        let first = *self.first_ns.get_or_insert(timestamp_ns);
        timestamp_ns.saturating_sub(first) as f64 * 1e-9
    }

    /// The rows of `entity`, made by `new` the first time: its name is copied once, not
    /// for every sample.
    fn pending(&mut self, entity: &str, new: impl FnOnce() -> Pending) -> &mut Pending {
        if !self.streams.contains_key(entity) {
            self.streams.insert(Arc::from(entity), new());
        }
        self.streams.get_mut(entity).expect("inserted above")
    }

    /// Sends every row still buffered.
    pub fn flush(&mut self, rec: &rerun::RecordingStream) -> rerun::RecordingStreamResult<()> {
        for (topic, p) in &mut self.streams {
            send(rec, topic, p)?;
        }
        Ok(())
    }
}

fn send(
    rec: &rerun::RecordingStream,
    topic: &str,
    p: &mut Pending,
) -> rerun::RecordingStreamResult<()> {
    if p.ticks.is_empty() {
        return Ok(());
    }
    if !p.named {
        rec.log_static(
            topic,
            &rerun::SeriesLines::new().with_names(p.series.iter().map(|s| s.name.clone())),
        )?;
        p.named = true;
    }
    let rows = p.ticks.len();
    rec.send_columns(
        topic,
        [
            rerun::TimeColumn::new_sequence("tick", p.ticks.drain(..)),
            rerun::TimeColumn::new_duration_secs("sample_time", p.times.drain(..)),
        ],
        rerun::Scalars::new(p.values.drain(..))
            .columns(std::iter::repeat_n(p.series.len(), rows))?,
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use reflex_message::{Described, Message, SampleHeader};
    use reflex_runtime::samples::Pose2;

    /// A state shaped like a world's: nested structs, fixed arrays and a sequence.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
    #[repr(C)]
    #[message(type_name = "reflex_test::Rig")]
    struct Rig {
        header: SampleHeader,
        trial: u32,
        beam_count: u32,
        goal_angle: f64,
        hitch_angles: [f64; 2],
        cab: Pose2,
        trailers: [Pose2; 2],
        goal: [f64; 2],
        #[message(len = "beam_count")]
        ranges: [f32; 8],
    }

    #[test]
    fn scalar_fields_are_plotted_and_the_rest_is_not() {
        let names: Vec<String> = series_of(Rig::message_type())
            .into_iter()
            .map(|s| s.name)
            .collect();
        for want in [
            "trial",
            "goal_angle",
            "hitch_angles/1",
            "cab/heading",
            "trailers/1/x",
            "goal/0",
        ] {
            assert!(names.iter().any(|n| n == want), "{want} not in {names:?}");
        }
        assert!(!names.iter().any(|n| n.starts_with("header")), "{names:?}");
        // A sequence (a scan) is not one series per element.
        assert!(names.iter().all(|n| !n.starts_with("ranges")), "{names:?}");
    }
}
