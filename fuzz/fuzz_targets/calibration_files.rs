//! The calibration file readers (numpy `savetxt` 4×4 and Slicer `.tfm`) on arbitrary text:
//! never panic; what is accepted is a finite rigid pose, and the file its writer makes of it
//! reads back as the same pose (within rounding). Run: `scripts/fuzz.sh` (docs/fuzzing.md).
#![no_main]

use libfuzzer_sys::fuzz_target;
use nalgebra::Matrix3;
use navtwin_core::Pose;
use navtwin_devices::calibration_files::{
    format_savetxt_matrix, format_tfm, parse_savetxt_matrix, parse_tfm,
};

fn check_rigid(p: &Pose) {
    let m = p.to_matrix4();
    let r = m.fixed_view::<3, 3>(0, 0).into_owned();
    assert!(m.iter().all(|v| v.is_finite()));
    assert!((r.transpose() * r - Matrix3::identity()).amax() < 1e-6);
    assert!((r.determinant() - 1.0).abs() < 1e-6);
}

/// `back` is `p` to rounding: the rotations within 1e-9 rad, the translations within 1e-9
/// of their size.
fn check_same(p: &Pose, back: &Pose, file: &str) {
    let (angle, dist) = p.distance(back);
    let scale = 1.0 + p.translation().norm();
    assert!(
        angle < 1e-9 && dist <= 1e-9 * scale,
        "{p:?} written as\n{file}\nreads back as {back:?}"
    );
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(p) = parse_savetxt_matrix(text) {
        check_rigid(&p);
        let file = format_savetxt_matrix(&p);
        let back = parse_savetxt_matrix(&file).expect("a written savetxt matrix reads");
        check_same(&p, &back, &file);
    }
    if let Ok(p) = parse_tfm(text) {
        check_rigid(&p);
        let file = format_tfm(&p);
        let back = parse_tfm(&file).expect("a written .tfm reads");
        check_same(&p, &back, &file);
    }
});
