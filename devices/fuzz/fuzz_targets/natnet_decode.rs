//! NatNet decoder on arbitrary datagrams, the first byte choosing the version 2.0–2.9
//! (`7` is Motive 1.7.2's 2.7): never panics; what it accepts re-encodes, and that encoding
//! decodes and re-encodes to itself (floats compared bitwise). A 2.7 frame of data or model
//! definitions re-encodes to the very bytes of the message (every field of those layouts is
//! kept); the one thing accepted that does not re-encode is a sender name filling its
//! 256-byte field without a terminator. Run: `scripts/fuzz.sh` (docs/fuzzing.md).
#![no_main]

use libfuzzer_sys::fuzz_target;
use navtwin_devices::natnet::{NatNetError, Packet, Version, decode_packet, encode_packet};

fuzz_target!(|data: &[u8]| {
    let (v, bytes) = match data.split_first() {
        Some((&minor, rest)) => (Version([2, minor % 10, 0, 0]), rest),
        None => return,
    };
    let Ok(p) = decode_packet(bytes, v) else {
        return;
    };
    let once = match encode_packet(&p, v) {
        Ok(once) => once,
        Err(NatNetError::TooLarge("application name")) => {
            assert!(matches!(p, Packet::Ping(Some(_)) | Packet::PingResponse(_)));
            return;
        }
        Err(e) => panic!("a decoded {p:?} does not encode: {e}"),
    };
    if v == Version::V2_7 && matches!(p, Packet::FrameOfData(_) | Packet::ModelDef(_)) {
        let n = 4 + usize::from(u16::from_le_bytes([bytes[2], bytes[3]]));
        assert_eq!(
            once,
            bytes[..n],
            "a 2.7 message re-encodes to its own bytes"
        );
    }
    let again = decode_packet(&once, v).expect("an encoded packet decodes");
    assert_eq!(encode_packet(&again, v).expect("encodes"), once);
});
