//! OpenIGTLink decoder on arbitrary messages (CRC re-sealed so bodies are reached): never
//! panics; what it accepts survives an encode/decode round trip (run: `scripts/fuzz.sh`,
//! docs/fuzzing.md).
#![no_main]

use libfuzzer_sys::fuzz_target;
use navtwin_devices::openigtlink::{HEADER_SIZE, crc64, decode_message, encode_message};

fuzz_target!(|data: &[u8]| {
    let mut bytes = data.to_vec();
    if bytes.len() >= HEADER_SIZE {
        let crc = crc64(&bytes[HEADER_SIZE..]);
        bytes[50..58].copy_from_slice(&crc.to_be_bytes());
    }
    let Ok(m) = decode_message(&bytes) else {
        return;
    };
    let once = encode_message(&m).expect("a decoded message encodes");
    let again = decode_message(&once).expect("an encoded message decodes");
    assert_eq!(encode_message(&again).expect("encodes"), once);
});
