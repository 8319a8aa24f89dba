//! The derive and the codecs on a type made for the test: every field kind, nested
//! structs, a bounded sequence, a renamed time field.

use reflex_message::{Described, FieldType, Message, SampleHeader, Stamped, cdr, json, ros2msg};

/// A 2-D point.
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "probe::Point")]
pub struct Point {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
}

/// A probe message.
///
/// Second paragraph.
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "probe::Probe")]
pub struct Probe {
    /// Common header.
    pub header: SampleHeader,
    /// Points in use.
    pub count: u32,
    /// A small signed value.
    pub small: i16,
    /// A byte.
    pub byte: u8,
    /// Another.
    pub flag: u8,
    /// The points.
    #[message(len = "count")]
    pub points: [Point; 4],
    /// A matrix.
    pub grid: [[f32; 3]; 2],
    /// When.
    #[message(time, rename = "when")]
    pub when_ns: u64,
}

fn probe() -> Probe {
    let mut p = Probe {
        count: 2,
        small: -7,
        byte: 200,
        flag: 1,
        grid: [[1.0, 2.0, 3.0], [4.0, 5.0, 6.5]],
        when_ns: 5_000_000_007,
        ..Probe::default()
    };
    p.header_mut().sequence = 9;
    p.header_mut().timestamp_ns = 1_250_000_000;
    p.points[0] = Point { x: 1.5, y: -2.5 };
    p.points[1] = Point { x: 3.0, y: 4.0 };
    p
}

fn bytes<T: reflex_message::Described>(v: &T) -> Vec<u8> {
    reflex_message::bytes_of(v).to_vec()
}

#[test]
fn the_description_follows_the_struct() {
    let t = Probe::message_type();
    assert_eq!(t.type_name, "probe::Probe");
    assert_eq!(t.ros_schema_name(), "probe_msgs/msg/Probe");
    assert_eq!(t.size, size_of::<Probe>());
    assert_eq!(t.fields[5].name, "points");
    assert_eq!(t.fields[5].offset, core::mem::offset_of!(Probe, points));
    assert_eq!(t.fields[5].count, Some(1));
    assert!(t.is_count(1));
    assert_eq!(t.fields[7].ros_name, "when");
    assert_eq!(t.fields[7].ty, FieldType::Time);
    assert!(t.doc.starts_with("A probe message.\n\nSecond paragraph."));
    t.validate().unwrap();
    let h = SampleHeader::message_type();
    assert_eq!(h.fields[2].ros_name, "stamp");
    assert_eq!(t.layout_hash(), Probe::message_type().clone().layout_hash());
    let mut other = t.clone();
    other.fields[2].offset += 1;
    assert_ne!(other.layout_hash(), t.layout_hash());
    assert!(other.validate().is_err());
}

#[test]
fn the_ros2_definition_names_every_ros_field() {
    let d = ros2msg::definition(Probe::message_type());
    assert!(
        d.starts_with("# A probe message.\n#\n# Second paragraph.\n"),
        "{d}"
    );
    for line in [
        "probe_msgs/SampleHeader header",
        "int16 small",
        "probe_msgs/Point[<=4] points",
        "float32[6] grid",
        "builtin_interfaces/Time when",
        "MSG: reflex_msgs/SampleHeader",
        "builtin_interfaces/Time stamp",
        "MSG: probe_msgs/Point",
        "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n",
    ] {
        // The header type keeps its own package.
        let line = line.replace("probe_msgs/SampleHeader", "reflex_msgs/SampleHeader");
        assert!(d.contains(&line), "{line:?} not in\n{d}");
    }
    // The count travels with the sequence.
    assert!(!d.contains("uint32 count"), "{d}");
}

#[test]
fn cdr_round_trips_and_lays_out_as_ros2_does() {
    let t = Probe::message_type();
    let p = probe();
    let c = cdr::encode(t, &bytes(&p)).unwrap();
    assert_eq!(&c[..4], &[0, 1, 0, 0]);
    // header: sequence u64, tick u64, stamp (i32 1, u32 250 ms), source_node, incarnation.
    assert_eq!(u64::from_le_bytes(c[4..12].try_into().unwrap()), 9);
    assert_eq!(i32::from_le_bytes(c[20..24].try_into().unwrap()), 1);
    assert_eq!(
        u32::from_le_bytes(c[24..28].try_into().unwrap()),
        250_000_000
    );
    let back = cdr::decode(t, &c).unwrap();
    let q: Probe = t.read(&back).unwrap();
    assert_eq!(q, p);
    // Unused sequence entries are not sent: two points, not four.
    let mut full = p;
    full.count = 4;
    assert_eq!(cdr::encode(t, &bytes(&full)).unwrap().len(), c.len() + 32);
    // Trailing bytes mean another layout; a short message is an error, not a panic.
    let mut longer = c.clone();
    longer.extend_from_slice(&[0; 8]);
    assert!(
        cdr::decode(t, &longer)
            .unwrap_err()
            .reason
            .contains("left over")
    );
    assert!(cdr::decode(t, &c[..c.len() - 5]).is_err());
    assert!(cdr::decode(t, &[0, 1]).is_err());
}

#[test]
fn a_sequence_longer_than_its_bound_is_refused() {
    let t = Probe::message_type();
    let mut c = cdr::encode(t, &bytes(&probe())).unwrap();
    // The sequence length sits right after header (32 B), small, byte, flag: offset 4 + 32 + 4.
    let at = 4 + 32 + 4;
    assert_eq!(u32::from_le_bytes(c[at..at + 4].try_into().unwrap()), 2);
    c[at..at + 4].copy_from_slice(&5u32.to_le_bytes());
    c.extend_from_slice(&[0; 48]);
    let e = cdr::decode(t, &c).unwrap_err();
    assert!(e.reason.contains("bound 4"), "{e}");
    c[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(cdr::decode(t, &c).is_err());
}

#[test]
fn json_has_the_ros2_names_and_shapes() {
    let j = json::to_json(Probe::message_type(), &bytes(&probe()));
    assert_eq!(j["header"]["stamp"]["sec"], 1);
    assert_eq!(j["header"]["sequence"], 9);
    assert_eq!(j["points"].as_array().unwrap().len(), 2);
    assert_eq!(j["points"][1]["y"], 4.0);
    assert_eq!(j["grid"].as_array().unwrap().len(), 6);
    assert_eq!(j["when"]["nanosec"], 7);
    assert!(j.get("count").is_none());
    assert_eq!(j["small"], -7);
}

#[test]
fn read_refuses_another_type() {
    let p = probe();
    assert!(Point::message_type().read::<Probe>(&bytes(&p)).is_none());
    assert!(
        Probe::message_type()
            .read::<Probe>(&bytes(&p)[1..])
            .is_none()
    );
}

#[test]
fn the_direct_encoder_writes_what_the_cdr_crate_writes() {
    let mut p = probe();
    for count in 0..=4 {
        p.count = count;
        let b = bytes(&p);
        assert_eq!(
            cdr::encode(Probe::message_type(), &b).unwrap(),
            cdr::encode_with_serde(Probe::message_type(), &b).unwrap(),
            "count {count}"
        );
    }
    let h = SampleHeader::message_type();
    let e = h.example_bytes();
    assert_eq!(
        cdr::encode(h, &e).unwrap(),
        cdr::encode_with_serde(h, &e).unwrap()
    );
}

#[test]
fn encoding_after_other_bytes_aligns_from_the_message_not_the_buffer() {
    let t = Probe::message_type();
    let b = bytes(&probe());
    let alone = cdr::encode(t, &b).unwrap();
    // An odd prefix, as when a recorder appends one message after another.
    for prefix in 0..8 {
        let mut out = vec![0xAA; prefix];
        cdr::encode_into(t, &b, &mut out).unwrap();
        assert_eq!(&out[prefix..], &alone[..], "prefix {prefix}");
    }
    let mut out = vec![1, 2, 3];
    assert!(cdr::encode_into(t, &b[1..], &mut out).is_err());
    assert_eq!(
        out,
        [1, 2, 3],
        "a refused sample leaves the buffer as it was"
    );
}
