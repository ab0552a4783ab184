//! navtwin-devices: the wire to the lab devices (NatNet, OpenIGTLink, KukaVarProxy), their
//! emulators, calibration files, and session recording with its replay reader (the
//! recorded bytes read back as the session's devices).

#![warn(missing_docs)]

pub mod atomic_file;
pub mod calibration_files;
pub mod clock;
pub mod device_set;
pub mod kukavarproxy;
pub mod markups;
pub mod natnet;
pub mod openigtlink;
pub mod plus_sequence;
pub mod record;
pub mod replay;
pub mod stamp_log;
