//! When a datagram arrived at this host: the kernel's receive stamp (Linux's
//! `SO_TIMESTAMPNS`, socket(7)), read with the datagram from `recvmsg`'s control messages.
//! A latency that starts there includes the wait for the receiving thread to wake, which an
//! instant read after `recv` returns leaves out (docs/latency.md). Where the kernel gives no
//! stamp (another OS, a socket that refuses the option) datagrams come without one. Linux
//! switches the stamps on in a deferred work item when the first socket asks for them:
//! the datagrams read before it has run are stamped when read, not when they arrived.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, SystemTime};

/// One datagram read: its length, its source and, if the kernel stamped it, its arrival
/// (`CLOCK_REALTIME`, the clock of [`SystemTime`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Received {
    /// Bytes read into the buffer.
    pub n: usize,
    /// The sender.
    pub from: SocketAddr,
    /// When the datagram reached this host's socket.
    pub arrived: Option<SystemTime>,
}

/// Reads datagrams with their kernel receive stamps off one socket; keeps the control
/// message buffer, so a read allocates nothing.
#[derive(Debug)]
pub(crate) struct StampedReceiver {
    #[cfg(target_os = "linux")]
    control: Vec<u8>,
}

#[cfg(target_os = "linux")]
impl StampedReceiver {
    /// Asks the kernel to stamp every datagram `socket` receives.
    pub(crate) fn new(socket: &UdpSocket) -> io::Result<Self> {
        use nix::sys::socket::{setsockopt, sockopt::ReceiveTimestampns};
        setsockopt(socket, ReceiveTimestampns, &true)?;
        Ok(Self {
            control: nix::cmsg_space!(nix::sys::time::TimeSpec),
        })
    }

    /// Waits up to `timeout` for a datagram to be queued on `socket` and says whether one
    /// is, without reading it: `ppoll`, whose timeout is a high-resolution timer. (A read
    /// timeout, `SO_RCVTIMEO`, counts in the kernel's ticks and is rounded up to them: with
    /// this host's 250 Hz, to the next 4 ms, so it cannot end a sleep just before a frame.)
    /// `Interrupted` when a signal came first.
    pub(crate) fn wait_readable(&self, socket: &UdpSocket, timeout: Duration) -> io::Result<bool> {
        use nix::poll::{PollFd, PollFlags, ppoll};
        use std::os::fd::AsFd;
        let mut fds = [PollFd::new(socket.as_fd(), PollFlags::POLLIN)];
        let ready = ppoll(&mut fds, Some(timeout.into()), None)?;
        Ok(ready > 0)
    }

    /// The next datagram into `buf`: waiting (up to the socket's read timeout) when `wait`,
    /// else only what is queued already (`WouldBlock` when nothing is).
    pub(crate) fn recv_from(
        &mut self,
        socket: &UdpSocket,
        buf: &mut [u8],
        wait: bool,
    ) -> io::Result<Received> {
        use nix::sys::socket::{ControlMessageOwned, MsgFlags, SockaddrStorage};
        use std::os::fd::AsRawFd;
        let flags = if wait {
            MsgFlags::empty()
        } else {
            MsgFlags::MSG_DONTWAIT
        };
        let mut iov = [io::IoSliceMut::new(buf)];
        let msg = nix::sys::socket::recvmsg::<SockaddrStorage>(
            socket.as_raw_fd(),
            &mut iov,
            Some(&mut self.control),
            flags,
        )?;
        let from = msg.address.as_ref().and_then(|a| {
            a.as_sockaddr_in()
                .map(|v4| SocketAddr::from(std::net::SocketAddrV4::from(*v4)))
                .or_else(|| {
                    a.as_sockaddr_in6()
                        .map(|v6| SocketAddr::from(std::net::SocketAddrV6::from(*v6)))
                })
        });
        let Some(from) = from else {
            return Err(io::Error::new(
                io::ErrorKind::InvalidData,
                "a datagram from a source that is no IP address",
            ));
        };
        let arrived = msg.cmsgs().ok().and_then(|mut c| {
            c.find_map(|m| match m {
                ControlMessageOwned::ScmTimestampns(t) => {
                    let since_epoch = std::time::Duration::from(t);
                    SystemTime::UNIX_EPOCH.checked_add(since_epoch)
                }
                _ => None,
            })
        });
        Ok(Received {
            n: msg.bytes,
            from,
            arrived,
        })
    }
}

#[cfg(not(target_os = "linux"))]
impl StampedReceiver {
    /// No kernel stamps here: datagrams come without an arrival.
    pub(crate) fn new(_socket: &UdpSocket) -> io::Result<Self> {
        Ok(Self {})
    }

    /// Waits up to `timeout` (the socket's read timeout, in whatever steps the OS counts
    /// it) for a datagram to be queued on `socket` and says whether one is, without reading
    /// it. `Interrupted` when a signal came first.
    pub(crate) fn wait_readable(&self, socket: &UdpSocket, timeout: Duration) -> io::Result<bool> {
        socket.set_read_timeout(Some(timeout.max(Duration::from_micros(1))))?;
        // Any other error (a datagram longer than the byte peeked, on some systems) says
        // a datagram is there: the read that follows gets it, or the real error.
        match socket.peek_from(&mut [0u8; 1]) {
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                Ok(false)
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => Err(e),
            _ => Ok(true),
        }
    }

    /// The next datagram into `buf`: waiting (up to the socket's read timeout) when `wait`,
    /// else only what is queued already (`WouldBlock` when nothing is).
    pub(crate) fn recv_from(
        &mut self,
        socket: &UdpSocket,
        buf: &mut [u8],
        wait: bool,
    ) -> io::Result<Received> {
        socket.set_nonblocking(!wait)?;
        let got = socket.recv_from(buf);
        socket.set_nonblocking(false)?;
        let (n, from) = got?;
        Ok(Received {
            n,
            from,
            arrived: None,
        })
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn waiting_for_a_datagram_says_whether_one_came_and_reads_nothing() {
        use super::*;
        use std::time::Instant;
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut r = StampedReceiver::new(&rx).unwrap();
        // Nothing queued: it waits the whole timeout, then says no.
        let start = Instant::now();
        assert!(!r.wait_readable(&rx, Duration::from_millis(20)).unwrap());
        assert!(start.elapsed() >= Duration::from_millis(20));
        // A datagram queued: yes, and it is still there to be read.
        tx.send_to(b"frame", rx.local_addr().unwrap()).unwrap();
        assert!(r.wait_readable(&rx, Duration::from_secs(2)).unwrap());
        let mut buf = [0u8; 64];
        let got = r.recv_from(&rx, &mut buf, false).unwrap();
        assert_eq!(&buf[..got.n], b"frame");
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_datagram_comes_with_its_source_and_an_arrival_between_send_and_read() {
        use super::*;
        use std::time::Duration;
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        rx.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        let mut r = StampedReceiver::new(&rx).unwrap();
        let mut buf = [0u8; 64];
        // Nothing queued: a read that must not wait says so.
        let e = r.recv_from(&rx, &mut buf, false).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::WouldBlock);
        // The kernel switches its receive stamps on in a deferred work item when a socket
        // first asks for them; until that has run, a datagram is stamped when it is read.
        std::thread::sleep(Duration::from_millis(200));
        let before = SystemTime::now();
        tx.send_to(b"frame", rx.local_addr().unwrap()).unwrap();
        std::thread::sleep(Duration::from_millis(50));
        let reading = SystemTime::now();
        let got = r.recv_from(&rx, &mut buf, true).unwrap();
        assert_eq!(&buf[..got.n], b"frame");
        assert_eq!(got.from, tx.local_addr().unwrap());
        let arrived = got.arrived.expect("Linux stamps every datagram");
        // It arrived after the send and before the read began, 50 ms later: the stamp is the
        // kernel's delivery (on a loaded machine a few ms after the send), not the read.
        assert!(before <= arrived && arrived <= reading);
    }
}
