//! Recording reader on arbitrary files (magic, version and a valid header put in front half
//! the time so records are reached): never panics, never reads past the input, and what it
//! accepts writes back to the same bytes, header included (run: `cargo +nightly fuzz run
//! record_read` in devices/fuzz).
#![no_main]

use libfuzzer_sys::fuzz_target;
use navtwin_devices::record::{FileDigest, Header, MAGIC, RecordReader, Recorder, VERSION};

fuzz_target!(|data: &[u8]| {
    let file = match data.split_first() {
        Some((&b, rest)) if b & 1 == 0 => {
            let header = Header {
                navtwin_version: "0.1.0".into(),
                started_unix_ns: u64::from(b),
                files: vec![FileDigest::of_bytes("config", "live.toml", rest)],
            };
            let mut file = Recorder::with_header(Vec::new(), &header)
                .expect("header written")
                .finish()
                .expect("flushed");
            file.extend_from_slice(rest);
            file
        }
        Some((&b, rest)) if b & 2 == 0 => {
            let mut file = MAGIC.to_vec();
            file.extend_from_slice(&VERSION.to_le_bytes());
            file.extend_from_slice(rest);
            file
        }
        _ => data.to_vec(),
    };
    let Ok(reader) = RecordReader::new(file.as_slice()) else {
        return;
    };
    let header = reader.header().clone();
    let records: Vec<_> = reader.map_while(Result::ok).collect();
    let mut out = Recorder::with_header(Vec::new(), &header).expect("an accepted header writes");
    for r in &records {
        out.record_at(r.channel, r.t_ns, &r.bytes)
            .expect("an accepted record writes");
    }
    let written = out.finish().expect("flushed");
    assert!(written.len() <= file.len());
    assert_eq!(written, file[..written.len()]);
});
