//! `navtwin emulate motive|kukavarproxy|lab`: the lab's device servers over the simulated
//! world of a live configuration's `[sim]` — Motive (NatNet 2.7, wall-clock paced at the
//! tracker's frame rate), KukaVarProxy (the world's KR6 advancing with wall-clock time), or
//! the whole lab in one process (both, plus the stand-in operator, over one world whose
//! cameras see the robot and the operator, with an optional ground-truth log). Each runs
//! until killed (SIGINT, SIGTERM) or `--duration`.

use super::VerbResult;
use navtwin_devices::natnet::EmulatorConfig;
use navtwin_lab::live::emulate::{LabEmulator, LabServers, lab_of, run_motive, start_kukavarproxy};
use navtwin_lab::observe::Observer;
use navtwin_scenarios::rerun_log::{LIVE_VIZ_EVERY, Recording};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Arguments of `navtwin emulate`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    device: Device,
}

/// The emulated device.
#[derive(clap::Subcommand)]
enum Device {
    /// Motive streaming the simulated tracker over NatNet 2.7.
    Motive {
        /// A live configuration whose `[sim]` section describes the lab (config/live-sim.toml).
        #[arg(long)]
        scenario: PathBuf,
        /// Local interface (command socket, multicast interface); default 127.0.0.1.
        #[arg(long)]
        local_address: Option<String>,
        /// Multicast group[:port] of the data stream (default 239.255.42.99:1511).
        #[arg(long, conflicts_with = "unicast")]
        multicast: Option<String>,
        /// Unicast destination ip[:port] instead of multicast.
        #[arg(long)]
        unicast: Option<String>,
        /// Command port (Motive's 1510; 0 picks a free one).
        #[arg(long, default_value_t = 1510)]
        command_port: u16,
        /// Log each frame datagram's number and send time (CLOCK_MONOTONIC and wall clock, ns)
        /// to this file, one line per datagram (docs/latency.md, "From the datagram's send to
        /// the TRANSFORM's receipt").
        #[arg(long)]
        send_log: Option<PathBuf>,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
    },
    /// The whole lab: Motive, KukaVarProxy and the stand-in operator over one world.
    Lab {
        /// A live configuration with a `[sim]` section (config/lab-in-a-box.toml).
        config: PathBuf,
        /// Seed of the world (default: the `[sim]` section's).
        #[arg(long)]
        seed: Option<u64>,
        /// Local interface of Motive's command socket (and multicast interface).
        #[arg(long)]
        local_address: Option<String>,
        /// Multicast group[:port] of the data stream instead of unicast.
        #[arg(long, conflicts_with = "unicast")]
        multicast: Option<String>,
        /// Unicast destination ip[:port] of the data stream (default 127.0.0.1:1511).
        #[arg(long)]
        unicast: Option<String>,
        /// Motive's command port.
        #[arg(long, default_value_t = 1510)]
        command_port: u16,
        /// Log each frame datagram's number and send time (CLOCK_MONOTONIC and wall clock, ns)
        /// to this file, one line per datagram (docs/latency.md, "From the datagram's send to
        /// the TRANSFORM's receipt").
        #[arg(long)]
        send_log: Option<PathBuf>,
        /// KukaVarProxy's address.
        #[arg(long, default_value = "127.0.0.1")]
        kvp_bind: String,
        /// KukaVarProxy's port.
        #[arg(long, default_value_t = 7000)]
        kvp_port: u16,
        /// The stand-in operator's address (`[operator] kind = "scripted"`).
        #[arg(long, default_value = "127.0.0.1:7001")]
        operator: std::net::SocketAddr,
        /// Write the ground truth, one JSON line per tracker frame, to this file.
        #[arg(long)]
        truth: Option<PathBuf>,
        /// Rerun recording of the world (`--rrd FILE`, `--viewer`, `--connect URL`,
        /// `--viz-every N`, default every 10th frame).
        #[command(flatten)]
        viz: super::viz_flags::VizFlags,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
    },
    /// KukaVarProxy over the simulated KR6.
    Kukavarproxy {
        /// Address to bind.
        #[arg(long, default_value = "127.0.0.1")]
        bind: String,
        /// Port.
        #[arg(long, default_value_t = 7000)]
        port: u16,
        /// A live configuration whose `[sim]` section describes the world.
        #[arg(long, default_value = "config/live-sim.toml")]
        config: PathBuf,
        /// Seed of the world (default: the `[sim]` section's).
        #[arg(long)]
        seed: Option<u64>,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
    },
}

/// A stop flag raised after `duration` seconds (never without one), or at SIGINT/SIGTERM.
fn stop_after(duration: Option<f64>) -> Arc<AtomicBool> {
    let stop = super::signal_flag("emulate", "");
    if let Some(d) = duration {
        let s = stop.clone();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_secs_f64(d.max(0.0)));
            s.store(true, Ordering::Relaxed);
        });
    }
    stop
}

/// Runs the verb.
pub fn run(a: Args) -> VerbResult {
    match a.device {
        Device::Motive {
            scenario,
            local_address,
            multicast,
            unicast,
            command_port,
            send_log,
            duration,
        } => {
            let mut cfg = EmulatorConfig::from_cli(
                local_address.as_deref(),
                multicast.as_deref(),
                unicast.as_deref(),
            )
            .map_err(navtwin_nav::LiveError::from)?;
            cfg.command_port = command_port;
            cfg.send_log = send_log;
            let lab = lab_of(&scenario, None)?;
            eprintln!("navtwin emulate motive: frames to {}", cfg.destination);
            let sent = run_motive(&lab, cfg, &stop_after(duration))?;
            eprintln!("navtwin emulate motive: {sent} frames sent");
        }
        Device::Lab {
            config,
            seed,
            local_address,
            multicast,
            unicast,
            command_port,
            send_log,
            kvp_bind,
            kvp_port,
            operator,
            truth,
            viz,
            duration,
        } => {
            // Unicast to the loopback data port unless told otherwise.
            let unicast = match (&multicast, unicast) {
                (None, None) => Some("127.0.0.1:1511".to_owned()),
                (_, u) => u,
            };
            let mut motive = EmulatorConfig::from_cli(
                local_address.as_deref(),
                multicast.as_deref(),
                unicast.as_deref(),
            )
            .map_err(navtwin_nav::LiveError::from)?;
            motive.command_port = command_port;
            motive.send_log = send_log;
            let destination = motive.destination;
            let recording =
                Recording::open_sampled("navtwin emulate lab", &viz.options(), LIVE_VIZ_EVERY)?;
            let servers = LabServers {
                motive,
                kvp_bind,
                kvp_port,
                operator,
                truth,
                observer: recording.clone().map(|r| r as Arc<dyn Observer>),
            };
            let cfg = super::live_config(&config)?;
            let lab = LabEmulator::start(&cfg, seed, &servers)?;
            eprintln!(
                "navtwin emulate lab: Motive on {} (frames to {destination}), KukaVarProxy on {}, \
                 stand-in operator on {}",
                lab.motive_command_address(),
                lab.kvp_address(),
                lab.operator_address()
            );
            let stop = stop_after(duration);
            while !stop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(20));
            }
            let (sent, cost) = lab.stop();
            eprintln!("navtwin emulate lab: stopped, {sent} frames sent");
            if let Some(r) = recording {
                r.finish()?;
                eprintln!(
                    "navtwin emulate lab: Rerun {:.0} µs per frame on average, {:.0} µs at most ({} frames)",
                    cost.mean_us(),
                    cost.max.as_secs_f64() * 1e6,
                    cost.frames
                );
            }
        }
        Device::Kukavarproxy {
            bind,
            port,
            config,
            seed,
            duration,
        } => {
            let lab = lab_of(&config, seed)?;
            let handle = start_kukavarproxy(&lab, &bind, port)?;
            eprintln!(
                "navtwin emulate kukavarproxy: serving on {}",
                handle.local_addr()
            );
            let stop = stop_after(duration);
            while !stop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(20));
            }
            handle.stop();
        }
    }
    Ok(())
}
