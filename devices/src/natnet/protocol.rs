//! What NatNet 2.7 fixes before any packet: Motive's command and data ports, its default
//! multicast group, and the protocol's [`Version`] (which of them the codec decodes is the
//! codec's: `Version::check_supported`).

use serde::{Deserialize, Serialize};
use std::net::Ipv4Addr;

/// Motive's command port (ping, model definitions, commands).
pub const COMMAND_PORT: u16 = 1510;
/// Motive's data port (frames).
pub const DATA_PORT: u16 = 1511;
/// Motive's default multicast group.
pub const MULTICAST_GROUP: Ipv4Addr = Ipv4Addr::new(239, 255, 42, 99);

/// A NatNet version, major.minor.build.revision.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Version(pub [u8; 4]);

impl Version {
    /// NatNet 2.7.0.0, what Motive 1.7 speaks.
    pub const V2_7: Version = Version([2, 7, 0, 0]);
    /// The oldest frame layout this codec decodes.
    pub const OLDEST_SUPPORTED: Version = Version([2, 0, 0, 0]);

    /// True when this version is `major.minor` or newer.
    pub fn at_least(self, major: u8, minor: u8) -> bool {
        (self.0[0], self.0[1]) >= (major, minor)
    }
}

impl std::fmt::Display for Version {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [a, b, c, d] = self.0;
        write!(f, "{a}.{b}.{c}.{d}")
    }
}
