//! KukaVarProxy framing, request/reply decoders and KRL value parsers on arbitrary bytes:
//! never panic; a frame stays inside the buffer; what decodes re-encodes to the same bytes;
//! a KRL value parsed writes back as text that parses to the same value (run: `scripts/fuzz.sh`, docs/fuzzing.md).
#![no_main]

use libfuzzer_sys::fuzz_target;
use navtwin_devices::kukavarproxy::codec::{
    MAX_FRAME_LEN, decode_reply, decode_request, encode_reply, encode_request, split_frame,
};
use navtwin_devices::kukavarproxy::{E6Axis, E6Pos, KrlFrame, KrlValue};

/// A value parsed from KRL text writes as KRL that parses back to a value written the same.
fn round_trip<V: KrlValue>(text: &str) {
    let Ok(v) = V::parse_krl(text) else {
        return;
    };
    let Ok(krl) = v.to_krl() else {
        return;
    };
    let back = V::parse_krl(&krl).unwrap_or_else(|e| panic!("{text:?} written as {krl:?}: {e}"));
    assert_eq!(back.to_krl().ok().as_ref(), Some(&krl), "{text:?}");
}

fuzz_target!(|data: &[u8]| {
    let _ = decode_request(data);
    let _ = decode_reply(data);
    if let Some((_, frame, len)) = split_frame(data) {
        assert!(len <= data.len() && len <= MAX_FRAME_LEN && frame.len() == len);
        if let Ok(r) = decode_request(frame) {
            assert_eq!(encode_request(&r).expect("re-encodes"), frame);
        }
        if let Ok(r) = decode_reply(frame) {
            assert_eq!(encode_reply(&r).expect("re-encodes"), frame);
        }
    }
    if let Ok(text) = std::str::from_utf8(data) {
        round_trip::<E6Pos>(text);
        round_trip::<E6Axis>(text);
        round_trip::<KrlFrame>(text);
        round_trip::<f64>(text);
        round_trip::<i32>(text);
        round_trip::<bool>(text);
    }
});
