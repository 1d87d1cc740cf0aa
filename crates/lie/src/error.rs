//! The one error type of this crate: what went wrong when a validated constructor or a `try_*` map rejects its input.

/// Why a rotation, pose or twist was rejected.
///
/// Messages are lowercase, carry the offending data and never end with a period.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LieError {
    /// A rotation vector ω (an element of so(3)) contains NaN or ±∞.
    #[error("rotation vector contains a non-finite value: {omega:?}")]
    NonFiniteRotationVector {
        /// The offending rotation vector.
        omega: [f64; 3],
    },
    /// A twist ⟨ω, t⟩ (an element of se(3)) contains NaN or ±∞.
    #[error("twist <omega, t> contains a non-finite value: {twist:?}")]
    NonFiniteTwist {
        /// The offending twist, rotation part first.
        twist: [f64; 6],
    },
    /// A matrix handed to a validated constructor contains NaN or ±∞.
    #[error("{rows}x{cols} matrix contains a non-finite value at row {row}, column {col}: {value}")]
    NonFiniteMatrix {
        /// Number of rows of the matrix.
        rows: usize,
        /// Number of columns of the matrix.
        cols: usize,
        /// Row of the first non-finite entry.
        row: usize,
        /// Column of the first non-finite entry.
        col: usize,
        /// The non-finite entry.
        value: f64,
    },
    /// A pose (rotation quaternion or translation) contains NaN or ±∞.
    #[error(
        "pose contains a non-finite value: quaternion (w, i, j, k) = {quaternion:?}, translation = {translation:?}"
    )]
    NonFinitePose {
        /// The quaternion in (w, i, j, k) order.
        quaternion: [f64; 4],
        /// The translation.
        translation: [f64; 3],
    },
    /// The 3×3 rotation block is not orthonormal within the tolerance.
    #[error(
        "rotation block is not orthonormal: max |R^T R - I| = {max_error:e} exceeds the tolerance {tolerance:e}"
    )]
    NotOrthonormal {
        /// The largest absolute entry of RᵀR − I.
        max_error: f64,
        /// The tolerance it was checked against.
        tolerance: f64,
    },
    /// The 3×3 block is orthonormal but a reflection (determinant −1), not a rotation.
    #[error(
        "rotation block has determinant {determinant}, expected +1 (it is a reflection, not a rotation)"
    )]
    Reflection {
        /// The determinant of the 3×3 block.
        determinant: f64,
    },
    /// The last row of a homogeneous 4×4 matrix is not \[0, 0, 0, 1\] within the tolerance.
    #[error(
        "last row of the homogeneous matrix is {row:?}, expected [0, 0, 0, 1] within {tolerance:e}"
    )]
    BadHomogeneousRow {
        /// The last row as found.
        row: [f64; 4],
        /// The tolerance it was checked against.
        tolerance: f64,
    },
    /// A quaternion handed to a constructor is too far from unit norm to be a rotation.
    #[error(
        "quaternion (w, i, j, k) = {quaternion:?} has norm {norm}, expected 1 within {tolerance:e}"
    )]
    NotUnitQuaternion {
        /// The quaternion in (w, i, j, k) order.
        quaternion: [f64; 4],
        /// Its Euclidean norm.
        norm: f64,
        /// The tolerance on |norm − 1|.
        tolerance: f64,
    },
}
