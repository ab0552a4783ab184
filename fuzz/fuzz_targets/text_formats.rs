//! core's point, pose-set and transform readers on arbitrary text: never panic; accepted
//! points are finite, accepted poses rigid; no more values out than fields in; what is
//! accepted, written by core's writers, reads back the same (points exactly, poses within
//! rounding). Run: `scripts/fuzz.sh` (docs/fuzzing.md).
#![no_main]

use libfuzzer_sys::fuzz_target;
use nalgebra::Matrix3;
use navtwin_core::Pose;
use navtwin_core::formats::{
    parse_points, parse_poses, parse_transform, write_points_3xn, write_points_csv,
    write_poses_csv, write_transform,
};

fn rigid(p: &Pose) -> bool {
    let m = p.to_matrix4();
    let r = m.fixed_view::<3, 3>(0, 0).into_owned();
    m.iter().all(|v| v.is_finite())
        && (r.transpose() * r - Matrix3::identity()).amax() < 1e-6
        && (r.determinant() - 1.0).abs() < 1e-6
}

/// `back` is `p` to rounding (rotations within 1e-9 rad, translations within 1e-9 of
/// their size).
fn same(p: &Pose, back: &Pose) -> bool {
    let (angle, dist) = p.distance(back);
    angle < 1e-9 && dist <= 1e-9 * (1.0 + p.translation().norm())
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let fields = text
        .split(|c: char| c == ',' || c.is_whitespace())
        .filter(|f| !f.is_empty())
        .count();
    if let Ok(points) = parse_points(text) {
        assert!(3 * points.len() <= fields);
        assert!(
            points
                .iter()
                .all(|p| p.coords.iter().all(|v| v.is_finite()))
        );
        let csv = write_points_csv(&points);
        assert_eq!(
            parse_points(&csv).expect("written CSV reads"),
            points,
            "{csv}"
        );
        // Three points in 3×N read as N×3 (the layouts coincide): not compared.
        if points.len() != 3 {
            let cols = write_points_3xn(&points);
            assert_eq!(
                parse_points(&cols).expect("written 3×N reads"),
                points,
                "{cols}"
            );
        }
    }
    if let Ok(poses) = parse_poses(text) {
        assert!(7 * poses.len() <= fields);
        assert!(poses.iter().all(rigid));
        let csv = write_poses_csv(&poses);
        let back = parse_poses(&csv).expect("written poses read");
        assert_eq!(back.len(), poses.len());
        assert!(
            poses
                .iter()
                .zip(&back)
                .all(|(p, b)| same(p, b)),
            "{csv}"
        );
    }
    if let Ok(p) = parse_transform(text) {
        assert!(rigid(&p));
        let file = write_transform(&p);
        let back = parse_transform(&file).expect("a written transform reads");
        assert!(same(&p, &back), "{file}");
    }
});
