//! PLUS sequence metafiles: a file PLUS wrote (devices/tests/data/plus/PROVENANCE.md) read
//! as tracker frames, the writer's header field for field PLUS's, what is written read back
//! to the same transforms, and bad files refused naming the line and field.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use nalgebra::{Rotation3, Vector3};
use navtwin_core::{Pose, RigidBodyState, TrackerFrame};
use navtwin_devices::plus_sequence::{
    SequenceError, SequenceFormat, read_sequence, read_sequence_file, tracker_frames,
    write_nrrd_sequence, write_sequence,
};
use std::path::PathBuf;

fn plus_file() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/plus/ReferenceToRASCalibration.igs.mha")
}

#[test]
fn the_plus_written_file_reads_as_93_frames_of_reference_and_stylus() {
    let seq = read_sequence_file(&plus_file()).unwrap();
    assert_eq!(seq.len(), 93);
    assert_eq!(seq[0].timestamp_s, 196.7208142857271);
    let names: Vec<&str> = seq[0].transforms.iter().map(|t| t.name.as_str()).collect();
    assert_eq!(names, ["ReferenceToTracker", "StylusToTracker"]);
    let stylus = &seq[0].transforms[1];
    assert!(stylus.valid);
    assert_eq!(
        stylus.pose.translation(),
        Vector3::new(19.58, 126.83, -380.09)
    );
    let r = stylus.pose.rotation_matrix();
    assert!((r[(0, 0)] - 0.3903989045413856).abs() < 1e-9);
    assert!((r[(2, 1)] - -0.02654474812118115).abs() < 1e-9);
    let frames = tracker_frames(&seq);
    assert_eq!(frames[92].frame_number, 92);
    let bodies: Vec<&str> = frames[0]
        .rigid_bodies
        .iter()
        .map(|b| b.name.as_str())
        .collect();
    assert_eq!(bodies, ["Reference", "Stylus"]);
    assert!(
        frames
            .iter()
            .all(|f| f.rigid_bodies.iter().all(|b| b.tracking_valid))
    );
    assert_eq!(
        frames[0].body("Reference").unwrap().pose.translation(),
        Vector3::new(60.6, 137.86, -296.49)
    );
}

/// The header fields (names, before the frames) of a sequence file.
fn header_names(text: &str) -> Vec<String> {
    text.lines()
        .filter(|l| !l.starts_with("Seq_Frame"))
        .filter_map(|l| l.split_once('=').map(|(n, _)| n.trim().to_owned()))
        .collect()
}

#[test]
fn the_written_header_has_plus_fields_in_plus_order() {
    let plus = String::from_utf8_lossy(&std::fs::read(plus_file()).unwrap()).into_owned();
    let ours = write_sequence(&[frame(0, 1.0, &[("Stylus", pose(1.0), true)])]);
    assert_eq!(header_names(&ours), header_names(&plus));
    assert!(ours.starts_with("ObjectType = Image\nNDims = 3\n"));
    assert!(ours.contains("\nDimSize = 0 0 1\n"));
    assert!(ours.contains("\nKinds = domain domain list\n"));
    assert!(ours.ends_with("Seq_Frame0000_ImageStatus = INVALID\nElementDataFile = LOCAL\n"));
}

fn pose(a: f64) -> Pose {
    Pose::from_parts(
        Rotation3::from_euler_angles(0.3 * a, -1.1 * a, 2.9 * a),
        Vector3::new(100.0 * a, -0.1 - a, 1e-7 * a),
    )
}

fn frame(n: u64, t: f64, bodies: &[(&str, Pose, bool)]) -> TrackerFrame {
    TrackerFrame {
        frame_number: n,
        timestamp_s: t,
        latency_ms: 0.0,
        rigid_bodies: bodies
            .iter()
            .enumerate()
            .map(|(i, (name, pose, valid))| RigidBodyState {
                id: i as i32 + 1,
                name: (*name).to_owned(),
                pose: *pose,
                markers: vec![],
                mean_error_mm: 0.0,
                tracking_valid: *valid,
            })
            .collect(),
        unlabelled: vec![],
    }
}

#[test]
fn what_is_written_reads_back_to_the_same_transforms() {
    let frames = vec![
        frame(
            7,
            0.125,
            &[("Reference", pose(1.0), true), ("Stylus", pose(2.0), true)],
        ),
        // The stylus lost: INVALID with its recorded pose.
        frame(
            8,
            0.135,
            &[("Reference", pose(1.5), true), ("Stylus", pose(3.0), false)],
        ),
        // The stylus absent: INVALID with its last pose.
        frame(9, 0.145, &[("Reference", pose(0.7), true)]),
    ];
    let text = write_sequence(&frames);
    assert!(text.contains("Seq_Frame0001_StylusToTrackerTransformStatus = INVALID\n"));
    let back = tracker_frames(&read_sequence(text.as_bytes()).unwrap());
    assert_eq!(back.len(), 3);
    let close = |a: &Pose, b: &Pose| (a.to_matrix4() - b.to_matrix4()).amax() < 1e-12;
    for (f, g) in frames.iter().zip(&back) {
        assert_eq!(f.timestamp_s, g.timestamp_s);
        for b in &f.rigid_bodies {
            let c = g.body(&b.name).unwrap();
            assert!(close(&b.pose, &c.pose), "{}", b.name);
            assert_eq!(b.tracking_valid, c.tracking_valid);
        }
    }
    let absent = back[2].body("Stylus").unwrap();
    assert!(!absent.tracking_valid);
    assert!(close(&absent.pose, &pose(3.0)));
}

#[test]
fn the_nrrd_form_holds_the_same_frames_and_ends_at_its_blank_line() {
    let frames = vec![
        frame(
            7,
            0.125,
            &[("Reference", pose(1.0), true), ("Stylus", pose(2.0), true)],
        ),
        frame(8, 0.135, &[("Reference", pose(1.5), true)]),
    ];
    let nrrd = write_nrrd_sequence(&frames);
    assert!(nrrd.starts_with("NRRD0004\n"));
    assert!(nrrd.contains("\nsizes: 1 1 2\n"));
    assert!(nrrd.contains("\nSeq_Frame0001_StylusToTrackerTransformStatus:=INVALID\n"));
    assert!(nrrd.ends_with("Seq_Frame0001_Timestamp:=0.135\n\n"));
    let from_nrrd = read_sequence(nrrd.as_bytes()).unwrap();
    assert_eq!(
        from_nrrd,
        read_sequence(write_sequence(&frames).as_bytes()).unwrap()
    );
    // A header cut before its blank line is refused; CRLF lines read the same.
    let cut = nrrd.trim_end_matches('\n');
    assert_eq!(
        read_sequence(cut.as_bytes()).unwrap_err(),
        SequenceError::NoEnd
    );
    let crlf = nrrd.replace('\n', "\r\n");
    assert_eq!(read_sequence(crlf.as_bytes()).unwrap(), from_nrrd);
    assert_eq!(
        SequenceFormat::of_path("a/b.igs.NRRD".as_ref()),
        SequenceFormat::Nrrd
    );
    assert_eq!(
        SequenceFormat::of_path("a/b.igs.mha".as_ref()),
        SequenceFormat::MetaImage
    );
}

fn error_of(body: &str) -> SequenceError {
    let text =
        format!("ObjectType = Image\nNDims = 3\nDimSize = 0 0 1\n{body}ElementDataFile = LOCAL\n");
    read_sequence(text.as_bytes()).unwrap_err()
}

#[test]
fn bad_files_are_refused_naming_line_and_field() {
    let ok = "Seq_Frame0000_Timestamp = 1\n";
    let m = "1 0 0 1 0 1 0 2 0 0 1 3 0 0 0 1";
    assert_eq!(
        read_sequence("NDims = 3\n".as_bytes()).unwrap_err(),
        SequenceError::NotMetaImage
    );
    let invalid = |line, field: &str, expected| SequenceError::Invalid {
        line,
        field: field.into(),
        expected,
    };
    assert_eq!(
        error_of(&format!("{ok}Seq_Frame0000_AToTrackerTransform = 1 0 0\n")),
        invalid(
            5,
            "Seq_Frame0000_AToTrackerTransform",
            "16 numbers (a 4×4 matrix)"
        )
    );
    assert_eq!(
        error_of(&format!(
            "{ok}Seq_Frame0000_AToTrackerTransform = {m} nan\n"
        )),
        invalid(5, "Seq_Frame0000_AToTrackerTransform", "finite numbers")
    );
    assert_eq!(
        error_of(&format!(
            "{ok}Seq_Frame0000_AToTrackerTransformStatus = MAYBE\n"
        )),
        invalid(
            5,
            "Seq_Frame0000_AToTrackerTransformStatus",
            "OK or INVALID"
        )
    );
    // A sheared matrix is refused when OK, taken as the identity when INVALID.
    let sheared = "1 0.1 0 1 0 1 0 2 0 0 1 3 0 0 0 1";
    assert_eq!(
        error_of(&format!(
            "{ok}Seq_Frame0000_AToTrackerTransform = {sheared}\n"
        )),
        invalid(
            5,
            "Seq_Frame0000_AToTrackerTransform",
            "a rigid 4×4 matrix (status OK)"
        )
    );
    let text = format!(
        "ObjectType = Image\n{ok}Seq_Frame0000_AToTrackerTransform = {sheared}\n\
         Seq_Frame0000_AToTrackerTransformStatus = INVALID\nElementDataFile = LOCAL\n"
    );
    let f = read_sequence(text.as_bytes()).unwrap();
    assert_eq!(f[0].transforms[0].pose, Pose::identity());
    assert_eq!(
        error_of("Seq_Frame0003_Timestamp = 1 2\n"),
        invalid(4, "Seq_Frame0003_Timestamp", "one number")
    );
    assert_eq!(
        error_of(&format!("Seq_Frame0002_AToTrackerTransform = {m}\n")),
        SequenceError::NoTimestamp { frame: 2 }
    );
    assert_eq!(
        error_of("Seq_Framex_Timestamp = 1\n"),
        invalid(4, "Seq_Framex_Timestamp", "Seq_Frame<number>_<field>")
    );
    assert_eq!(
        error_of("garbage line\n"),
        SequenceError::BadLine { line: 4 }
    );
    assert_eq!(error_of(""), SequenceError::Empty);
    assert_eq!(
        read_sequence(format!("ObjectType = Image\n{ok}").as_bytes()).unwrap_err(),
        SequenceError::NoEnd
    );
    // Bytes after ElementDataFile (pixel data) are not read.
    let mut bytes = format!("ObjectType = Image\n{ok}ElementDataFile = LOCAL\n").into_bytes();
    bytes.extend_from_slice(&[0xff, 0x00, 0xfe]);
    assert_eq!(read_sequence(&bytes[..]).unwrap().len(), 1);
}
