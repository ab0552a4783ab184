//! The real Motive 1.7.2 captures of `devices/tests/data/natnet` decode to the values in its
//! README and re-encode byte for byte; the tracker-frame mapping converts metres to mm.

// Test code: its helpers outside #[test] unwrap and print too (clippy.toml covers #[test] only).
#![allow(clippy::expect_used, clippy::print_stderr)]

mod natnet_support;

use natnet_support::reference;
use navtwin_devices::natnet::{
    NatNetError, Packet, Version, body_names, decode_packet, encode_packet, to_tracker_frame,
};
use std::collections::HashMap;

/// f32 values in the README are printed to about 6 significant digits.
fn close(a: f32, b: f64, rel: f64) -> bool {
    (f64::from(a) - b).abs() <= rel * b.abs().max(1e-6)
}

fn frame(name: &str) -> navtwin_devices::natnet::FrameOfData {
    match decode_packet(&reference(name), Version::V2_7).expect("capture decodes") {
        Packet::FrameOfData(f) => f,
        other => panic!("{name}: not a frame: {other:?}"),
    }
}

#[test]
fn ping_response_matches_readme_and_reencodes() {
    let bytes = reference("natnet/m172_000.bin");
    assert_eq!(bytes.len(), 268);
    let p = decode_packet(&bytes, Version::V2_7).unwrap();
    let Packet::PingResponse(s) = &p else {
        panic!("not a ping response: {p:?}")
    };
    assert_eq!(s.app_name, "NatNetLib");
    assert_eq!(s.app_version, Version([2, 7, 0, 0]));
    assert_eq!(s.natnet_version, Version::V2_7);
    assert_eq!(encode_packet(&p, Version::V2_7).unwrap(), bytes);
}

#[test]
fn frame_411213_matches_readme() {
    let f = frame("natnet/m172_001.bin");
    assert_eq!(f.frame_number, 411213);
    let names: Vec<_> = f.marker_sets.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["Rigid Body 1", "all"]);
    assert!(f.marker_sets.iter().all(|s| s.markers.len() == 3));
    let m0 = f.marker_sets[0].markers[0];
    for (a, b) in m0.iter().zip([-0.0536843, 0.0994262, -1.3985370]) {
        assert!(close(*a, b, 1e-6), "{a} vs {b}");
    }
    assert_eq!(f.unlabelled_markers.len(), 2);
    for (a, b) in f.unlabelled_markers[0]
        .iter()
        .zip([-0.2540554, 0.0554425, -1.4323176])
    {
        assert!(close(*a, b, 1e-6), "{a} vs {b}");
    }
    assert_eq!(f.rigid_bodies.len(), 1);
    let rb = &f.rigid_bodies[0];
    assert_eq!(rb.id, 1);
    for (a, b) in rb.position.iter().zip([0.00601963, 0.0958076, -1.4075972]) {
        assert!(close(*a, b, 1e-6), "{a} vs {b}");
    }
    for (a, b) in rb
        .orientation
        .iter()
        .zip([-0.000206474, -0.000233633, 0.0000561086, 1.0])
    {
        assert!(close(*a, b, 1e-5), "{a} vs {b}");
    }
    assert_eq!(rb.marker_ids, [1, 2, 3]);
    assert!(rb.marker_sizes.iter().all(|&s| close(s, 0.024, 1e-6)));
    assert!(close(rb.mean_error, 2.1634e-5, 1e-4));
    assert!(rb.tracking_valid());
    assert!(f.skeletons.is_empty());
    assert_eq!(f.labelled_markers.len(), 3);
    let ids: Vec<_> = f.labelled_markers.iter().map(|m| m.id).collect();
    assert_eq!(ids, [1, 2, 3]);
    assert!(
        f.labelled_markers
            .iter()
            .all(|m| close(m.size, 0.024, 1e-6) && m.params == 2)
    );
    assert!(close(f.latency, 3426.7749, 1e-7));
    assert_eq!((f.timecode, f.timecode_sub), (0, 0));
    assert!((f.timestamp - 3426.775).abs() < 1e-9);
    assert_eq!(f.params, 0);
}

#[test]
fn frame_411214_matches_readme() {
    let f = frame("natnet/m172_002.bin");
    assert_eq!(f.frame_number, 411214);
    for (a, b) in f.rigid_bodies[0]
        .position
        .iter()
        .zip([0.00602026, 0.0958073, -1.4075897])
    {
        assert!(close(*a, b, 1e-6), "{a} vs {b}");
    }
    assert!((f.timestamp - 3426.78333).abs() < 1e-5);
}

#[test]
fn frames_reencode_byte_for_byte() {
    for name in ["natnet/m172_001.bin", "natnet/m172_002.bin"] {
        let bytes = reference(name);
        let p = decode_packet(&bytes, Version::V2_7).unwrap();
        assert_eq!(encode_packet(&p, Version::V2_7).unwrap(), bytes, "{name}");
    }
}

#[test]
fn unknown_versions_are_refused_by_name() {
    let bytes = reference("natnet/m172_001.bin");
    for v in [
        Version([3, 0, 0, 0]),
        Version([2, 9, 0, 0]),
        Version([1, 5, 0, 0]),
    ] {
        let e = decode_packet(&bytes, v).unwrap_err();
        assert_eq!(e, NatNetError::UnsupportedVersion(v));
        assert!(e.to_string().contains(&v.to_string()), "{e}");
    }
}

#[test]
fn older_layouts_read_the_capture_differently_and_fail_cleanly() {
    // The 2.7 capture read as 2.6 has its double timestamp taken as a float: 4 bytes
    // remain, which the decoder reports instead of guessing.
    let bytes = reference("natnet/m172_001.bin");
    assert!(decode_packet(&bytes, Version([2, 6, 0, 0])).is_err());
}

#[test]
fn every_truncation_of_a_capture_is_an_error() {
    let bytes = reference("natnet/m172_001.bin");
    for cut in 0..bytes.len() {
        let mut short = bytes[..cut].to_vec();
        // Keep the header's size honest so the payload parser itself sees the cut.
        if cut >= 4 {
            let n = (cut - 4) as u16;
            short[2..4].copy_from_slice(&n.to_le_bytes());
        }
        assert!(
            decode_packet(&short, Version::V2_7).is_err(),
            "cut at {cut}"
        );
    }
}

#[test]
fn tracker_frame_is_in_millimetres() {
    let f = frame("natnet/m172_001.bin");
    let names = HashMap::from([(1, "Rigid Body 1".to_string())]);
    let t = to_tracker_frame(&f, &names, 10.0).unwrap();
    assert_eq!(t.frame_number, 411213);
    assert_eq!(t.latency_ms, 10.0);
    let b = t.body("Rigid Body 1").expect("named from the model");
    let p = b.pose.translation();
    assert!((p.x - 6.01963).abs() < 1e-4 && (p.y - 95.8076).abs() < 1e-3);
    assert!((p.z + 1407.5972).abs() < 1e-3);
    assert!((b.mean_error_mm - 0.021634).abs() < 1e-5);
    assert!(b.tracking_valid);
    assert_eq!(b.markers.len(), 3);
    assert!((t.unlabelled[0].x + 254.0554).abs() < 1e-3);
    // Without a model definition the body is named by its id.
    let t = to_tracker_frame(&f, &body_names(&Default::default()), 10.0).unwrap();
    assert_eq!(t.rigid_bodies[0].name, "1");
}

#[test]
fn model_definitions_round_trip_every_dataset_kind() {
    use navtwin_devices::natnet::{DataDescription, ModelDefs, RigidBodyDescription};
    let rb = |name: &str, id| RigidBodyDescription {
        name: name.into(),
        id,
        parent_id: -1,
        offset: [0.001, -0.002, 0.5],
    };
    let defs = ModelDefs {
        datasets: vec![
            DataDescription::MarkerSet {
                name: "Stylus".into(),
                marker_names: vec!["Marker1".into(), "Marker2".into()],
            },
            DataDescription::RigidBody(rb("Stylus", 1)),
            DataDescription::Skeleton {
                name: "Arm".into(),
                id: 7,
                rigid_bodies: vec![rb("Upper", 1), rb("Lower", 2)],
            },
        ],
    };
    let p = Packet::ModelDef(defs.clone());
    let bytes = encode_packet(&p, Version::V2_7).unwrap();
    assert_eq!(decode_packet(&bytes, Version::V2_7).unwrap(), p);
    assert_eq!(
        body_names(&defs).get(&1).map(String::as_str),
        Some("Stylus")
    );
    // A name NatNet cannot carry is refused, not truncated.
    let long = Packet::ModelDef(ModelDefs {
        datasets: vec![DataDescription::RigidBody(rb(&"x".repeat(256), 1))],
    });
    assert!(matches!(
        encode_packet(&long, Version::V2_7),
        Err(NatNetError::TooLarge(_))
    ));
}

#[test]
fn a_hostile_count_is_refused_without_allocating() {
    // Frame 1 claiming i32::MAX marker sets in a 12-byte payload.
    let mut bytes = vec![7, 0, 8, 0];
    bytes.extend_from_slice(&1i32.to_le_bytes());
    bytes.extend_from_slice(&i32::MAX.to_le_bytes());
    assert!(matches!(
        decode_packet(&bytes, Version::V2_7),
        Err(NatNetError::BadCount { .. })
    ));
    let mut neg = bytes.clone();
    neg[8..12].copy_from_slice(&(-1i32).to_le_bytes());
    assert!(matches!(
        decode_packet(&neg, Version::V2_7),
        Err(NatNetError::BadCount { .. })
    ));
}
