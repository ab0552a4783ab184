//! Shared pieces of the lab-in-a-box tests (`navtwin emulate lab`, the calibrate verbs and
//! `navtwin live` as processes, a pyigtl Slicer stand-in): the processes and their output,
//! the emulator's truth log, the targets, and a configuration on ports of its own.
#![allow(dead_code)] // each test binary uses part of it

use nalgebra::{Point3, Rotation3, Vector3};
use navtwin_core::Pose;
use navtwin_lab::live::emulate::TruthLine;
use navtwin_testkit::ports::{released_tcp_port, released_udp_port};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// The repository root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

/// The interpreter with pyigtl: `NAVTWIN_PYTHON`, else the workspace venv (required on CI).
pub fn python() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("NAVTWIN_PYTHON") {
        return Some(p.into());
    }
    let venv = workspace().join(".venv/bin/python");
    if venv.exists() {
        return Some(venv);
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "no Python for the Slicer peer (set NAVTWIN_PYTHON)"
    );
    eprintln!("skipping: no Python interpreter (set NAVTWIN_PYTHON or create .venv)");
    None
}

/// A child process killed when dropped (a failed assertion leaves no server behind).
pub struct Running(pub Child);

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Lines of a child's pipe on a channel.
pub fn lines_of(r: impl std::io::Read + Send + 'static) -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(r).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    rx
}

pub fn wait_for(rx: &mpsc::Receiver<String>, needle: &str, timeout: Duration) -> String {
    let deadline = Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let line = rx
            .recv_timeout(left)
            .unwrap_or_else(|_| panic!("no `{needle}` within {timeout:?}"));
        if line.contains(needle) {
            return line;
        }
    }
}

pub fn navtwin(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_navtwin"));
    c.current_dir(workspace()).args(args);
    c
}

/// Runs `command` to its end, asserts that it succeeded (its stdout and stderr in the
/// message, after `what`) and returns its stdout.
pub fn succeeds(command: &mut Command, what: &str) -> String {
    let out = command.output().unwrap();
    let said = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{what}: {said}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    said
}

/// The last line of the truth log.
pub fn last_truth(path: &Path) -> Option<TruthLine> {
    let text = std::fs::read_to_string(path).ok()?;
    text.lines()
        .rev()
        .find_map(|l| serde_json::from_str::<TruthLine>(l).ok())
}

pub fn tool_tip(path: &Path) -> Point3<f64> {
    Point3::from(last_truth(path).expect("a truth line").tool_tip_m)
}

/// Waits until the tool tip has left `from` by more than 1 mm and then stood still
/// (moved < 0.01 mm) for 0.5 s; returns where it stands.
pub fn arrival(truth: &Path, from: Point3<f64>, timeout: Duration) -> Point3<f64> {
    let deadline = Instant::now() + timeout;
    let mut left = false;
    let mut still_since: Option<(Instant, Point3<f64>)> = None;
    while Instant::now() < deadline {
        let tip = tool_tip(truth);
        left |= (tip - from).norm() > 1.0;
        if left {
            match still_since {
                Some((t0, p)) if (tip - p).norm() < 0.01 => {
                    if t0.elapsed() >= Duration::from_millis(500) {
                        return tip;
                    }
                }
                _ => still_since = Some((Instant::now(), tip)),
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    panic!("the tool did not arrive within {timeout:?} (left {from}: {left})");
}

/// The tool 10 mm over corner fiducial `i`, z into the model: a `Target` as the README's
/// Slicer peer sends it.
pub fn over_corner(i: usize) -> Pose {
    let corner = navtwin_core::mockup::fiducials()[i];
    Pose::from_parts(
        Rotation3::from_axis_angle(&Vector3::y_axis(), std::f64::consts::PI),
        corner.coords + Vector3::new(0.0, 0.0, 10.0),
    )
}

pub fn send_target(peer: &mut ChildStdin, pose: &Pose) {
    let m = pose.to_matrix4();
    let values: Vec<String> = (0..4)
        .flat_map(|r| (0..4).map(move |c| (r, c)))
        .map(|(r, c)| format!("{}", m[(r, c)]))
        .collect();
    writeln!(peer, "target {}", values.join(" ")).unwrap();
    peer.flush().unwrap();
}

/// Starts the emulated lab (`navtwin emulate lab …`, the command given) and waits until its
/// stand-in operator listens: every emulator is up then. Killed when dropped.
pub fn emulated_lab(mut command: Command) -> Running {
    let mut emulator = command
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let emulator_err = lines_of(emulator.stderr.take().unwrap());
    let running = Running(emulator);
    wait_for(
        &emulator_err,
        "stand-in operator on",
        Duration::from_secs(120),
    );
    running
}

/// `navtwin live` as a process and the pyigtl Slicer peer (`tests/peers/slicer_peer.py`)
/// connected to its OpenIGTLink server: both killed when dropped.
pub struct LiveSession {
    /// `navtwin live`.
    pub live: Running,
    /// Its standard error, a line at a time.
    pub live_err: mpsc::Receiver<String>,
    /// The peer's commands (`target …`, `go`).
    pub peer_in: ChildStdin,
    /// What the peer prints (`connected`, the STATUS texts).
    pub peer_out: mpsc::Receiver<String>,
    _peer: Running,
}

impl LiveSession {
    /// Starts `navtwin live ARGS`, waits for its server, and connects the peer to
    /// 127.0.0.1:`slicer_port` with `python`.
    pub fn start(python: &Path, args: &[&str], slicer_port: u16) -> Self {
        let mut live = navtwin(args)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let live_err = lines_of(live.stderr.take().unwrap());
        let live = Running(live);
        wait_for(&live_err, "OpenIGTLink server on", Duration::from_secs(60));
        let mut peer = Command::new(python)
            .arg(workspace().join("tests/peers/slicer_peer.py"))
            .args(["127.0.0.1", &slicer_port.to_string()])
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let peer_out = lines_of(peer.stdout.take().unwrap());
        let peer_in = peer.stdin.take().unwrap();
        let session = Self {
            live,
            live_err,
            peer_in,
            peer_out,
            _peer: Running(peer),
        };
        wait_for(&session.peer_out, "connected", Duration::from_secs(30));
        session
    }

    /// Sends `target`, waits until the service says it is pending, and sends the go.
    pub fn target_with_go(&mut self, target: &Pose) {
        send_target(&mut self.peer_in, target);
        wait_for(
            &self.peer_out,
            "pending: send the STRING Go",
            Duration::from_secs(10),
        );
        writeln!(self.peer_in, "go").unwrap();
        self.peer_in.flush().unwrap();
    }
}

/// The port of the address a `… server on ADDR` line ends with (a server bound on port 0
/// says where it listens).
pub fn served_port(line: &str) -> u16 {
    line.rsplit(':')
        .next()
        .and_then(|p| p.trim().parse().ok())
        .unwrap_or_else(|| panic!("no port at the end of `{line}`"))
}

/// The ports of an emulated lab of its own.
#[derive(Debug, Clone, Copy)]
pub struct LabPorts {
    /// Motive's command port (UDP).
    pub command: u16,
    /// Motive's data stream (UDP, unicast).
    pub data: u16,
    /// KukaVarProxy (TCP).
    pub kvp: u16,
    /// The stand-in operator (TCP).
    pub operator: u16,
    /// The navigation service's OpenIGTLink server (TCP).
    pub slicer: u16,
}

impl LabPorts {
    /// Ports free now, released for the two processes' configurations and arguments
    /// (each binds its own: there is no socket to hand another process here).
    pub fn free() -> Self {
        let (udp, tcp) = (
            || released_udp_port().unwrap(),
            || released_tcp_port().unwrap(),
        );
        Self {
            command: udp(),
            data: udp(),
            kvp: tcp(),
            operator: tcp(),
            slicer: tcp(),
        }
    }

    /// `config/lab-in-a-box.toml` with its calibration files in `dir`, its parameter file
    /// by absolute path and these ports.
    pub fn config(&self, dir: &Path) -> String {
        std::fs::read_to_string(workspace().join("config/lab-in-a-box.toml"))
            .unwrap()
            .replace(
                "\"../target/lab-in-a-box/",
                &format!("\"{}/", dir.display()),
            )
            .replace(
                "\"../scenarios/params.toml\"",
                &format!("{:?}", workspace().join("scenarios/params.toml")),
            )
            .replace(
                "command_port = 1510",
                &format!("command_port = {}", self.command),
            )
            .replace("data_port = 1511", &format!("data_port = {}", self.data))
            .replace("port = 7000", &format!("port = {}", self.kvp))
            .replace("127.0.0.1:7001", &format!("127.0.0.1:{}", self.operator))
            .replace("port = 18944", &format!("port = {}", self.slicer))
    }

    /// `navtwin emulate lab CONFIG` serving on these ports.
    pub fn emulate(&self, config: &str) -> Command {
        let (command, kvp) = (self.command.to_string(), self.kvp.to_string());
        let (data, operator) = (
            format!("127.0.0.1:{}", self.data),
            format!("127.0.0.1:{}", self.operator),
        );
        navtwin(&[
            "emulate",
            "lab",
            config,
            "--command-port",
            &command,
            "--unicast",
            &data,
            "--kvp-port",
            &kvp,
            "--operator",
            &operator,
        ])
    }
}
