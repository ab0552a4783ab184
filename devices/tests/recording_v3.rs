//! Recording format v3 through files (docs/recording.md): a record damaged anywhere in its
//! payload is refused by the reader and the replay naming its index; a torn last record is
//! dropped by the replay; the header (navtwin's version, the start, the files' SHA-256)
//! round-trips; files of the older versions are refused naming their version.

// Test code: its helpers outside #[test] unwrap too (clippy.toml covers #[test] only).
#![allow(clippy::unwrap_used)]

use navtwin_devices::record::{
    Channel, FileDigest, Header, MAGIC, RecordError, RecordReader, Recorder,
};
use navtwin_devices::replay::Feed;
use std::path::Path;

const RECORDS: usize = 6;

fn payload(k: usize) -> Vec<u8> {
    (0..20 + 7 * k).map(|i| (i * 31 + k) as u8).collect()
}

/// Writes a recording of `RECORDS` records; returns the header and each record's offset.
fn write(path: &Path, dir: &Path) -> (Header, Vec<u64>) {
    let config = dir.join("live.toml");
    std::fs::write(&config, "[devices]\ntracker = \"sim\"\n").unwrap();
    let stylus = dir.join("stylus_calib_trans.csv");
    std::fs::write(&stylus, "1,0,0,0\n0,1,0,0\n0,0,1,0\n0,0,0,1\n").unwrap();
    let files = [
        ("config", config),
        ("environment", dir.join("missing.csv")),
        ("stylus", stylus),
    ]
    .iter()
    .filter_map(|(role, p)| FileDigest::of_file(role, p).unwrap())
    .collect();
    let header = Header::new("0.1.0", files);
    let mut w = Recorder::create(path, &header).unwrap();
    for k in 0..RECORDS {
        let channel = [Channel::NatNetData, Channel::KukaVarProxy][k % 2];
        w.record_at(channel, 1000 * k as u64, &payload(k)).unwrap();
    }
    drop(w); // dropping flushes and fsyncs, as finishing does
    let bytes = std::fs::read(path).unwrap();
    let first = bytes.len()
        - (0..RECORDS)
            .map(|k| 13 + payload(k).len() + 4)
            .sum::<usize>();
    let offsets = (0..RECORDS)
        .scan(first, |at, k| {
            let o = *at;
            *at += 13 + payload(k).len() + 4;
            Some(o as u64)
        })
        .collect();
    (header, offsets)
}

#[test]
fn the_header_round_trips_with_the_files_digests() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.navtwrec");
    let (header, _) = write(&path, dir.path());
    let reader = RecordReader::open(&path).unwrap();
    assert_eq!(reader.header(), &header);
    let h = reader.header();
    assert_eq!(h.navtwin_version, "0.1.0");
    let now_ns = navtwin_devices::clock::unix_now().as_nanos() as u64;
    assert!(h.started_unix_ns <= now_ns && now_ns - h.started_unix_ns < 60_000_000_000);
    // The missing calibration file is not in the header; the others are, by content.
    let roles: Vec<&str> = h.files.iter().map(|f| f.role.as_str()).collect();
    assert_eq!(roles, ["config", "stylus"]);
    let config = h.file("config").unwrap();
    assert_eq!(
        config,
        &FileDigest::of_bytes("config", &config.path, b"[devices]\ntracker = \"sim\"\n")
    );
    assert_eq!(config.sha256_hex().len(), 64);
    assert_eq!(reader.count(), RECORDS);
    let feed = Feed::open(&path).unwrap();
    assert_eq!(feed.header().as_ref(), Some(&header));
    assert_eq!((feed.remaining(), feed.cut_at()), (RECORDS, None));
}

#[test]
fn a_flipped_payload_byte_in_record_k_is_refused_naming_k() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.navtwrec");
    let (_, offsets) = write(&path, dir.path());
    let whole = std::fs::read(&path).unwrap();
    for (k, &offset) in offsets.iter().enumerate() {
        for at in [0, payload(k).len() / 2, payload(k).len() - 1] {
            let mut bad = whole.clone();
            bad[offset as usize + 13 + at] ^= 0x01;
            std::fs::write(&path, &bad).unwrap();
            let damaged = RecordError::Damaged {
                index: k as u64,
                offset,
            };
            let read: Vec<_> = RecordReader::open(&path).unwrap().collect();
            assert_eq!(read.len(), k + 1, "record {k}");
            assert!(read[..k].iter().all(Result::is_ok));
            assert_eq!(read[k].as_ref().err(), Some(&damaged));
            // The replay refuses the file, naming the record.
            let err = Feed::open(&path).err();
            assert_eq!(err.as_ref(), Some(&damaged), "record {k} byte {at}");
            assert!(err.unwrap().to_string().contains(&format!("record {k} ")));
        }
    }
    // The last record damaged is refused too, not taken for a torn end.
    let mut bad = whole;
    let n = bad.len();
    bad[n - 1] ^= 0x80; // its CRC
    std::fs::write(&path, &bad).unwrap();
    assert!(matches!(
        Feed::open(&path),
        Err(RecordError::Damaged { index, .. }) if index == RECORDS as u64 - 1
    ));
}

#[test]
fn a_torn_last_record_is_dropped_by_the_replay() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.navtwrec");
    let (_, offsets) = write(&path, dir.path());
    let whole = std::fs::read(&path).unwrap();
    let last = *offsets.last().unwrap() as usize;
    // Cut in the head, the payload and the CRC of the last record.
    for cut in [last + 1, last + 12, last + 13, last + 20, whole.len() - 1] {
        std::fs::write(&path, &whole[..cut]).unwrap();
        let read: Vec<_> = RecordReader::open(&path).unwrap().collect();
        assert_eq!(
            read.last(),
            Some(&Err(RecordError::Truncated {
                offset: last as u64
            }))
        );
        let feed = Feed::open(&path).unwrap();
        assert_eq!(feed.remaining(), RECORDS - 1, "cut at {cut}");
        assert_eq!(feed.cut_at(), Some(last as u64));
    }
}

#[test]
fn older_versions_are_refused_naming_their_version() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("v2.navtwrec");
    for v in [1u16, 2, 5] {
        let mut file = MAGIC.to_vec();
        file.extend_from_slice(&v.to_le_bytes());
        // A v2 record: channel, time, length, bytes.
        file.extend_from_slice(&[1, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 7]);
        std::fs::write(&path, &file).unwrap();
        let err = Feed::open(&path).err().unwrap();
        assert_eq!(err, RecordError::Version(v));
        assert!(err.to_string().contains(&format!("version {v}")), "{err}");
    }
}
