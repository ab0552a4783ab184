//! `[tracker]` with `kind = "natnet"`: the configuration keys of the NatNet client, written
//! once here beside the client they open (a live configuration and a scenario file alike).

use super::client::{NatNetConfig, NatNetTracker};
use super::protocol::{COMMAND_PORT, DATA_PORT};
use crate::record::Tap;
use serde::{Deserialize, Serialize};
use std::net::{Ipv4Addr, UdpSocket};
use std::time::Duration;

/// `[tracker]` with `kind = "natnet"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NatNetSection {
    /// Motive's address (its command socket).
    pub server: Ipv4Addr,
    /// The local interface (bind, multicast join).
    pub local_address: Ipv4Addr,
    /// Multicast group of the data stream; absent = unicast (Motive sends to `local_address`).
    #[serde(default)]
    pub multicast: Option<Ipv4Addr>,
    /// Motive's command port.
    #[serde(default = "default_command_port")]
    pub command_port: u16,
    /// The data port.
    #[serde(default = "default_data_port")]
    pub data_port: u16,
    /// The Motive project's frame rate (Hz; NatNet 2.7 does not carry it).
    #[serde(default = "default_rate")]
    pub frame_rate_hz: f64,
    /// How long to wait for a frame or a command answer (ms).
    #[serde(default = "default_timeout_ms")]
    pub timeout_ms: u64,
    /// [`NatNetConfig::poll_window`] in µs: how long before and after the frame due next the
    /// client polls instead of sleeping. Default 0: it never polls.
    #[serde(default)]
    pub poll_window_us: u64,
}

fn default_command_port() -> u16 {
    COMMAND_PORT
}
fn default_data_port() -> u16 {
    DATA_PORT
}
fn default_rate() -> f64 {
    100.0
}
/// Fifty frame periods at the lab's 100 fps.
fn default_timeout_ms() -> u64 {
    500
}

impl NatNetSection {
    /// The client's configuration: this section's addresses, ports, rate and time-out, the
    /// client's defaults for the rest.
    pub fn client_config(&self) -> NatNetConfig {
        NatNetConfig {
            server_address: self.server,
            command_port: self.command_port,
            data_port: self.data_port,
            local_address: self.local_address,
            multicast_group: self.multicast,
            timeout: Duration::from_millis(self.timeout_ms),
            frame_rate_hz: self.frame_rate_hz,
            poll_window: Duration::from_micros(self.poll_window_us),
            ..NatNetConfig::default()
        }
    }

    /// The tracker this section names (it connects at its first request); `tap` records
    /// what the wire delivers.
    pub fn open(&self, tap: Option<&Tap>) -> NatNetTracker {
        Self::tapped(NatNetTracker::new(self.client_config()), tap)
    }

    /// [`Self::open`] receiving on `data`, bound already to this section's `data_port`
    /// (a loopback wire's socket, bound before its emulator sends to it; see
    /// [`NatNetTracker::on_socket`]).
    pub fn open_on(&self, data: UdpSocket, tap: Option<&Tap>) -> NatNetTracker {
        Self::tapped(NatNetTracker::on_socket(self.client_config(), data), tap)
    }

    fn tapped(mut t: NatNetTracker, tap: Option<&Tap>) -> NatNetTracker {
        if let Some(tap) = tap {
            t.set_tap(tap.clone());
        }
        t
    }

    /// The keys no client can work with, by name (`tracker.<key>`), with why.
    pub fn invalid_key(&self) -> Option<(&'static str, String)> {
        if !navtwin_core::finite::is_positive(self.frame_rate_hz) {
            return Some(("tracker.frame_rate_hz", "must be > 0".into()));
        }
        if self.timeout_ms == 0 {
            return Some(("tracker.timeout_ms", "must be > 0".into()));
        }
        // Polling the whole period would take a core for good.
        if self.poll_window_us as f64 * 4e-6 * self.frame_rate_hz >= 1.0 {
            return Some((
                "tracker.poll_window_us",
                "must be below a quarter of the frame period".into(),
            ));
        }
        if let Some(g) = self.multicast.filter(|g| !g.is_multicast()) {
            return Some(("tracker.multicast", format!("{g} is not a multicast group")));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn section(poll_window_us: u64) -> NatNetSection {
        NatNetSection {
            server: Ipv4Addr::LOCALHOST,
            local_address: Ipv4Addr::LOCALHOST,
            multicast: None,
            command_port: COMMAND_PORT,
            data_port: DATA_PORT,
            frame_rate_hz: 100.0,
            timeout_ms: 500,
            poll_window_us,
        }
    }

    #[test]
    fn a_poll_window_of_a_quarter_period_or_more_is_refused() {
        // At 100 fps a period is 10 ms: the window (twice it polled a frame) stays below 2.5 ms.
        assert_eq!(section(0).invalid_key(), None);
        assert_eq!(section(2499).invalid_key(), None);
        assert_eq!(
            section(2500).invalid_key().map(|(k, _)| k),
            Some("tracker.poll_window_us")
        );
        assert_eq!(
            section(300).client_config().poll_window,
            Duration::from_micros(300)
        );
    }
}
