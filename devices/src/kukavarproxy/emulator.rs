//! A KukaVarProxy emulator: serves the proxy protocol for any [`Robot`], with the system
//! variables `$POS_ACT`, `$AXIS_ACT`, `$OV_PRO` and the motion-program variables of
//! [`KrcVariables`], so that clients written for the lab (py-openshowvar, our client) drive a
//! simulated robot unchanged.
//!
//! Threads: one accepts connections, one per connection serves requests, one polls the
//! robot's `state()` every `poll_interval_ms` (this is what advances a robot whose time
//! follows the wall clock, and what returns `COM_ACTION` to 0 when a motion ends). All
//! share the robot behind one mutex, so requests are served one at a time, as by the proxy.
//!
//! The heartbeat rule of the motion program (docs/kukavarproxy.md): once a client has
//! written the heartbeat variable, a motion runs only while that value keeps changing. When
//! it has not changed for `heartbeat_timeout_ms` (200 ms), the poller stops the robot and
//! clears `COM_ACTION` (the commanding process died or hangs), and a trigger is refused
//! until it changes again. A client that never writes it (a py-openshowvar script) is not
//! watched.

use super::codec::{self, MODE_READ, MODE_WRITE, Reply, RequestKind};
use super::robot::{ACTION_LIN_E6POS, ACTION_PTP_E6AXIS, ACTION_PTP_E6POS, KrcVariables};
use super::values::{E6Axis, E6Pos, KrlValue};
use navtwin_core::{Joints, MotionCommand, Robot, RobotState};
use serde::{Deserialize, Serialize};
use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How often blocked threads look at the stop flag.
const STOP_CHECK: Duration = Duration::from_millis(20);

/// Computes KUKA Status bits 0 and 1 (which need the kinematics) from the axis angles.
pub type StatusFn = Box<dyn Fn(&Joints) -> u8 + Send>;

/// Where the emulator listens and how it behaves.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct EmulatorConfig {
    /// Address to bind (loopback by default).
    pub bind: String,
    /// Port (KukaVarProxy's is 7000; 0 picks a free one).
    pub port: u16,
    /// The motion-program variable names.
    pub variables: KrcVariables,
    /// Robot polling period (ms).
    pub poll_interval_ms: u64,
    /// Connections served at once; further ones are closed at once (the proxy allows 10).
    pub max_clients: usize,
    /// A connection idle this long is closed (ms; the proxy uses 30 s).
    pub idle_timeout_ms: u64,
    /// A motion stops when the heartbeat variable has not changed for this long (ms; 0:
    /// not watched). Watched from the first write of the heartbeat on.
    pub heartbeat_timeout_ms: u64,
}

/// Default of [`EmulatorConfig::heartbeat_timeout_ms`], as the KRL sketch's `HB_TIMEOUT_MS`.
pub const DEFAULT_HEARTBEAT_TIMEOUT_MS: u64 = 200;

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            bind: "127.0.0.1".into(),
            port: 7000,
            variables: KrcVariables::default(),
            poll_interval_ms: 10,
            max_clients: 10,
            idle_timeout_ms: 30_000,
            heartbeat_timeout_ms: DEFAULT_HEARTBEAT_TIMEOUT_MS,
        }
    }
}

/// The emulated controller: the robot and the program's variables.
struct Controller {
    robot: Box<dyn Robot + Send>,
    vars: KrcVariables,
    status_fn: Option<StatusFn>,
    last: Option<RobotState>,
    com_e6pos: E6Pos,
    com_e6axis: E6Axis,
    com_action: i32,
    ov_pro: i32,
    /// The heartbeat's value and when it last changed (`None`: never written, not watched).
    heartbeat: (i32, Option<Instant>),
    /// The heartbeat limit (`None`: not watched).
    heartbeat_timeout: Option<Duration>,
    /// Motions the heartbeat rule stopped.
    heartbeat_stops: u64,
}

fn is(name: &str, var: &str) -> bool {
    name.eq_ignore_ascii_case(var)
}

/// KUKA Turn bits: bit i is set when axis A(i+1) is negative.
fn turn_bits(joints: &Joints) -> u8 {
    joints
        .iter()
        .enumerate()
        .filter(|(_, a)| **a < 0.0)
        .fold(0, |t, (i, _)| t | (1 << i))
}

impl Controller {
    /// True when the heartbeat is watched and has not changed for its timeout.
    fn heartbeat_lost(&self) -> Option<Duration> {
        let (Some(limit), (_, Some(changed))) = (self.heartbeat_timeout, self.heartbeat) else {
            return None;
        };
        let silent = changed.elapsed();
        (silent > limit).then_some(silent)
    }

    /// Polls the robot; a finished motion clears `COM_ACTION`, and a motion whose heartbeat
    /// stopped is stopped.
    fn refresh(&mut self) -> Option<RobotState> {
        if self.com_action != 0
            && let Some(silent) = self.heartbeat_lost()
        {
            let stopped = self.robot.stop();
            self.com_action = 0;
            self.heartbeat_stops += 1;
            tracing::warn!(
                silent_ms = silent.as_millis(),
                ?stopped,
                "KukaVarProxy emulator: heartbeat lost, motion stopped"
            );
        }
        if let Ok(s) = self.robot.state() {
            if !s.moving {
                self.com_action = 0;
            }
            self.last = Some(s);
        }
        self.last
    }

    fn pos_act(&mut self) -> Option<E6Pos> {
        let s = self.refresh()?;
        let bit2 = u8::from(s.joints[4] <= 0.0) << 2;
        let bits01 = self.status_fn.as_ref().map_or(0, |f| f(&s.joints) & 0b11);
        Some(E6Pos {
            pose: s.r_t_f.to_kuka(),
            s: Some(bits01 | bit2),
            t: Some(turn_bits(&s.joints)),
            e: [0.0; 6],
        })
    }

    /// The value of a variable, `None` if it is unknown or cannot be read.
    fn read(&mut self, name: &str) -> Option<String> {
        let v = &self.vars;
        if is(name, "PING") {
            Some("PONG".into())
        } else if is(name, &v.pos_act) {
            self.pos_act()?.to_krl().ok()
        } else if is(name, &v.axis_act) {
            let s = self.refresh()?;
            E6Axis::from_joints(&s.joints).ok()?.to_krl().ok()
        } else if is(name, &v.ov_pro) {
            Some(self.ov_pro.to_string())
        } else if is(name, &v.com_e6pos) {
            self.com_e6pos.to_krl().ok()
        } else if is(name, &v.com_e6axis) {
            self.com_e6axis.to_krl().ok()
        } else if is(name, &v.com_action) {
            self.refresh();
            Some(self.com_action.to_string())
        } else if is(name, &v.com_stop) {
            Some("FALSE".into())
        } else if is(name, &v.heartbeat) {
            Some(self.heartbeat.0.to_string())
        } else {
            None
        }
    }

    /// Applies a write; false if refused (unknown or read-only variable, bad value, a
    /// motion the robot refuses, or a trigger while a motion runs).
    fn write(&mut self, name: &str, value: &str) -> bool {
        let v = &self.vars;
        if is(name, &v.ov_pro) {
            match i32::parse_krl(value) {
                Ok(p) if (0..=100).contains(&p) => self.ov_pro = p,
                _ => return false,
            }
        } else if is(name, &v.com_e6pos) {
            match E6Pos::parse_krl(value) {
                Ok(p) => self.com_e6pos = p,
                Err(_) => return false,
            }
        } else if is(name, &v.com_e6axis) {
            match E6Axis::parse_krl(value) {
                Ok(a) => self.com_e6axis = a,
                Err(_) => return false,
            }
        } else if is(name, &v.heartbeat) {
            match i32::parse_krl(value) {
                Ok(b) if self.heartbeat.1.is_none() || b != self.heartbeat.0 => {
                    self.heartbeat = (b, Some(Instant::now()));
                }
                Ok(_) => {}
                Err(_) => return false,
            }
        } else if is(name, &v.com_action) {
            return i32::parse_krl(value).is_ok_and(|a| self.trigger(a));
        } else if is(name, &v.com_stop) {
            match bool::parse_krl(value) {
                Ok(true) => {
                    let stopped = self.robot.stop().is_ok();
                    self.com_action = 0;
                    return stopped;
                }
                Ok(false) => {}
                Err(_) => return false,
            }
        } else {
            return false;
        }
        true
    }

    /// Starts the motion `COM_ACTION = action` asks for.
    fn trigger(&mut self, action: i32) -> bool {
        if action == 0 {
            self.com_action = 0;
            return true;
        }
        self.refresh();
        if self.com_action != 0 || self.heartbeat_lost().is_some() {
            return false;
        }
        let cmd = match action {
            ACTION_PTP_E6AXIS => MotionCommand::PtpJoints(self.com_e6axis.joints()),
            ACTION_PTP_E6POS | ACTION_LIN_E6POS => match self.com_e6pos.to_target() {
                Ok(t) if action == ACTION_LIN_E6POS => MotionCommand::Lin(t),
                Ok(t) => MotionCommand::Ptp(t),
                Err(_) => return false,
            },
            _ => return false,
        };
        if self.robot.command(&cmd).is_err() {
            return false;
        }
        self.com_action = action;
        true
    }

    /// The reply to one request frame.
    fn answer(&mut self, id: u16, frame: &[u8]) -> Reply {
        let failed = |mode: u8, value: String| Reply {
            id,
            mode,
            value,
            ok: false,
        };
        match codec::decode_request(frame) {
            Ok(req) => match req.kind {
                RequestKind::Read => match self.read(&req.name) {
                    Some(value) => Reply {
                        id,
                        mode: MODE_READ,
                        value,
                        ok: true,
                    },
                    None => failed(MODE_READ, String::new()),
                },
                RequestKind::Write(value) => {
                    let ok = self.write(&req.name, &value);
                    Reply {
                        id,
                        mode: MODE_WRITE,
                        value,
                        ok,
                    }
                }
            },
            Err(_) => failed(frame.get(4).copied().unwrap_or(MODE_READ), String::new()),
        }
    }
}

struct Shared {
    controller: Mutex<Controller>,
    stop: AtomicBool,
    clients: AtomicUsize,
    config: EmulatorConfig,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Controller> {
        // A robot that panicked leaves its last state; keep serving it rather than panic too.
        self.controller
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    fn stopping(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}

/// A KukaVarProxy emulator bound to its port, not yet serving.
pub struct KukaVarProxyEmulator {
    listener: TcpListener,
    shared: Arc<Shared>,
}

impl KukaVarProxyEmulator {
    /// Binds `config.bind:config.port` and wraps the robot. The targets `COM_E6POS` and
    /// `COM_E6AXIS` start at the robot's current pose, as a program's data list would.
    pub fn bind(config: EmulatorConfig, robot: Box<dyn Robot + Send>) -> std::io::Result<Self> {
        let listener = TcpListener::bind((config.bind.as_str(), config.port))?;
        listener.set_nonblocking(true)?;
        let mut controller = Controller {
            robot,
            vars: config.variables.clone(),
            status_fn: None,
            last: None,
            com_e6pos: E6Pos::default(),
            com_e6axis: E6Axis::default(),
            com_action: 0,
            ov_pro: 100,
            heartbeat: (0, None),
            heartbeat_timeout: (config.heartbeat_timeout_ms > 0)
                .then(|| Duration::from_millis(config.heartbeat_timeout_ms)),
            heartbeat_stops: 0,
        };
        if let Some(s) = controller.refresh() {
            controller.com_e6axis = E6Axis::from_joints(&s.joints).unwrap_or_default();
            controller.com_e6pos = controller.pos_act().unwrap_or_default();
        }
        Ok(Self {
            listener,
            shared: Arc::new(Shared {
                controller: Mutex::new(controller),
                stop: AtomicBool::new(false),
                clients: AtomicUsize::new(0),
                config,
            }),
        })
    }

    /// Uses the robot's kinematics for Status bits 0 and 1 of `$POS_ACT`; without it they
    /// read 0 (bit 2, A5 ≤ 0, and the Turn bits come from the axis angles).
    pub fn with_status_bits(self, status: StatusFn) -> Self {
        self.shared.lock().status_fn = Some(status);
        self
    }

    /// The bound address (useful with port 0).
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.listener.local_addr()
    }

    /// Starts serving in background threads.
    pub fn spawn(self) -> std::io::Result<EmulatorHandle> {
        let addr = self.listener.local_addr()?;
        let poller = {
            let shared = Arc::clone(&self.shared);
            std::thread::Builder::new()
                .name("kvp-emulator-poll".into())
                .spawn(move || poll_robot(&shared))?
        };
        let acceptor = {
            let shared = Arc::clone(&self.shared);
            let listener = self.listener;
            std::thread::Builder::new()
                .name("kvp-emulator-accept".into())
                .spawn(move || accept(&listener, &shared))?
        };
        Ok(EmulatorHandle {
            addr,
            shared: self.shared,
            threads: vec![poller, acceptor],
        })
    }
}

/// A running emulator; dropping it stops it.
pub struct EmulatorHandle {
    addr: SocketAddr,
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
}

impl EmulatorHandle {
    /// The address it serves.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Connections currently open.
    pub fn client_count(&self) -> usize {
        self.shared.clients.load(Ordering::Relaxed)
    }

    /// Motions stopped because the heartbeat stopped changing.
    pub fn heartbeat_stops(&self) -> u64 {
        self.shared.lock().heartbeat_stops
    }

    /// Blocks until the emulator stops (for a command-line `emulate` that runs until killed).
    pub fn wait(mut self) {
        self.join();
    }

    /// Stops serving, closes every connection and joins the threads.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        self.join();
    }

    fn join(&mut self) {
        for t in self.threads.drain(..) {
            // A thread that panicked has nothing left to clean up.
            let _ = t.join();
        }
    }
}

impl Drop for EmulatorHandle {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn poll_robot(shared: &Shared) {
    let period = Duration::from_millis(shared.config.poll_interval_ms.max(1));
    while !shared.stopping() {
        shared.lock().refresh();
        std::thread::sleep(period);
    }
}

fn accept(listener: &TcpListener, shared: &Arc<Shared>) {
    let mut connections: Vec<JoinHandle<()>> = Vec::new();
    while !shared.stopping() {
        match listener.accept() {
            Ok((stream, _)) => {
                connections.retain(|c| !c.is_finished());
                if shared.clients.load(Ordering::Relaxed) >= shared.config.max_clients {
                    continue; // dropped: the proxy disconnects clients beyond its maximum
                }
                shared.clients.fetch_add(1, Ordering::Relaxed);
                let s = Arc::clone(shared);
                let spawned = std::thread::Builder::new()
                    .name("kvp-emulator-conn".into())
                    .spawn(move || {
                        serve(stream, &s);
                        s.clients.fetch_sub(1, Ordering::Relaxed);
                    });
                match spawned {
                    Ok(handle) => connections.push(handle),
                    Err(_) => {
                        shared.clients.fetch_sub(1, Ordering::Relaxed);
                    }
                }
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => std::thread::sleep(STOP_CHECK),
            Err(_) => std::thread::sleep(STOP_CHECK),
        }
    }
    for c in connections {
        let _ = c.join();
    }
}

/// Serves one connection until the peer closes it, it idles out, or the emulator stops.
fn serve(mut stream: TcpStream, shared: &Shared) {
    if stream.set_nonblocking(false).is_err()
        || stream.set_read_timeout(Some(STOP_CHECK)).is_err()
        || stream.set_nodelay(true).is_err()
    {
        return;
    }
    let idle = Duration::from_millis(shared.config.idle_timeout_ms);
    let mut last_request = Instant::now();
    let mut buf: Vec<u8> = Vec::new();
    let mut chunk = [0u8; 4096];
    while !shared.stopping() && last_request.elapsed() < idle {
        match stream.read(&mut chunk) {
            Ok(0) => return,
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => continue,
            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
            Err(_) => return,
        }
        last_request = Instant::now();
        while let Some((id, frame, len)) = codec::split_frame(&buf) {
            let reply = shared.lock().answer(id, frame);
            buf.drain(..len);
            // An echo too long for the reply's u16 content length is refused without it.
            let bytes = codec::encode_reply(&reply).or_else(|_| {
                codec::encode_reply(&Reply {
                    value: String::new(),
                    ok: false,
                    ..reply
                })
            });
            // One write per reply: py-openshowvar takes a reply from a single recv(256).
            match bytes {
                Ok(bytes) if stream.write_all(&bytes).is_ok() => {}
                _ => return,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kukavarproxy::client::{ClientConfig, KukaVarProxyClient};
    use navtwin_core::{DeviceError, Pose};

    /// Moves from a command until stopped; counts the stops.
    #[derive(Clone, Default)]
    struct Mover(Arc<Mutex<(bool, usize)>>);

    impl Robot for Mover {
        fn command(&mut self, _: &MotionCommand) -> Result<(), DeviceError> {
            self.0.lock().unwrap().0 = true;
            Ok(())
        }
        fn state(&mut self) -> Result<RobotState, DeviceError> {
            Ok(RobotState {
                joints: [0.0, -1.5, 1.5, 0.0, 1.0, 0.0],
                r_t_f: Pose::identity(),
                moving: self.0.lock().unwrap().0,
                time_s: 0.0,
            })
        }
        fn wait_idle(&mut self, _: f64) -> Result<RobotState, DeviceError> {
            self.state()
        }
        fn stop(&mut self) -> Result<(), DeviceError> {
            let mut g = self.0.lock().unwrap();
            g.0 = false;
            g.1 += 1;
            Ok(())
        }
    }

    fn start(robot: &Mover) -> (EmulatorHandle, KukaVarProxyClient) {
        let emu = KukaVarProxyEmulator::bind(
            EmulatorConfig {
                port: 0,
                ..EmulatorConfig::default()
            },
            Box::new(robot.clone()),
        )
        .and_then(KukaVarProxyEmulator::spawn)
        .unwrap();
        let client = KukaVarProxyClient::new(ClientConfig {
            port: emu.local_addr().port(),
            ..ClientConfig::default()
        });
        (emu, client)
    }

    /// Beats once, then every 20 ms for `d`.
    fn beat_for(c: &mut KukaVarProxyClient, n: &mut i32, d: Duration) {
        let end = Instant::now() + d;
        loop {
            *n += 1;
            c.write("COM_HEARTBEAT", &n.to_string()).unwrap();
            if Instant::now() >= end {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    #[test]
    fn a_motion_stops_when_its_heartbeat_stops_and_waits_for_it_to_start() {
        let robot = Mover::default();
        let (emu, mut c) = start(&robot);
        let mut n = 0;
        beat_for(&mut c, &mut n, Duration::ZERO);
        c.write("COM_ACTION", "2").unwrap();
        // Beating: the motion goes on well past the timeout.
        beat_for(&mut c, &mut n, Duration::from_millis(400));
        assert_eq!(c.read("COM_ACTION").unwrap(), "2");
        assert_eq!(*robot.0.lock().unwrap(), (true, 0));
        // Silent from the last beat on: stopped after the timeout, within a few polls.
        beat_for(&mut c, &mut n, Duration::ZERO);
        let silent = Instant::now();
        while c.read("COM_ACTION").unwrap() != "0" {
            assert!(silent.elapsed() < Duration::from_secs(2), "never stopped");
            std::thread::sleep(Duration::from_millis(2));
        }
        let after = silent.elapsed();
        assert!(
            after >= Duration::from_millis(DEFAULT_HEARTBEAT_TIMEOUT_MS),
            "{after:?}"
        );
        assert_eq!(*robot.0.lock().unwrap(), (false, 1));
        assert_eq!(emu.heartbeat_stops(), 1);
        // No new motion on a stale heartbeat; one again once it beats.
        assert!(c.write("COM_ACTION", "2").is_err());
        beat_for(&mut c, &mut n, Duration::ZERO);
        c.write("COM_ACTION", "2").unwrap();
        emu.stop();
    }

    #[test]
    fn a_client_that_never_beats_is_not_watched() {
        let robot = Mover::default();
        let (emu, mut c) = start(&robot);
        c.write("COM_ACTION", "2").unwrap();
        std::thread::sleep(Duration::from_millis(400));
        assert_eq!(c.read("COM_ACTION").unwrap(), "2");
        assert_eq!(emu.heartbeat_stops(), 0);
        emu.stop();
    }
}
