//! The crate's one error type: every refusal names the input it refuses and why.

/// Errors of hand loading, object decomposition and trials.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The robot description could not be read or queried.
    #[error("robot description: {0}")]
    Robot(#[from] robot_io::Error),
    /// The hand link has not exactly two prismatic finger joints.
    #[error(
        "urdf `{source_name}` has {found} prismatic joint(s) under hand link `{hand}`, expected two fingers"
    )]
    MissingFingers {
        /// The URDF's name.
        source_name: String,
        /// The hand link.
        hand: String,
        /// How many prismatic child joints the hand has.
        found: usize,
    },
    /// A link of the hand has a collision geometry the simulation does not model.
    #[error(
        "link `{link}` of urdf `{source_name}` has a {kind} collision shape; boxes, spheres, cylinders and capsules are simulated"
    )]
    UnsupportedGeometry {
        /// The URDF's name.
        source_name: String,
        /// The link.
        link: String,
        /// What the shape is.
        kind: &'static str,
    },
    /// A finger or the hand has no collision shape at all.
    #[error("link `{link}` of urdf `{source_name}` has no collision shape to simulate")]
    NoCollision {
        /// The URDF's name.
        source_name: String,
        /// The link.
        link: String,
    },
    /// The grasp frame is not rigidly attached to the hand.
    #[error(
        "grasp link `{grasp}` of urdf `{source_name}` does not move rigidly with hand link `{hand}`"
    )]
    GraspNotOnHand {
        /// The URDF's name.
        source_name: String,
        /// The hand link.
        hand: String,
        /// The grasp link.
        grasp: String,
    },
    /// A finger joint whose limits or effort cannot drive a simulated finger.
    #[error(
        "finger joint `{joint}` of urdf `{source_name}` has limits [{lower}, {upper}] m and effort {effort} N; a finite range and a positive effort are needed"
    )]
    BadFingerJoint {
        /// The URDF's name.
        source_name: String,
        /// The joint.
        joint: String,
        /// Lower limit.
        lower: f64,
        /// Upper limit.
        upper: f64,
        /// Effort limit.
        effort: f64,
    },
    /// A pose or number given to a trial is not finite.
    #[error("{what} is not finite: {value}")]
    NonFinite {
        /// What was given.
        what: &'static str,
        /// Its value, printed.
        value: String,
    },
    /// A mesh that cannot become a simulated body.
    #[error("mesh `{name}` cannot be decomposed into convex parts: {reason}")]
    Decomposition {
        /// The mesh's name as the caller gave it.
        name: String,
        /// Why.
        reason: String,
    },
    /// A configuration value outside its documented range.
    #[error("invalid {what}: {value} (allowed: {allowed})")]
    BadConfig {
        /// The field.
        what: &'static str,
        /// Its value, printed.
        value: String,
        /// The allowed range.
        allowed: &'static str,
    },
}

/// Result with this crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
