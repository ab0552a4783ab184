//! Helpers the live tests share.

use std::net::{Ipv4Addr, UdpSocket};

/// A UDP port on 127.0.0.1 that was free a moment ago (bound, then released).
pub fn free_udp_port() -> u16 {
    UdpSocket::bind((Ipv4Addr::LOCALHOST, 0))
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}
