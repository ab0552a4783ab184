//! A KukaVarProxy client: one TCP connection, sequential message ids, a reply timeout, and
//! reconnection with exponential backoff.
//!
//! Reads are idempotent and are retried once on a fresh connection after a transport
//! failure. Writes are never resent by the client: once a write request has left, a lost
//! reply is reported as [`KvpError::Indeterminate`] and the caller decides (see
//! `KukaRobot`, which checks the controller's state before resending a motion).

use super::codec::{self, CodecError, Reply, Request, RequestKind};
use super::values::{KrlValue, ValueError};
use crate::record::{Channel, Tap};
use navtwin_core::DeviceError;
use serde::{Deserialize, Serialize};
use std::io::{ErrorKind, Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::time::{Duration, Instant};
use thiserror::Error;

/// What went wrong talking to the proxy.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum KvpError {
    /// The proxy could not be reached (nothing was sent).
    #[error("cannot connect to {addr}: {reason}")]
    Connect {
        /// `host:port`.
        addr: String,
        /// The last connection error.
        reason: String,
        /// Its kind (a refused connection, a timeout, no address…).
        kind: ErrorKind,
    },
    /// A write left but no valid reply came back: it may or may not have been applied.
    #[error("write of {name} may or may not have been applied: {reason}")]
    Indeterminate {
        /// The variable written.
        name: String,
        /// Why the reply is missing.
        reason: String,
    },
    /// No reply within the reply timeout (reads only; writes report `Indeterminate`).
    #[error("no reply to {name} within {timeout_ms} ms")]
    Timeout {
        /// The variable read.
        name: String,
        /// The timeout.
        timeout_ms: u64,
    },
    /// The link failed (reads only; writes report `Indeterminate`).
    #[error("link lost while reading {name}: {reason}")]
    Link {
        /// The variable read.
        name: String,
        /// The I/O error.
        reason: String,
    },
    /// The controller refused: unknown variable, read-only variable, bad value, or a motion
    /// the controller will not make. A failed read carries an empty value.
    #[error("controller refused {name}")]
    Refused {
        /// The variable.
        name: String,
    },
    /// The proxy sent bytes that are not a valid reply to the request.
    #[error("protocol: {0}")]
    Protocol(String),
    /// A request that cannot be encoded (name or value too long).
    #[error(transparent)]
    Codec(#[from] CodecError),
    /// A value that is not the KRL type expected.
    #[error("variable {name}: {error}")]
    Value {
        /// The variable.
        name: String,
        /// The parse or format error.
        error: ValueError,
    },
}

impl From<KvpError> for DeviceError {
    fn from(e: KvpError) -> Self {
        let text = e.to_string();
        match e {
            KvpError::Connect { kind, .. } => DeviceError::disconnected(text).with_io_kind(kind),
            KvpError::Link { .. } | KvpError::Indeterminate { .. } => {
                DeviceError::disconnected(text)
            }
            KvpError::Timeout { .. } => DeviceError::timeout(text),
            KvpError::Refused { .. } => DeviceError::refused(text),
            KvpError::Protocol(_) | KvpError::Codec(_) | KvpError::Value { .. } => {
                DeviceError::protocol(text)
            }
        }
    }
}

/// Where the proxy is and how patiently to talk to it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct ClientConfig {
    /// Controller host name or address.
    pub host: String,
    /// Proxy port (KukaVarProxy listens on 7000).
    pub port: u16,
    /// Time allowed for one TCP connect (ms).
    pub connect_timeout_ms: u64,
    /// Time allowed for a complete reply (ms).
    pub reply_timeout_ms: u64,
    /// Connection attempts per request before giving up (at least 1).
    pub connect_attempts: u32,
    /// Pause after the first failed attempt (ms); doubled after each further failure.
    pub backoff_initial_ms: u64,
    /// Longest pause between attempts (ms).
    pub backoff_max_ms: u64,
}

impl Default for ClientConfig {
    fn default() -> Self {
        Self {
            host: "127.0.0.1".into(),
            port: 7000,
            connect_timeout_ms: 1000,
            reply_timeout_ms: 1000,
            connect_attempts: 4,
            backoff_initial_ms: 50,
            backoff_max_ms: 1000,
        }
    }
}

/// A failed exchange, and whether the request may have reached the proxy.
struct ExchangeError {
    sent: bool,
    timeout: bool,
    reason: String,
}

/// A KukaVarProxy client over one TCP connection, (re)connected on demand.
pub struct KukaVarProxyClient {
    config: ClientConfig,
    stream: Option<TcpStream>,
    next_id: u16,
    rx: Vec<u8>,
    tap: Option<Tap>,
    connects: u64,
}

impl KukaVarProxyClient {
    /// A client for this proxy; it connects at the first request (or [`Self::connect`]).
    pub fn new(config: ClientConfig) -> Self {
        Self {
            config,
            stream: None,
            next_id: 1,
            rx: Vec::new(),
            tap: None,
            connects: 0,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &ClientConfig {
        &self.config
    }

    /// Whether a connection is open (it may still turn out dead at the next request).
    pub fn is_connected(&self) -> bool {
        self.stream.is_some()
    }

    /// How many connections have been established so far (1 + reconnections).
    pub fn connection_count(&self) -> u64 {
        self.connects
    }

    /// Installs a receive tap: it gets every complete reply frame exactly as received
    /// (valid or not), as [`Channel::KukaVarProxy`], before it is decoded.
    pub fn set_reply_tap(&mut self, tap: Tap) {
        self.tap = Some(tap);
    }

    /// Closes the connection; the next request reconnects.
    pub fn disconnect(&mut self) {
        self.stream = None;
        self.rx.clear();
    }

    /// Connects unless connected, trying `connect_attempts` times with exponential backoff.
    pub fn connect(&mut self) -> Result<(), KvpError> {
        if self.stream.is_some() {
            return Ok(());
        }
        let addr = format!("{}:{}", self.config.host, self.config.port);
        let timeout = Duration::from_millis(self.config.connect_timeout_ms.max(1));
        let mut pause = Duration::from_millis(self.config.backoff_initial_ms);
        let max_pause = Duration::from_millis(self.config.backoff_max_ms);
        let attempts = self.config.connect_attempts.max(1);
        let mut last = std::io::Error::new(ErrorKind::AddrNotAvailable, "no address");
        for attempt in 0..attempts {
            if attempt > 0 {
                std::thread::sleep(pause);
                pause = (pause * 2).min(max_pause);
            }
            match Self::open(&addr, timeout) {
                Ok(stream) => {
                    self.stream = Some(stream);
                    self.rx.clear();
                    self.connects += 1;
                    return Ok(());
                }
                Err(e) => last = e,
            }
        }
        Err(KvpError::Connect {
            addr,
            reason: last.to_string(),
            kind: last.kind(),
        })
    }

    /// A connection to the first of `addr`'s addresses that answers; the last address's
    /// error if none does.
    fn open(addr: &str, timeout: Duration) -> std::io::Result<TcpStream> {
        let mut last = std::io::Error::new(ErrorKind::AddrNotAvailable, "no address");
        for a in addr.to_socket_addrs()? {
            match TcpStream::connect_timeout(&a, timeout) {
                Ok(s) => {
                    s.set_nodelay(true)?;
                    return Ok(s);
                }
                Err(e) => last = e,
            }
        }
        Err(last)
    }

    /// Reads a variable's value text; an unknown variable is [`KvpError::Refused`].
    pub fn read(&mut self, name: &str) -> Result<String, KvpError> {
        let mut retried = false;
        loop {
            match self.exchange(name, RequestKind::Read) {
                Ok(reply) if reply.ok && !reply.value.is_empty() => return Ok(reply.value),
                Ok(_) => {
                    return Err(KvpError::Refused {
                        name: name.to_string(),
                    });
                }
                Err(Ok(e)) => return Err(e),
                Err(Err(e)) if e.sent && !retried => retried = true,
                Err(Err(e)) if e.timeout => {
                    return Err(KvpError::Timeout {
                        name: name.to_string(),
                        timeout_ms: self.config.reply_timeout_ms,
                    });
                }
                Err(Err(e)) => {
                    return Err(KvpError::Link {
                        name: name.to_string(),
                        reason: e.reason,
                    });
                }
            }
        }
    }

    /// Writes a value text; returns the value the proxy echoes. Never resent (see module doc).
    pub fn write(&mut self, name: &str, value: &str) -> Result<String, KvpError> {
        match self.exchange(name, RequestKind::Write(value.to_string())) {
            Ok(reply) if reply.ok => Ok(reply.value),
            Ok(_) => Err(KvpError::Refused {
                name: name.to_string(),
            }),
            Err(Ok(e)) => Err(e),
            Err(Err(e)) if e.sent => Err(KvpError::Indeterminate {
                name: name.to_string(),
                reason: e.reason,
            }),
            Err(Err(e)) => Err(KvpError::Link {
                name: name.to_string(),
                reason: e.reason,
            }),
        }
    }

    /// [`Self::write`] whose reply is not handed to the reply tap (a heartbeat: nothing a
    /// replay reads).
    pub fn write_untapped(&mut self, name: &str, value: &str) -> Result<String, KvpError> {
        let tap = self.tap.take();
        let result = self.write(name, value);
        self.tap = tap;
        result
    }

    /// Reads and parses a typed value.
    pub fn read_value<T: KrlValue>(&mut self, name: &str) -> Result<T, KvpError> {
        let text = self.read(name)?;
        T::parse_krl(&text).map_err(|error| KvpError::Value {
            name: name.to_string(),
            error,
        })
    }

    /// Formats and writes a typed value.
    pub fn write_value<T: KrlValue>(&mut self, name: &str, value: &T) -> Result<(), KvpError> {
        let text = value.to_krl().map_err(|error| KvpError::Value {
            name: name.to_string(),
            error,
        })?;
        self.write(name, &text).map(|_| ())
    }

    /// Sends one request and waits for its reply. The outer error is final (connect failure,
    /// encoding, protocol); the inner one is a transport failure that says whether it was sent.
    fn exchange(
        &mut self,
        name: &str,
        kind: RequestKind,
    ) -> Result<Reply, Result<KvpError, ExchangeError>> {
        let id = self.next_id;
        let bytes = codec::encode_request(&Request {
            id,
            name: name.to_string(),
            kind,
        })
        .map_err(|e| Ok(e.into()))?;
        self.connect().map_err(Ok)?;
        self.next_id = self.next_id.wrapping_add(1).max(1);
        let result = self.send_and_receive(&bytes, id);
        if result.is_err() {
            self.disconnect();
        }
        result
    }

    fn send_and_receive(
        &mut self,
        bytes: &[u8],
        id: u16,
    ) -> Result<Reply, Result<KvpError, ExchangeError>> {
        let timeout = Duration::from_millis(self.config.reply_timeout_ms.max(1));
        let transport = |sent: bool, e: std::io::Error| {
            Err(ExchangeError {
                sent,
                timeout: matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut),
                reason: e.to_string(),
            })
        };
        let Some(stream) = self.stream.as_mut() else {
            return Err(Err(ExchangeError {
                sent: false,
                timeout: false,
                reason: "not connected".into(),
            }));
        };
        if let Err(e) = stream
            .set_write_timeout(Some(timeout))
            .and_then(|_| stream.write_all(bytes))
        {
            return Err(transport(true, e));
        }
        let deadline = Instant::now() + timeout;
        let mut chunk = [0u8; 1024];
        loop {
            if let Some((reply_id, frame, len)) = codec::split_frame(&self.rx) {
                if let Some(tap) = &self.tap {
                    tap(Channel::KukaVarProxy, Instant::now(), frame);
                }
                let reply = codec::decode_reply(frame).map_err(|e| Ok(e.into()))?;
                self.rx.drain(..len);
                if reply_id != id {
                    return Err(Ok(KvpError::Protocol(format!(
                        "reply id {reply_id} to request id {id}"
                    ))));
                }
                return Ok(reply);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(transport(true, ErrorKind::TimedOut.into()));
            }
            match stream
                .set_read_timeout(Some(left))
                .and_then(|_| stream.read(&mut chunk))
            {
                Ok(0) => {
                    return Err(transport(
                        true,
                        std::io::Error::new(ErrorKind::UnexpectedEof, "proxy closed the link"),
                    ));
                }
                Ok(n) => self.rx.extend_from_slice(&chunk[..n]),
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(transport(true, e)),
            }
        }
    }
}
