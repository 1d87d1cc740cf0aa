//! The one error type of `robot-io`: every failure names the file, element or value it is about.

use std::path::PathBuf;

/// Errors of URDF loading, mesh resolution, kinematics queries and trajectory/grasp files.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("cannot access `{path}`: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// A file larger than the reader's documented limit.
    #[error(
        "`{path}` is {bytes} bytes, over the limit of {limit} bytes for this file type; refused"
    )]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its size.
        bytes: u64,
        /// The limit.
        limit: u64,
    },
    /// urdf-rs rejected the XML.
    #[error("malformed urdf `{source_name}`: {message}")]
    UrdfSyntax {
        /// File name (or the name given to an in-memory string).
        source_name: String,
        /// The parser's message.
        message: String,
    },
    /// A numeric attribute that is not a finite number (NaN, inf, or not a number at all).
    #[error(
        "bad number `{value}` in attribute `{attribute}` at line {line} of `{source_name}` (must be finite)"
    )]
    BadNumber {
        /// File name.
        source_name: String,
        /// 1-based line number.
        line: usize,
        /// Attribute name (`xyz`, `rpy`, `lower`, ...).
        attribute: String,
        /// The offending text.
        value: String,
    },
    /// The URDF has no links.
    #[error("urdf `{source_name}` has no links")]
    NoLinks {
        /// File name.
        source_name: String,
    },
    /// More than one link has no parent joint.
    #[error("urdf `{source_name}` has several root links: {roots:?}")]
    MultipleRoots {
        /// File name.
        source_name: String,
        /// Names of the parentless links.
        roots: Vec<String>,
    },
    /// Every link has a parent, or some links are not reachable from the root.
    #[error("urdf `{source_name}` has a kinematic cycle through link `{link}`")]
    Cycle {
        /// File name.
        source_name: String,
        /// A link on (or below) the cycle.
        link: String,
    },
    /// A joint's parent or child names a link that does not exist.
    #[error("joint `{joint}` in `{source_name}` names unknown {role} link `{link}`")]
    UnknownLinkInJoint {
        /// File name.
        source_name: String,
        /// The joint.
        joint: String,
        /// `parent` or `child`.
        role: &'static str,
        /// The missing link name.
        link: String,
    },
    /// Two links or two joints share a name.
    #[error("duplicate {kind} name `{name}` in `{source_name}`")]
    DuplicateName {
        /// File name.
        source_name: String,
        /// `link` or `joint`.
        kind: &'static str,
        /// The repeated name.
        name: String,
    },
    /// A link is the child of two joints (URDF describes trees).
    #[error(
        "link `{link}` in `{source_name}` is the child of two joints, `{first}` and `{second}`"
    )]
    TwoParents {
        /// File name.
        source_name: String,
        /// The link.
        link: String,
        /// First parent joint.
        first: String,
        /// Second parent joint.
        second: String,
    },
    /// Floating, planar and spherical joints are not supported.
    #[error(
        "joint `{joint}` in `{source_name}` has unsupported type `{kind}` (supported: revolute, continuous, prismatic, fixed)"
    )]
    UnsupportedJoint {
        /// File name.
        source_name: String,
        /// The joint.
        joint: String,
        /// Its type.
        kind: String,
    },
    /// A moving joint whose axis is the zero vector.
    #[error("joint `{joint}` in `{source_name}` has a zero axis")]
    ZeroAxis {
        /// File name.
        source_name: String,
        /// The joint.
        joint: String,
    },
    /// A revolute or prismatic joint without a `<limit>` element.
    #[error(
        "joint `{joint}` in `{source_name}` is revolute or prismatic but has no <limit> element"
    )]
    MissingLimit {
        /// File name.
        source_name: String,
        /// The joint.
        joint: String,
    },
    /// Joint limits with `lower > upper`.
    #[error("joint `{joint}` in `{source_name}` has lower limit {lower} above upper limit {upper}")]
    BadLimits {
        /// File name.
        source_name: String,
        /// The joint.
        joint: String,
        /// Lower limit.
        lower: f64,
        /// Upper limit.
        upper: f64,
    },
    /// A mimic element that names a missing, fixed or itself mimicking joint.
    #[error("mimic joint `{joint}` in `{source_name}` follows `{target}`: {reason}")]
    BadMimic {
        /// File name.
        source_name: String,
        /// The mimicking joint.
        joint: String,
        /// The joint it names.
        target: String,
        /// What is wrong.
        reason: &'static str,
    },
    /// A mesh reference that does not name an existing file under the root.
    #[error("mesh `{reference}` of link `{link}` not found (looked for `{tried}`)")]
    MeshNotFound {
        /// Link that references the mesh.
        link: String,
        /// The reference as written in the URDF.
        reference: String,
        /// The path that was tried.
        tried: PathBuf,
    },
    /// A mesh reference that resolves (through `..` or a symlink) outside the root directory.
    #[error(
        "mesh `{reference}` of link `{link}` resolves to `{resolved}`, outside the root `{root}`; refused"
    )]
    MeshEscapesRoot {
        /// Link that references the mesh.
        link: String,
        /// The reference as written in the URDF.
        reference: String,
        /// Where it resolved to.
        resolved: PathBuf,
        /// The allowed root.
        root: PathBuf,
    },
    /// A mesh reference that resolves to a folder (or anything else that is not a regular file).
    #[error(
        "mesh `{reference}` of link `{link}` resolves to `{resolved}`, which is not a regular file; refused"
    )]
    MeshNotAFile {
        /// Link that references the mesh.
        link: String,
        /// The reference as written in the URDF.
        reference: String,
        /// Where it resolved to.
        resolved: PathBuf,
    },
    /// A mesh reference with an unsupported scheme (`http://`, ...).
    #[error(
        "mesh `{reference}` of link `{link}` has an unsupported scheme (use package://, file://, a relative or an absolute path)"
    )]
    BadMeshReference {
        /// Link that references the mesh.
        link: String,
        /// The reference as written in the URDF.
        reference: String,
    },
    /// A mesh file that the workspace's mesh loader rejected.
    #[error("cannot load mesh `{path}`: {message}")]
    MeshLoad {
        /// The mesh file.
        path: PathBuf,
        /// The loader's message.
        message: String,
    },
    /// A mesh that parry cannot build a collider from (no triangles, bad indices).
    #[error("cannot build a collision mesh: {message}")]
    BadMesh {
        /// What is wrong.
        message: String,
    },
    /// A gripper opening outside `0..=max`.
    #[error("opening {opening_m} m of gripper `{gripper}` is outside 0 to {max_opening_m} m")]
    BadOpening {
        /// Gripper name.
        gripper: String,
        /// Requested opening.
        opening_m: f64,
        /// Largest opening.
        max_opening_m: f64,
    },
    /// A link name that the chain does not have.
    #[error("no link named `{name}` in robot `{robot}`")]
    UnknownLink {
        /// Robot name.
        robot: String,
        /// The requested name.
        name: String,
    },
    /// A joint name that the chain does not have (or that is not a moving, independent joint).
    #[error("no {what} joint named `{name}` in robot `{robot}`")]
    UnknownJoint {
        /// Robot name.
        robot: String,
        /// `moving` or `independent`.
        what: &'static str,
        /// The requested name.
        name: String,
    },
    /// A link index past the end.
    #[error("link index {index} out of range (robot has {count} links)")]
    LinkIndex {
        /// The index.
        index: usize,
        /// Number of links.
        count: usize,
    },
    /// A joint vector or buffer of the wrong length.
    #[error("{what} has length {got}, expected {expected}")]
    Length {
        /// What was passed.
        what: &'static str,
        /// Length given.
        got: usize,
        /// Length required.
        expected: usize,
    },
    /// A joint value or target that is NaN or infinite.
    #[error("{what} contains a non-finite value at index {index}")]
    NonFinite {
        /// What was passed.
        what: &'static str,
        /// The index of the bad value.
        index: usize,
    },
    /// Converting a Cartesian path into joints failed at one step.
    #[error(
        "ik path failed at step {step} of {steps}: {reason} (position error {position_error_m:.3e} m, rotation error {rotation_error_rad:.3e} rad)"
    )]
    IkPath {
        /// 0-based step.
        step: usize,
        /// Number of steps.
        steps: usize,
        /// Why.
        reason: String,
        /// Residual position error of the best attempt.
        position_error_m: f64,
        /// Residual rotation error of the best attempt.
        rotation_error_rad: f64,
    },
    /// An inverse-kinematics option out of its range (see `IkConfig::validate`).
    #[error("ik config `{field}` is {value}, must be {requirement}")]
    BadIkConfig {
        /// The option's field name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        requirement: &'static str,
    },
    /// The best inverse-kinematics attempt has a residual that is not a finite number.
    #[error(
        "ik residual is not finite (position error {position_error_m} m, rotation error {rotation_error_rad} rad): target or joint limits out of range"
    )]
    IkResidual {
        /// Position error of the best attempt.
        position_error_m: f64,
        /// Rotation error of the best attempt.
        rotation_error_rad: f64,
    },
    /// A pose that inverse kinematics could not reach within its tolerances.
    #[error(
        "{what} is not reachable: best attempt {position_error_m:.3e} m and {rotation_error_rad:.3e} rad away (tolerances {position_tolerance_m:.1e} m, {rotation_tolerance_rad:.1e} rad)"
    )]
    Unreachable {
        /// The pose, in words (`pre-grasp`, `grasp 3`, ...).
        what: String,
        /// Position error of the best attempt (m).
        position_error_m: f64,
        /// Rotation error of the best attempt (rad).
        rotation_error_rad: f64,
        /// The position tolerance (m).
        position_tolerance_m: f64,
        /// The rotation tolerance (rad).
        rotation_tolerance_rad: f64,
    },
    /// An approach-trajectory option out of its range (see `Approach::validate`).
    #[error("approach `{field}` is {value}, must be {requirement}")]
    BadApproach {
        /// The option's field name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        requirement: &'static str,
    },
    /// A grasp index past the end of a grasp file.
    #[error("no grasp {index}: the file has {count}")]
    NoGrasp {
        /// The index asked for.
        index: usize,
        /// Grasps in the file.
        count: usize,
    },
    /// A failure about one grasp of a grasp file.
    #[error("grasp {index}: {reason}")]
    Grasp {
        /// The grasp's index in the file.
        index: usize,
        /// What went wrong (shown in this error's message, so not its `source`).
        reason: Box<Error>,
    },
    /// A CSV file that does not parse.
    #[error("`{path}` line {line}: {message}")]
    Csv {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A JSON file that does not parse or has inconsistent contents.
    #[error("`{path}`: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
