//! The clocks of the live side, read here and nowhere else: the core takes time through
//! its [`Clock`] trait (a replay hands in the recorded readings), and devices is the lowest
//! crate that touches the operating system (docs/architecture.md).

use navtwin_core::Clock;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Time since the Unix epoch now (zero for a wall clock set before 1970).
pub fn unix_now() -> Duration {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or(Duration::ZERO)
}

/// Whole seconds since the Unix epoch now (0 for a clock before 1970).
pub fn unix_now_s() -> u64 {
    unix_now().as_secs()
}

/// `CLOCK_MONOTONIC` now, in nanoseconds: the clock `Instant` reads on Linux, here as a
/// number another process can compare, since the clock is system-wide (the latency probe
/// of docs/latency.md, "From the datagram's send to the TRANSFORM's receipt", stamps a
/// datagram's send in the Motive emulator and its TRANSFORM's receipt in the peer with it).
pub fn monotonic_ns() -> u64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    // Never negative (the clock counts from boot).
    (t.tv_sec as u64) * 1_000_000_000 + t.tv_nsec as u64
}

/// The wall and monotonic clocks of a live session.
#[derive(Debug, Clone, Copy)]
pub struct SystemClock {
    start: Instant,
}

impl Default for SystemClock {
    fn default() -> Self {
        Self {
            start: Instant::now(),
        }
    }
}

impl Clock for SystemClock {
    fn monotonic_s(&mut self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }
    fn unix_s(&mut self) -> f64 {
        unix_now().as_secs_f64()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wall_clock_is_after_2020_and_the_monotonic_one_starts_at_zero() {
        // 2020-01-01T00:00:00Z.
        assert!(unix_now_s() > 1_577_836_800);
        let mut c = SystemClock::default();
        let (a, b) = (c.monotonic_s(), c.monotonic_s());
        assert!((0.0..1.0).contains(&a) && b >= a);
        assert!((c.unix_s() - unix_now().as_secs_f64()).abs() < 1.0);
    }

    /// `monotonic_ns` is the clock `Instant` reads: the interval of one `Instant` pair
    /// contains that of the `monotonic_ns` pair read inside it (to the nanosecond), and it
    /// never goes back.
    #[test]
    fn monotonic_ns_ticks_with_instant() {
        let outer = Instant::now();
        let a = monotonic_ns();
        std::thread::sleep(Duration::from_millis(2));
        let b = monotonic_ns();
        let outer_ns = outer.elapsed().as_nanos() as u64;
        assert!(b >= a + 2_000_000, "{a} -> {b}");
        assert!(b - a <= outer_ns, "{} ns inside {outer_ns} ns", b - a);
    }
}
