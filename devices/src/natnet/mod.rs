//! NatNet 2.7, the protocol of OptiTrack Motive 1.7: codec, client (a live
//! [`navtwin_core::Tracker`]) and a Motive emulator that streams any tracker.
//!
//! Layout after the NatNet SDK 2.7 sample `PacketClient.cpp` (NaturalPoint), checked
//! against captures of Motive 1.7.2.

mod arrival;
mod client;
mod codec;
mod emulator;
mod error;
mod mapping;
mod protocol;
pub mod section;
mod wire;

pub use client::{MODELS_CHANGED, NatNetClient, NatNetConfig, NatNetTracker};
pub use codec::{
    DataDescription, FrameOfData, LabelledMarker, MarkerSet, ModelDefs, Packet, RigidBody,
    RigidBodyDescription, Sender, Skeleton, decode_packet, encode_packet, encode_packet_into,
    message_id,
};
pub use emulator::{EmulatorConfig, MotiveEmulator, run_motive_emulator};
pub use error::NatNetError;
pub use mapping::{MM_PER_M, body_names, from_tracker_frame, to_tracker_frame};
pub use protocol::{COMMAND_PORT, DATA_PORT, MULTICAST_GROUP, Version};
pub use wire::MAX_NAME_LENGTH;
