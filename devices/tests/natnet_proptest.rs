//! The NatNet decoder never panics on arbitrary bytes nor on mutated Motive captures, and
//! whatever it accepts survives an encode/decode round trip.

// Test code: its helpers outside #[test] unwrap and print too (clippy.toml covers #[test] only).
#![allow(clippy::expect_used, clippy::print_stderr)]

mod natnet_support;

use navtwin_devices::natnet::{Version, decode_packet, encode_packet};
use proptest::prelude::*;

fn versions() -> impl Strategy<Value = Version> {
    (0u8..4, 0u8..10).prop_map(|(a, b)| Version([a, b, 0, 0]))
}

/// Decoding never panics, and what is accepted re-encodes to bytes that decode and
/// re-encode to themselves (floats compared bitwise, so NaNs count too).
fn check(bytes: &[u8], v: Version) {
    let Ok(p) = decode_packet(bytes, v) else {
        return;
    };
    // A 256-byte sender name without terminator decodes but is not NatNet's to send.
    let Ok(once) = encode_packet(&p, v) else {
        return;
    };
    let again = decode_packet(&once, v).expect("an encoded packet decodes");
    assert_eq!(encode_packet(&again, v).expect("encodes"), once);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600), v in versions()) {
        check(&bytes, v);
    }

    #[test]
    fn framed_arbitrary_payloads_never_panic(id in 0u16..10, payload in proptest::collection::vec(any::<u8>(), 0..600)) {
        let mut bytes = id.to_le_bytes().to_vec();
        bytes.extend_from_slice(&(payload.len() as u16).to_le_bytes());
        bytes.extend_from_slice(&payload);
        check(&bytes, Version::V2_7);
    }

    #[test]
    fn mutated_captures_never_panic(which in 0usize..3, edits in proptest::collection::vec((0usize..343, any::<u8>()), 1..8)) {
        let name = ["natnet/m172_000.bin", "natnet/m172_001.bin", "natnet/m172_002.bin"][which];
        let mut bytes = natnet_support::reference(name);
        for (at, b) in edits {
            let i = at % bytes.len();
            bytes[i] = b;
        }
        check(&bytes, Version::V2_7);
    }
}
