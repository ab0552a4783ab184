//! Test support for navtwin's tests, a dev-dependency only (no crate may depend on it
//! normally: `tests/architecture.rs` checks it).
//!
//! - [`ports`]: sockets bound on 127.0.0.1 port 0 and handed over bound, so that no other
//!   process can take the port between choosing it and using it (the "bind, read the
//!   port, drop the socket" race).
//! - [`FakeRobot`]: one configurable [`navtwin_core::Robot`] (a fixed or followed pose,
//!   motion until stopped or for some reads, slow reads, a cut link, refusals, a
//!   controller speed, an inner robot to wrap) that records what it was asked.
//! - [`FakeSlicer`]: one [`navtwin_core::SlicerLink`] that plays a script of polls (or a
//!   stream) and records what it was sent.
//! - [`Journal`]: one log both fakes can write to, for tests of the order of calls.
//!
//! It depends on navtwin-core only, so that devices' and nav's own unit tests can use it
//! (a crate's unit tests that used a testkit depending on that crate would see its types
//! twice). Its shared state ignores lock poisoning: a panicking test thread must not hide
//! what the fake recorded from the assertion that follows.

pub mod ports;
mod robot;
mod slicer;

pub use robot::{FakeRobot, Motion};
pub use slicer::{FakeSlicer, Sent};

use navtwin_core::sync::lock;
use std::sync::{Arc, Mutex};

/// One ordered log of the calls the fakes attached to it received ("robot state",
/// "slicer transform Reference", …: see [`FakeRobot::journal`], [`FakeSlicer::journal`]).
#[derive(Debug, Clone, Default)]
pub struct Journal(Arc<Mutex<Vec<String>>>);

impl Journal {
    /// Appends an entry.
    pub fn note(&self, entry: impl Into<String>) {
        lock(&self.0).push(entry.into());
    }

    /// The entries so far, oldest first.
    pub fn entries(&self) -> Vec<String> {
        lock(&self.0).clone()
    }

    /// The index of the first entry equal to `entry`.
    pub fn position(&self, entry: &str) -> Option<usize> {
        lock(&self.0).iter().position(|e| e == entry)
    }
}
