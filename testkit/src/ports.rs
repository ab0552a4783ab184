//! Race-free loopback ports for tests: a socket bound on 127.0.0.1 port 0 and handed over
//! bound. Code under test that can take a socket takes this one (the NatNet client's
//! data socket: `NatNetTracker::on_socket`; an emulator's listener); a peer is given
//! its `local_addr()`, which stays this socket's for as long as it lives. A port read
//! from a socket that is then dropped can be taken by another process before the code
//! under test binds it: [`released_udp_port`] and [`released_tcp_port`] are that, kept
//! for the one case without a socket to hand over (a configuration file or another
//! process that binds the port itself), named for what they are.

use std::io;
use std::net::{Ipv4Addr, TcpListener, UdpSocket};

/// A UDP socket bound on 127.0.0.1, on a port the system picked.
pub fn udp_socket() -> io::Result<UdpSocket> {
    UdpSocket::bind((Ipv4Addr::LOCALHOST, 0))
}

/// A TCP listener on 127.0.0.1, on a port the system picked.
pub fn tcp_listener() -> io::Result<TcpListener> {
    TcpListener::bind((Ipv4Addr::LOCALHOST, 0))
}

/// The port `socket` is bound to.
pub fn port_of(socket: &UdpSocket) -> io::Result<u16> {
    Ok(socket.local_addr()?.port())
}

/// A UDP port on 127.0.0.1 that was free a moment ago: bound, read and released, so
/// another process may take it before the code it is given to binds it. Only for a port
/// that must be written into a configuration or another process's arguments (a NatNet
/// data port a session binds from its `[tracker]` section); where the code takes a
/// socket, hand it [`udp_socket`]'s.
pub fn released_udp_port() -> io::Result<u16> {
    port_of(&udp_socket()?)
}

/// [`released_udp_port`] for TCP: a port for a configuration that a server binds itself.
pub fn released_tcp_port() -> io::Result<u16> {
    Ok(tcp_listener()?.local_addr()?.port())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sockets_are_bound_on_loopback_to_a_port_of_their_own() -> io::Result<()> {
        let (a, b) = (udp_socket()?, udp_socket()?);
        assert!(a.local_addr()?.ip().is_loopback());
        assert_ne!(port_of(&a)?, 0);
        assert_ne!(port_of(&a)?, port_of(&b)?);
        // The port stays taken while the socket lives.
        assert!(UdpSocket::bind((Ipv4Addr::LOCALHOST, port_of(&a)?)).is_err());
        let l = tcp_listener()?;
        assert!(TcpListener::bind(l.local_addr()?).is_err());
        Ok(())
    }
}
