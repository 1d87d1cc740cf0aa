//! The Franka Emika Panda with its hand, from this crate's `assets/panda/panda.urdf`.
//!
//! The URDF is written from Franka's published modified-DH parameters (Craig's convention,
//! `T = RotX(α) TransX(a) RotZ(θ) TransZ(d)` per joint):
//! a = [0, 0, 0, 0.0825, −0.0825, 0, 0.088], d = [0.333, 0, 0.316, 0, 0.384, 0, 0],
//! α = [0, −π/2, π/2, π/2, −π/2, π/2, π/2], flange d = 0.107, joint limits from the datasheet;
//! provenance in this crate's `assets/panda/README.md`.
//! The joint vector has 8 entries: `panda_joint1..7` (rad) and `panda_finger_joint1` (m, each
//! finger's travel, 0 to 0.04; the opening is twice that). Use [`Chain::freeze`] for the 7-joint arm.

use std::path::PathBuf;

use crate::chain::Chain;
use crate::error::Result;

/// The Panda URDF text (embedded at compile time from this crate's `assets/panda/panda.urdf`,
/// which the published package contains).
pub const PANDA_URDF: &str = include_str!("../assets/panda/panda.urdf");

/// Name of the base link.
pub const PANDA_BASE_LINK: &str = "panda_link0";
/// Name of the flange link (`d = 0.107` past joint 7).
pub const PANDA_FLANGE_LINK: &str = "panda_link8";
/// Name of the hand link (on the flange, rotated by −π/4 about z).
pub const PANDA_HAND_LINK: &str = "panda_hand";
/// Name of the tool-centre-point link, 0.1034 m from the flange along the hand's z axis.
pub const PANDA_TCP_LINK: &str = "panda_hand_tcp";
/// Name of the grasp-frame link: at the TCP, approach along +x, fingers closing along z.
pub const PANDA_GRASP_LINK: &str = "panda_grasp";
/// Name of the finger joint (the second finger mimics it).
pub const PANDA_FINGER_JOINT: &str = "panda_finger_joint1";

/// Path of this crate's `assets/panda/panda.urdf`.
pub fn panda_urdf_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/panda/panda.urdf")
}

/// The Panda with its hand: 8 joint-vector entries (7 arm joints, 1 finger).
pub fn panda() -> Result<Chain> {
    Chain::from_urdf_str(PANDA_URDF, "assets/panda/panda.urdf")
}

/// The 7-joint Panda arm with the fingers fixed at `finger_travel_m` each
/// (opening `2 × finger_travel_m`, 0 to 0.08 m).
pub fn panda_arm(finger_travel_m: f64) -> Result<Chain> {
    panda()?.freeze(&[(PANDA_FINGER_JOINT, finger_travel_m)])
}
