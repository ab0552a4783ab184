//! OpenIGTLink decoder on arbitrary messages (CRC re-sealed so bodies are reached): never
//! panics; what it accepts survives an encode/decode round trip; a TRANSFORM taken as a pose
//! (`Transform::to_pose`, what the Slicer link does with a `Target`) keeps the message's
//! rotation to its tolerance. Run: `scripts/fuzz.sh` (docs/fuzzing.md).
#![no_main]

use libfuzzer_sys::fuzz_target;
use nalgebra::Matrix3;
use navtwin_devices::openigtlink::{
    Content, HEADER_SIZE, Transform, crc64, decode_message, encode_message,
};

/// The pose of an accepted TRANSFORM has the message's rotation (the 3×3 block passed an
/// orthonormality check within 1e-4 and was re-orthonormalised) and translation.
fn check_pose(t: &Transform) {
    let Ok(pose) = t.to_pose() else {
        return;
    };
    let v = t.0.map(f64::from);
    let r = Matrix3::new(v[0], v[3], v[6], v[1], v[4], v[7], v[2], v[5], v[8]);
    let diff = (pose.rotation_matrix() - r).amax();
    assert!(
        diff < 1e-3,
        "TRANSFORM {v:?} taken as {pose:?} ({diff:e} off)"
    );
    let p = pose.translation();
    assert_eq!([p.x, p.y, p.z], [v[9], v[10], v[11]]);
}

fuzz_target!(|data: &[u8]| {
    let mut bytes = data.to_vec();
    if bytes.len() >= HEADER_SIZE {
        let crc = crc64(&bytes[HEADER_SIZE..]);
        bytes[50..58].copy_from_slice(&crc.to_be_bytes());
    }
    let Ok(m) = decode_message(&bytes) else {
        return;
    };
    if let Content::Transform(t) = &m.content {
        check_pose(t);
    }
    let once = encode_message(&m).expect("a decoded message encodes");
    let again = decode_message(&once).expect("an encoded message decodes");
    assert_eq!(encode_message(&again).expect("encodes"), once);
});
