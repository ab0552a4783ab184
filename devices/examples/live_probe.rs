//! The live path measured from outside the service, on one clock (docs/latency.md, "From
//! the datagram's send to the TRANSFORM's receipt"): from just before the Motive
//! emulator's `send_to` of a frame's datagram to the moment this peer has read the whole
//! of that frame's tracked TRANSFORMs from `navtwin live`'s OpenIGTLink server.
//!
//! ```text
//! live_probe record --connect 127.0.0.1:18944 --out RECEIPTS [--duration S]
//!     [--targets-every S]
//! live_probe pair SENDS RECEIPTS [COMMANDS]
//! live_probe floor [--rate HZ] [--frames N]
//! ```
//!
//! `record` connects as Slicer does (retrying for 30 s while refused) and reads until the
//! server closes (or `--duration` seconds); per frame's batch of tracked TRANSFORMs
//! (`ReferenceToTracker`, `Reference`, `StylusToTracker`, `Stylus`: consecutive, none
//! twice) it keeps the `CLOCK_MONOTONIC` reading taken when the read that completed the
//! batch returned, and the OpenIGTLink timestamp of the batch's first message, and writes
//! them to RECEIPTS at the end, one line `transforms receipt_monotonic_ns stamp_unix_ns`
//! (the layout of `navtwin_devices::stamp_log`: key, monotonic, wall clock).
//!
//! `pair` joins them with the Motive emulator's send log (`navtwin emulate lab --send-log
//! SENDS`, `navtwin_devices::stamp_log`). Nothing in a TRANSFORM names its frame, but the
//! service stamps each message with the wall clock when it makes it, after its NatNet
//! client returned the frame, and that client returns the newest datagram queued: so a
//! batch is the frame of the latest datagram sent (by the log's wall-clock reading) before
//! the batch's stamp. A second batch for one frame is not paired (counted). The interval
//! is then `receipt_monotonic_ns − send monotonic_ns`, both on `CLOCK_MONOTONIC`, which is
//! system-wide; it is split at the stamp into send → stamp (wall clock on both sides) and
//! stamp → receipt. Percentiles are the sample at rank round((n − 1)·q) of the sorted
//! intervals, as `navtwin live` prints its own.
//!
//! The command path: with `--targets-every S` the probe also sends a `Target` every S
//! seconds (10 mm over the mock-up's corner fiducials 0, 5, 30, 35 in turn, tool down, as
//! the lab-in-a-box test's), and the KukaVarProxy emulator's command log (`navtwin emulate
//! lab --command-log COMMANDS`) has the arrival of each motion command's trigger (a write
//! of a non-zero `COM_ACTION`). `pair` gives a command the frame of its step: the step
//! streams the frame's TRANSFORMs before it polls Slicer and commands, so the step's batch
//! is the latest stamped (wall clock) before the command arrived, and the interval is the
//! command's arrival − that frame's send (monotonic).
//!
//! `floor` measures what one hop of that path costs on this machine with no work in it: a
//! datagram a period (100 Hz by default, as the tracker) sent on loopback to a thread
//! blocked in `recv`, from just before `send_to` to `recv`'s return, on the same clock. The
//! path above has two such wake-ups (the service's, the probe's) besides the service's work.

// A measuring tool: it prints its result (the lints' exemption stops at #[test] code).
#![allow(clippy::print_stdout, clippy::print_stderr)]

use nalgebra::{Rotation3, Vector3};
use navtwin_core::Pose;
use navtwin_devices::clock::monotonic_ns;
use navtwin_devices::openigtlink::{
    Content, HEADER_SIZE, Header, Message, NamePreset, Transform, encode_message,
};
use navtwin_devices::stamp_log::{Stamped, read_stamp_log};
use std::io::{Read, Write};
use std::net::{Ipv4Addr, SocketAddr, TcpStream, UdpSocket};
use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// One frame's tracked TRANSFORMs as read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Receipt {
    /// `CLOCK_MONOTONIC` (ns) when the read that completed the batch returned.
    monotonic_ns: u64,
    /// The OpenIGTLink timestamp of the batch's first message, ns since the Unix epoch.
    stamp_unix_ns: u64,
    /// TRANSFORMs in the batch.
    transforms: u32,
}

/// An OpenIGTLink timestamp (seconds in the high 32 bits, 2⁻³² s in the low) in ns.
fn igtl_ns(t: u64) -> u64 {
    (t >> 32) * 1_000_000_000 + (((t & 0xffff_ffff) * 1_000_000_000) >> 32)
}

/// Groups the messages read into per-frame batches of tracked TRANSFORMs.
struct Batcher {
    /// The tracked transforms' device names.
    tracked: Vec<String>,
    /// The open batch and which names it has (a bit per `tracked` index).
    open: Option<(Receipt, u32)>,
}

impl Batcher {
    fn new(tracked: Vec<String>) -> Self {
        Self {
            tracked,
            open: None,
        }
    }

    /// A message read at `at_ns`; returns the batch it closed, if any.
    fn message(&mut self, h: &Header, at_ns: u64) -> Option<Receipt> {
        let index = (h.type_name == "TRANSFORM")
            .then(|| self.tracked.iter().position(|n| *n == h.device_name))
            .flatten();
        match (index, &mut self.open) {
            (Some(i), Some((r, seen))) if *seen & (1 << i) == 0 => {
                *seen |= 1 << i;
                r.monotonic_ns = at_ns;
                r.transforms += 1;
                None
            }
            (Some(i), _) => self.open.replace((
                Receipt {
                    monotonic_ns: at_ns,
                    stamp_unix_ns: igtl_ns(h.timestamp),
                    transforms: 1,
                },
                1 << i,
            )),
            (None, _) => self.open.take(),
        }
        .map(|(r, _)| r)
    }

    /// The batch still open at the end.
    fn finish(self) -> Option<Receipt> {
        self.open.map(|(r, _)| r)
    }
}

/// Connects, waiting up to 30 s for the server to listen (the service starts after the
/// probe in a script).
fn connect(server: SocketAddr) -> std::io::Result<TcpStream> {
    let start = Instant::now();
    loop {
        match TcpStream::connect_timeout(&server, Duration::from_secs(5)) {
            Err(e)
                if e.kind() == std::io::ErrorKind::ConnectionRefused
                    && start.elapsed() < Duration::from_secs(30) =>
            {
                std::thread::sleep(Duration::from_millis(100));
            }
            other => return other,
        }
    }
}

/// What `record` does besides reading.
struct RecordOptions {
    server: SocketAddr,
    duration: Option<Duration>,
    targets_every: Option<Duration>,
}

/// The `Target` of turn `i`: 10 mm over corner fiducial 0, 5, 30 or 35 of the mock-up (its
/// frame M), the tool pointing down.
fn target_message(i: usize) -> Result<Vec<u8>, String> {
    let corner = navtwin_core::mockup::fiducials()[[0, 5, 30, 35][i % 4]];
    let pose = Pose::from_parts(
        Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI),
        corner.coords + Vector3::new(0.0, 0.0, 10.0),
    );
    let names = NamePreset::Thesis.names();
    encode_message(&Message::new(
        &names.target,
        Content::Transform(Transform::from_pose(&pose)),
    ))
    .map_err(|e| e.to_string())
}

/// Reads the server's stream until it closes or `duration` has passed, sending the targets
/// if asked; the batches read.
fn record(o: &RecordOptions) -> std::io::Result<Vec<Receipt>> {
    let names = NamePreset::Thesis.names();
    let mut batcher = Batcher::new(vec![
        names.reference_to_tracker,
        names.reference,
        names.stylus_to_tracker,
        names.stylus,
    ]);
    let mut stream = connect(o.server)?;
    // Wakes to look at the clock; a read that times out is not an end.
    stream.set_read_timeout(Some(Duration::from_millis(200)))?;
    let start = Instant::now();
    let mut receipts = Vec::with_capacity(16_384);
    let mut buf: Vec<u8> = Vec::with_capacity(1 << 16);
    let mut chunk = vec![0u8; 1 << 16];
    let mut targets = 0;
    while o.duration.is_none_or(|d| start.elapsed() < d) {
        if let Some(every) = o.targets_every
            && start.elapsed() >= every * (targets + 1)
        {
            let m = target_message(targets as usize).map_err(std::io::Error::other)?;
            stream.write_all(&m)?;
            targets += 1;
        }
        let n = match stream.read(&mut chunk) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                continue;
            }
            Err(e) => return Err(e),
        };
        let at = monotonic_ns();
        buf.extend_from_slice(&chunk[..n]);
        let mut used = 0;
        while buf.len() - used >= HEADER_SIZE {
            let h = Header::decode(&buf[used..used + HEADER_SIZE])
                .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))?;
            let end = used + HEADER_SIZE + h.body_size as usize;
            if buf.len() < end {
                break;
            }
            receipts.extend(batcher.message(&h, at));
            used = end;
        }
        buf.drain(..used);
    }
    receipts.extend(batcher.finish());
    Ok(receipts)
}

/// Writes the receipts in the stamp log's layout (key: the batch's TRANSFORMs).
fn write_receipts(path: &Path, receipts: &[Receipt]) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    for r in receipts {
        writeln!(w, "{} {} {}", r.transforms, r.monotonic_ns, r.stamp_unix_ns)?;
    }
    w.flush()
}

/// Reads what [`write_receipts`] wrote.
fn read_receipts(path: &Path) -> std::io::Result<Vec<Receipt>> {
    Ok(read_stamp_log(path)?
        .into_iter()
        .map(|s| Receipt {
            monotonic_ns: s.monotonic_ns,
            stamp_unix_ns: s.unix_ns,
            transforms: u32::try_from(s.key).unwrap_or(u32::MAX),
        })
        .collect())
}

/// A batch paired with its frame's send.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Paired {
    frame_number: u64,
    /// The frame's send, `CLOCK_MONOTONIC` (ns).
    send_monotonic_ns: u64,
    /// The batch's stamp, wall clock (ns).
    stamp_unix_ns: u64,
    /// Receipt − send, `CLOCK_MONOTONIC` (ns).
    total_ns: u64,
    /// The service's stamp − send, wall clock (ns).
    to_stamp_ns: u64,
    /// The frame's receipt came after the next frame's datagram was sent.
    after_next_send: bool,
}

/// What [`pair`] made of two logs.
#[derive(Debug, Default, PartialEq, Eq)]
struct Pairing {
    paired: Vec<Paired>,
    /// Receipts stamped before the first datagram of the log.
    before_first_send: usize,
    /// Receipts of a frame paired already.
    duplicate: usize,
    /// Receipts read before their frame's datagram was sent: impossible on one clock, so a
    /// wrong pairing or a wall clock stepped during the run.
    read_before_sent: usize,
    /// Frames between the first and the last paired whose batch never came.
    frames_without_receipt: usize,
}

/// Pairs each receipt with the latest datagram sent (wall clock) before its stamp; of two
/// receipts of one frame, the one read first.
fn pair(sends: &[Stamped], receipts: &[Receipt]) -> Pairing {
    let mut sends = sends.to_vec();
    sends.sort_by_key(|s| s.unix_ns);
    let mut receipts = receipts.to_vec();
    receipts.sort_by_key(|r| r.monotonic_ns);
    let mut taken = vec![false; sends.len()];
    let mut out = Pairing::default();
    for r in &receipts {
        let Some(i) = sends
            .partition_point(|s| s.unix_ns <= r.stamp_unix_ns)
            .checked_sub(1)
        else {
            out.before_first_send += 1;
            continue;
        };
        let s = sends[i];
        if taken[i] {
            out.duplicate += 1;
            continue;
        }
        let Some(total_ns) = r.monotonic_ns.checked_sub(s.monotonic_ns) else {
            out.read_before_sent += 1;
            continue;
        };
        taken[i] = true;
        out.paired.push(Paired {
            frame_number: s.key,
            send_monotonic_ns: s.monotonic_ns,
            stamp_unix_ns: r.stamp_unix_ns,
            total_ns,
            to_stamp_ns: r.stamp_unix_ns - s.unix_ns,
            after_next_send: sends
                .get(i + 1)
                .is_some_and(|n| n.monotonic_ns < r.monotonic_ns),
        });
    }
    if let (Some(first), Some(last)) = (
        taken.iter().position(|&t| t),
        taken.iter().rposition(|&t| t),
    ) {
        out.frames_without_receipt = taken[first..=last].iter().filter(|&&t| !t).count();
    }
    out
}

/// Each command's interval from its step's frame's send (ns), and how many commands came
/// before any paired batch. `paired` in stamp order (as [`pair`] gives them).
fn pair_commands(paired: &[Paired], commands: &[Stamped]) -> (Vec<u64>, usize) {
    let mut out = Vec::with_capacity(commands.len());
    let mut unpaired = 0;
    for c in commands {
        let step = paired
            .partition_point(|p| p.stamp_unix_ns <= c.unix_ns)
            .checked_sub(1)
            .and_then(|i| c.monotonic_ns.checked_sub(paired[i].send_monotonic_ns));
        match step {
            Some(ns) => out.push(ns),
            None => unpaired += 1,
        }
    }
    (out, unpaired)
}

/// p50, p99, p99.5, p99.9 and max (µs) of intervals in ns.
fn percentiles(mut ns: Vec<u64>) -> Option<[f64; 5]> {
    if ns.is_empty() {
        return None;
    }
    ns.sort_unstable();
    let at = |q: f64| ns[((ns.len() - 1) as f64 * q).round() as usize] as f64 / 1e3;
    Some([at(0.5), at(0.99), at(0.995), at(0.999), at(1.0)])
}

fn line(what: &str, ns: Vec<u64>) -> String {
    match percentiles(ns) {
        Some([p50, p99, p995, p999, max]) => format!(
            "{what}: p50 {p50:.0} µs, p99 {p99:.0} µs, p99.5 {p995:.0} µs, p99.9 {p999:.0} µs, max {max:.0} µs"
        ),
        None => format!("{what}: none"),
    }
}

fn report(sends: &[Stamped], receipts: &[Receipt], commands: Option<&[Stamped]>) -> String {
    let p = pair(sends, receipts);
    let offsets = sends
        .iter()
        .map(|s| i128::from(s.unix_ns) - i128::from(s.monotonic_ns));
    let spread_us = match (offsets.clone().min(), offsets.max()) {
        (Some(lo), Some(hi)) => (hi - lo) as f64 / 1e3,
        _ => 0.0,
    };
    let total = p.paired.iter().map(|q| q.total_ns).collect();
    let to_stamp = p.paired.iter().map(|q| q.to_stamp_ns).collect();
    let from_stamp = p
        .paired
        .iter()
        .map(|q| q.total_ns.saturating_sub(q.to_stamp_ns))
        .collect();
    [
        format!(
            "{} datagrams sent, {} batches of tracked TRANSFORMs read, {} paired",
            sends.len(),
            receipts.len(),
            p.paired.len()
        ),
        line("datagram sent -> TRANSFORMs read", total),
        line("  sent -> the service's stamp", to_stamp),
        line("  stamp -> read", from_stamp),
        format!(
            "not paired: {} stamped before the first send, {} a frame's second batch, {} read before sent",
            p.before_first_send, p.duplicate, p.read_before_sent
        ),
        format!(
            "frames without a batch between the first and last paired: {}; batches read after the next frame's send: {}",
            p.frames_without_receipt,
            p.paired.iter().filter(|q| q.after_next_send).count()
        ),
        format!("wall clock − monotonic over the send log: spread {spread_us:.1} µs"),
    ]
    .into_iter()
    .chain(commands.map(|c| {
        let (ns, unpaired) = pair_commands(&p.paired, c);
        format!(
            "{}; {} commands, {unpaired} before any batch",
            line("datagram sent -> its step's COM_ACTION at the robot's side", ns),
            c.len()
        )
    }))
    .collect::<Vec<_>>()
    .join("\n")
}

/// One loopback datagram every `1 / rate_hz` s to a thread blocked in `recv`: the time from
/// just before `send_to` to `recv`'s return, per datagram (ns).
fn floor(rate_hz: f64, frames: usize) -> std::io::Result<Vec<u64>> {
    let rx = UdpSocket::bind((Ipv4Addr::LOCALHOST, 0))?;
    let to = rx.local_addr()?;
    let reader = std::thread::spawn(move || -> std::io::Result<Vec<u64>> {
        let mut buf = [0u8; 8];
        let mut out = Vec::with_capacity(frames);
        for _ in 0..frames {
            rx.recv(&mut buf)?;
            out.push(monotonic_ns().saturating_sub(u64::from_le_bytes(buf)));
        }
        Ok(out)
    });
    let tx = UdpSocket::bind((Ipv4Addr::LOCALHOST, 0))?;
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    for _ in 0..frames {
        std::thread::sleep(period);
        tx.send_to(&monotonic_ns().to_le_bytes(), to)?;
    }
    reader
        .join()
        .map_err(|_| std::io::Error::other("reader panicked"))?
}

fn usage() -> ExitCode {
    eprintln!(
        "usage: live_probe record --connect ADDR --out RECEIPTS [--duration S] [--targets-every S]\n       live_probe pair SENDS RECEIPTS [COMMANDS]\n       live_probe floor [--rate HZ] [--frames N]"
    );
    ExitCode::from(2)
}

fn run(args: &[String]) -> Result<String, String> {
    let flag = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
    };
    match args.first().map(String::as_str) {
        Some("record") => {
            let server: SocketAddr = flag("--connect")
                .ok_or("--connect ADDR")?
                .parse()
                .map_err(|e| format!("--connect: {e}"))?;
            let out = Path::new(flag("--out").ok_or("--out RECEIPTS")?);
            let seconds = |name: &str| {
                flag(name)
                    .map(|d| d.parse::<f64>().map(Duration::from_secs_f64))
                    .transpose()
                    .map_err(|e| format!("{name}: {e}"))
            };
            let o = RecordOptions {
                server,
                duration: seconds("--duration")?,
                targets_every: seconds("--targets-every")?,
            };
            let receipts = record(&o).map_err(|e| format!("{server}: {e}"))?;
            write_receipts(out, &receipts).map_err(|e| format!("{}: {e}", out.display()))?;
            Ok(format!(
                "{} batches of tracked TRANSFORMs read, written to {}",
                receipts.len(),
                out.display()
            ))
        }
        Some("pair") => {
            let (sends, receipts, commands) = match args {
                [_, s, r] => (s, r, None),
                [_, s, r, c] => (s, r, Some(c)),
                _ => return Err("pair SENDS RECEIPTS [COMMANDS]".into()),
            };
            let sends = read_stamp_log(Path::new(sends)).map_err(|e| e.to_string())?;
            let receipts = read_receipts(Path::new(receipts)).map_err(|e| e.to_string())?;
            let commands = commands
                .map(|c| read_stamp_log(Path::new(c)))
                .transpose()
                .map_err(|e| e.to_string())?;
            Ok(report(&sends, &receipts, commands.as_deref()))
        }
        Some("floor") => {
            let rate: f64 = flag("--rate")
                .map_or(Ok(100.0), |r| r.parse())
                .map_err(|e| format!("--rate: {e}"))?;
            let frames: usize = flag("--frames")
                .map_or(Ok(2000), |n| n.parse())
                .map_err(|e| format!("--frames: {e}"))?;
            if !(rate > 0.0 && rate.is_finite()) || frames == 0 {
                return Err("--rate > 0 and --frames > 0".into());
            }
            let ns = floor(rate, frames).map_err(|e| e.to_string())?;
            Ok(line(
                &format!("{frames} loopback datagrams at {rate} Hz, send -> recv returns"),
                ns,
            ))
        }
        _ => Err(String::new()),
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(out) => {
            println!("{out}");
            ExitCode::SUCCESS
        }
        Err(e) if e.is_empty() => usage(),
        Err(e) => {
            eprintln!("live_probe: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;
    /// Wall clock − monotonic in the synthetic logs.
    const OFFSET: u64 = 1_766_000_000 * 1_000_000_000;

    fn send(frame_number: u64, monotonic_ns: u64) -> Stamped {
        Stamped {
            key: frame_number,
            monotonic_ns,
            unix_ns: monotonic_ns + OFFSET,
        }
    }

    /// A batch stamped `stamp_us` after frame `n`'s send and read `read_us` after it.
    fn receipt(sends: &[Stamped], n: u64, stamp_us: u64, read_us: u64) -> Receipt {
        let s = sends[usize::try_from(n).unwrap() - 1];
        Receipt {
            monotonic_ns: s.monotonic_ns + read_us * 1000,
            stamp_unix_ns: s.unix_ns + stamp_us * 1000,
            transforms: 2,
        }
    }

    /// Six frames 10 ms apart: frame 1 on time; frame 2 never sent on; frame 3 late (stamped
    /// 4 ms after its send, read 12 ms after it, after frame 4 went out: paired with 3, not
    /// with the latest send before the read); frame 4 twice, read after frame 3 (the second
    /// not paired); frame 5 on time; a batch stamped before the first send; and one read
    /// "before" its send (stamped after frame 6's send, read 1 ns before it).
    #[test]
    fn batches_pair_with_the_latest_send_before_their_stamp() {
        let sends: Vec<Stamped> = (1..=6).map(|n| send(n, 5 * MS + n * 10 * MS)).collect();
        let early = Receipt {
            monotonic_ns: 5 * MS,
            stamp_unix_ns: 5 * MS + OFFSET,
            transforms: 2,
        };
        let mut read_before_sent = receipt(&sends, 6, 30, 0);
        read_before_sent.monotonic_ns -= 1;
        let receipts = [
            early,
            receipt(&sends, 1, 40, 90),
            receipt(&sends, 3, 4000, 12_000),
            receipt(&sends, 4, 2100, 2500),
            receipt(&sends, 4, 9000, 9100),
            receipt(&sends, 5, 35, 70),
            read_before_sent,
        ];
        let p = pair(&sends, &receipts);
        let got: Vec<(u64, u64, u64, bool)> = p
            .paired
            .iter()
            .map(|q| {
                (
                    q.frame_number,
                    q.total_ns / 1000,
                    q.to_stamp_ns / 1000,
                    q.after_next_send,
                )
            })
            .collect();
        assert_eq!(
            got,
            [
                (1, 90, 40, false),
                (3, 12_000, 4000, true),
                (4, 2500, 2100, false),
                (5, 70, 35, false)
            ]
        );
        assert_eq!(
            (p.before_first_send, p.duplicate, p.read_before_sent),
            (1, 1, 1)
        );
        assert_eq!(p.frames_without_receipt, 1, "frame 2");
        // Receipts in any order pair the same (frame 4's first read is the one kept).
        let mut reversed = receipts;
        reversed.reverse();
        assert_eq!(pair(&sends, &reversed), p);
    }

    /// A command takes the frame of the latest batch stamped before it arrived: frames 1
    /// and 2 paired (batches stamped 40 µs after their sends), a command arriving 300 µs
    /// after frame 1's send (its step), one 9.9 ms after it (still frame 1's step: frame 2's
    /// batch is stamped later), one 500 µs after frame 2's send, and one before any batch.
    #[test]
    fn a_command_pairs_with_its_steps_frame() {
        let sends: Vec<Stamped> = (1..=2).map(|n| send(n, n * 10 * MS)).collect();
        let receipts = [receipt(&sends, 1, 40, 90), receipt(&sends, 2, 40, 90)];
        let p = pair(&sends, &receipts);
        let command = |n: usize, after_us: u64| Stamped {
            key: 1,
            monotonic_ns: sends[n - 1].monotonic_ns + after_us * 1000,
            unix_ns: sends[n - 1].unix_ns + after_us * 1000,
        };
        let early = Stamped {
            key: 1,
            monotonic_ns: 5 * MS,
            unix_ns: 5 * MS + OFFSET,
        };
        let (ns, unpaired) = pair_commands(
            &p.paired,
            &[command(1, 300), command(1, 9900), command(2, 500), early],
        );
        assert_eq!(ns, [300_000, 9_900_000, 500_000]);
        assert_eq!(unpaired, 1);
    }

    #[test]
    fn receipts_round_trip_through_the_stamp_logs_layout() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("receipts");
        let receipts = [
            Receipt {
                monotonic_ns: 1,
                stamp_unix_ns: u64::MAX,
                transforms: 2,
            },
            Receipt {
                monotonic_ns: 3,
                stamp_unix_ns: 0,
                transforms: 4,
            },
        ];
        write_receipts(&path, &receipts).unwrap();
        assert_eq!(read_receipts(&path).unwrap(), receipts);
        std::fs::write(&path, "1 2\n").unwrap();
        assert!(read_receipts(&path).is_err(), "a short line is refused");
    }

    #[test]
    fn percentiles_are_the_samples_at_rank_round_n_minus_1_q() {
        let ns: Vec<u64> = (1..=1001).map(|i| i * 1000).collect();
        assert_eq!(percentiles(ns), Some([501.0, 991.0, 996.0, 1000.0, 1001.0]));
        assert_eq!(percentiles(Vec::new()), None);
    }

    fn header(type_name: &str, device_name: &str, timestamp: u64) -> Header {
        Header {
            version: 1,
            type_name: type_name.into(),
            device_name: device_name.into(),
            timestamp,
            body_size: 48,
            crc: 0,
        }
    }

    /// A batch is the run of tracked TRANSFORMs, none twice; its time is its last member's
    /// read, its stamp its first member's. `Current` (a TRANSFORM not tracked) and a STATUS
    /// end a batch; a tracked name seen again starts the next.
    #[test]
    fn a_frames_batch_ends_at_an_untracked_message_or_a_repeated_name() {
        let mut b = Batcher::new(vec!["ReferenceToTracker".into(), "Reference".into()]);
        let s = |secs: u64| secs << 32;
        let mut out = Vec::new();
        for (h, at) in [
            (header("TRANSFORM", "ReferenceToTracker", s(1)), 10),
            (header("TRANSFORM", "Reference", s(2)), 11),
            (header("TRANSFORM", "Current", s(3)), 12),
            (header("TRANSFORM", "ReferenceToTracker", s(4)), 20),
            (header("TRANSFORM", "Reference", s(5)), 25),
            (header("TRANSFORM", "ReferenceToTracker", s(6)), 30),
            (header("STATUS", "Navigation", s(7)), 31),
            (header("TRANSFORM", "Reference", s(8)), 40),
        ] {
            out.extend(b.message(&h, at));
        }
        out.extend(b.finish());
        let got: Vec<(u64, u64, u32)> = out
            .iter()
            .map(|r| {
                (
                    r.monotonic_ns,
                    r.stamp_unix_ns / 1_000_000_000,
                    r.transforms,
                )
            })
            .collect();
        assert_eq!(got, [(11, 1, 2), (25, 4, 2), (30, 6, 1), (40, 8, 1)]);
    }

    #[test]
    fn igtl_timestamps_convert_to_ns_exactly() {
        assert_eq!(
            igtl_ns((1_766_000_000 << 32) | (1 << 31)),
            1_766_000_000_500_000_000
        );
        assert_eq!(igtl_ns(0xffff_ffff), 999_999_999);
    }
}
