//! The OpenIGTLink decoder never panics on arbitrary bytes nor on mutated reference
//! messages (CRC fixed up so the body parsers are reached), and what it accepts survives
//! an encode/decode round trip.

// Test code: its helpers outside #[test] unwrap and print too (clippy.toml covers #[test] only).
#![allow(clippy::expect_used, clippy::print_stderr)]

mod natnet_support;

use navtwin_devices::openigtlink::{Content, crc64, decode_message, encode_message};
use proptest::prelude::*;

const FILES: [&str; 7] = [
    "transform.bin",
    "transformFormat2.bin",
    "position.bin",
    "positionFormat2.bin",
    "point.bin",
    "string.bin",
    "status.bin",
];

/// Decoding never panics, and what is accepted re-encodes to bytes that decode and
/// re-encode to themselves.
fn round_trip(bytes: &[u8]) {
    let Ok(m) = decode_message(bytes) else { return };
    let once = encode_message(&m).expect("a decoded message encodes");
    let again = decode_message(&once).expect("an encoded message decodes");
    assert_eq!(encode_message(&again).expect("encodes"), once);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        round_trip(&bytes);
    }

    #[test]
    fn arbitrary_bodies_of_every_type_never_panic(
        t in prop::sample::select(vec!["TRANSFORM", "POSITION", "POINT", "STRING", "STATUS", "TDATA", "GET_TRANS", "STT_TDATA", "IMAGE"]),
        body in proptest::collection::vec(any::<u8>(), 0..300),
    ) {
        let _ = Content::decode(t, &body);
    }

    #[test]
    fn mutated_references_with_valid_crc(which in 0usize..7, edits in proptest::collection::vec((0usize..466, any::<u8>()), 1..6)) {
        let mut bytes = natnet_support::reference(&format!("openigtlink/{}", FILES[which]));
        for (at, b) in edits {
            let i = at % bytes.len();
            bytes[i] = b;
        }
        // Re-seal the body so the mutation reaches the body parsers.
        let crc = crc64(&bytes[58..]);
        bytes[50..58].copy_from_slice(&crc.to_be_bytes());
        round_trip(&bytes);
    }

    #[test]
    fn arbitrary_v2_extended_headers(
        ext in 10u16..16,
        meta_header in 0u16..20,
        meta_size in prop_oneof![0u32..4, 35u32..45],
        count in 0u16..4,
    ) {
        let mut bytes = natnet_support::reference("openigtlink/transformFormat2.bin");
        bytes[58..60].copy_from_slice(&ext.to_be_bytes());
        bytes[60..62].copy_from_slice(&meta_header.to_be_bytes());
        bytes[62..66].copy_from_slice(&meta_size.to_be_bytes());
        let at = bytes.len() - 57; // the metadata entry count of the reference
        bytes[at..at + 2].copy_from_slice(&count.to_be_bytes());
        let crc = crc64(&bytes[58..]);
        bytes[50..58].copy_from_slice(&crc.to_be_bytes());
        round_trip(&bytes);
    }
}
