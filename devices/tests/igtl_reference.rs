//! The OpenIGTLink library's reference messages of `devices/tests/data/openigtlink` decode to
//! their known values and re-encode byte for byte; bad CRCs and cut messages are refused.

// Test code: its helpers outside #[test] unwrap and print too (clippy.toml covers #[test] only).
#![allow(clippy::expect_used, clippy::print_stderr)]

mod natnet_support;

use nalgebra::{Rotation3, Vector3};
use natnet_support::reference;
use navtwin_core::Pose;
use navtwin_devices::openigtlink::{
    Content, IgtlError, MetaData, Orientation, Transform, crc64, decode_message, encode_message,
    timestamp_from_secs, timestamp_to_secs,
};

const FILES: [&str; 7] = [
    "transform.bin",
    "transformFormat2.bin",
    "position.bin",
    "positionFormat2.bin",
    "point.bin",
    "string.bin",
    "status.bin",
];

fn load(name: &str) -> (Vec<u8>, navtwin_devices::openigtlink::Message) {
    let bytes = reference(&format!("openigtlink/{name}"));
    let m = decode_message(&bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_eq!(m.device_name, "DeviceName", "{name}");
    assert_eq!(m.timestamp, 0x0000_0000_4996_02d4, "{name}");
    (bytes, m)
}

fn patient_metadata() -> Option<Vec<MetaData>> {
    Some(vec![
        MetaData {
            key: "First patient age".into(),
            encoding: 3,
            value: b"22".to_vec(),
        },
        MetaData {
            key: "Second patient age".into(),
            encoding: 3,
            value: b"25".to_vec(),
        },
    ])
}

#[test]
fn all_reference_messages_reencode_byte_for_byte() {
    for name in FILES {
        let (bytes, m) = load(name);
        assert_eq!(encode_message(&m).unwrap(), bytes, "{name}");
    }
}

const TRANSFORM: [f32; 12] = [
    -0.954892, 0.196632, -0.222525, -0.196632, 0.142857, 0.970014, 0.222525, 0.970014, -0.0977491,
    46.0531, 19.4709, 46.0531,
];

#[test]
fn transform_v1_and_v2() {
    let (bytes, m) = load("transform.bin");
    assert_eq!(bytes.len(), 106);
    assert_eq!(m.header_version, 1);
    assert_eq!(
        u64::from_be_bytes(bytes[50..58].try_into().unwrap()),
        0xf6dd2b8eb4df6dd2
    );
    let Content::Transform(t) = m.content else {
        panic!("{m:?}")
    };
    for (a, b) in t.0.iter().zip(TRANSFORM) {
        assert!((a - b).abs() < 1e-6, "{a} vs {b}");
    }
    // The library's test matrix is a rotation within f32 rounding.
    let pose = t.to_pose().expect("rigid");
    assert!((pose.translation() - Vector3::new(46.0531, 19.4709, 46.0531)).norm() < 1e-4);

    let (bytes, m) = load("transformFormat2.bin");
    assert_eq!(bytes.len(), 175);
    assert_eq!(m.header_version, 2);
    assert_eq!(m.message_id, 1);
    assert_eq!(m.metadata, patient_metadata());
    assert_eq!(crc64(&bytes[58..]), 0xf698f64fdae266dd);
    assert_eq!(m.content, Content::Transform(t));
}

#[test]
fn position_v1_and_v2() {
    for name in ["position.bin", "positionFormat2.bin"] {
        let (_, m) = load(name);
        let Content::Position(p) = &m.content else {
            panic!("{m:?}")
        };
        assert_eq!(p.position, [46.0531, 19.4709, 46.0531]);
        let Orientation::Xyzw(q) = p.orientation else {
            panic!("{p:?}")
        };
        for (a, b) in q.iter().zip([0.0, 0.5773503, 0.5773503, 0.3333333]) {
            assert!((a - b).abs() < 1e-6, "{name}: {a} vs {b}");
        }
    }
    let (_, m) = load("positionFormat2.bin");
    assert_eq!(m.metadata, patient_metadata());
}

#[test]
fn point_string_status() {
    let (_, m) = load("point.bin");
    let Content::Point(points) = &m.content else {
        panic!("{m:?}")
    };
    assert_eq!(points.len(), 3);
    let want = [
        ([255, 0, 0, 255], [10.0, 15.0, 20.0], 5.0),
        ([0, 255, 0, 255], [25.0, 30.0, 35.0], 3.0),
        ([0, 0, 255, 255], [40.0, 45.0, 50.0], 1.0),
    ];
    for (i, (p, (rgba, xyz, d))) in points.iter().zip(want).enumerate() {
        assert_eq!(p.name, format!("POINT_DESCRIPTION_{i}"));
        assert_eq!(p.group, "Landmark");
        assert_eq!(p.owner, "IMAGE_0");
        assert_eq!((p.rgba, p.position, p.diameter), (rgba, xyz, d));
    }
    let (_, m) = load("string.bin");
    let Content::String(s) = &m.content else {
        panic!("{m:?}")
    };
    assert_eq!((s.encoding, s.text.as_str()), (3, "Welcome to OpenIGTLink"));
    let (_, m) = load("status.bin");
    let Content::Status(s) = &m.content else {
        panic!("{m:?}")
    };
    assert_eq!((s.code, s.subcode), (15, 10));
    assert_eq!(s.error_name, "ACTUATOR_DISABLED");
    assert_eq!(s.message, "Actuator A is disabled.");
}

#[test]
fn a_flipped_bit_fails_the_crc() {
    for name in FILES {
        let mut bytes = reference(&format!("openigtlink/{name}"));
        let last = bytes.len() - 1;
        bytes[last] ^= 0x01;
        assert!(
            matches!(decode_message(&bytes), Err(IgtlError::BadCrc { .. })),
            "{name}"
        );
    }
}

#[test]
fn cut_messages_are_errors() {
    for name in FILES {
        let bytes = reference(&format!("openigtlink/{name}"));
        for cut in 0..bytes.len() {
            assert!(
                decode_message(&bytes[..cut]).is_err(),
                "{name} cut at {cut}"
            );
        }
    }
}

#[test]
fn pose_survives_the_f32_transform() {
    let pose = Pose::from_parts(
        Rotation3::from_euler_angles(0.3, -1.1, 2.0),
        Vector3::new(-120.5, 33.25, 1402.0),
    );
    let back = Transform::from_pose(&pose).to_pose().unwrap();
    // f32 keeps ~7 digits: 1.4 m to 1e-4 mm, angles to 1e-6 rad.
    assert!((back.translation() - pose.translation()).norm() < 1e-3);
    assert!((back.iso.rotation.inverse() * pose.iso.rotation).angle() < 1e-6);
    let sheared = Transform([1.0, 0.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
    assert!(matches!(sheared.to_pose(), Err(IgtlError::NotRigid(_))));
}

#[test]
fn timestamps_are_seconds_and_binary_fractions() {
    let t = timestamp_from_secs(1_700_000_000.25);
    assert_eq!(t >> 32, 1_700_000_000);
    assert_eq!(t & 0xffff_ffff, 1 << 30);
    assert!((timestamp_to_secs(t) - 1_700_000_000.25).abs() < 1e-6);
    assert_eq!(timestamp_from_secs(f64::NAN), 0);
}

#[test]
fn a_one_byte_metadata_header_is_malformed_not_a_panic() {
    // Found by cargo-fuzz: a v2 body whose metadata header is 1 byte long.
    let mut bytes = reference("openigtlink/transformFormat2.bin");
    bytes[60..62].copy_from_slice(&1u16.to_be_bytes());
    bytes[62..66].copy_from_slice(&0u32.to_be_bytes());
    let crc = crc64(&bytes[58..]);
    bytes[50..58].copy_from_slice(&crc.to_be_bytes());
    assert!(matches!(
        decode_message(&bytes),
        Err(IgtlError::Malformed(_))
    ));
}
