//! Test support shared by the NatNet and OpenIGTLink tests: the reference messages of
//! `devices/tests/data/`, where the Python peers are, and a bounded way to run a peer script.
#![allow(dead_code)]

use std::io::Read;
use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The workspace root (the parent of this crate).
pub fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("crate has a parent")
        .to_path_buf()
}

/// The reference data of this crate's tests (`devices/tests/data/`, see its README.md).
pub fn data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join("data")
}

/// Reads a reference message of `devices/tests/data/`, e.g. `"natnet/m172_001.bin"`.
pub fn reference(rel: &str) -> Vec<u8> {
    let p = data_dir().join(rel);
    std::fs::read(&p).unwrap_or_else(|e| panic!("reference data {}: {e}", p.display()))
}

/// The Python interpreter with the peers: env `NAVTWIN_PYTHON`, else the workspace venv.
/// Without one the test is skipped, except under CI where that is a failure.
pub fn python() -> Option<PathBuf> {
    let p = std::env::var_os("NAVTWIN_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace().join(".venv").join("bin").join("python"));
    if p.exists() {
        return Some(p);
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "no Python peer at {} (set NAVTWIN_PYTHON)",
        p.display()
    );
    eprintln!("skipped: no Python peer at {}", p.display());
    None
}

/// Starts an inline Python script with arguments; stdout and stderr are piped.
pub fn spawn_python(python: &PathBuf, script: &str, args: &[String]) -> Child {
    spawn_python_with(python, script, args, Stdio::null())
}

/// [`spawn_python`] with `socket` as the script's stdin (`socket.socket(fileno=0)` takes
/// it): a socket bound here, so the peer's port is never free for another process.
#[cfg(unix)]
pub fn spawn_python_on(
    python: &PathBuf,
    script: &str,
    args: &[String],
    socket: UdpSocket,
) -> Child {
    spawn_python_with(
        python,
        script,
        args,
        std::os::fd::OwnedFd::from(socket).into(),
    )
}

fn spawn_python_with(python: &PathBuf, script: &str, args: &[String], stdin: Stdio) -> Child {
    Command::new(python)
        .arg("-c")
        .arg(script)
        .args(args)
        .stdin(stdin)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python starts")
}

/// Waits for a child at most `limit` (killing it then) and returns (success, stdout, stderr).
pub fn finish(mut child: Child, limit: Duration) -> (bool, String, String) {
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break Some(s);
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let mut out = String::new();
    let mut err = String::new();
    if let Some(mut o) = child.stdout.take() {
        let _ = o.read_to_string(&mut out);
    }
    if let Some(mut e) = child.stderr.take() {
        let _ = e.read_to_string(&mut err);
    }
    (status.is_some_and(|s| s.success()), out, err)
}
