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
}
