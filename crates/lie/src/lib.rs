//! SO(3) and SE(3) for the whole workspace: one trusted implementation of rotations, rigid poses, their exp and log
//! maps and Jacobians in `f64` on [nalgebra] types, and behind the `tensor` feature a batched, differentiable
//! SE(3) exp map on candle tensors (what grasp transfer optimises per instance).
//!
//! The principal functions are [`se3::exp`] and [`se3::log`]; [`so3`] holds the rotation-only versions.
//!
//! # Conventions (stated once, used by every crate of the workspace)
//!
//! * **Poses** are [`Isometry3<f64>`] named `a_from_b`: the transform taking the coordinates of a point in frame b to its
//!   coordinates in frame a, `p_a = a_from_b * p_b`. Composition then checks itself:
//!   `world_from_gripper = world_from_object * object_from_gripper`; the inverse of `a_from_b` is `b_from_a`.
//!   Composition, inversion and action on points are nalgebra's `*` and `inverse()`; [`se3::compose`],
//!   [`se3::inverse`] and [`se3::transform_point`] are the same operations as named functions.
//! * **Twists** (elements of se(3)) are [`Vector6<f64>`] in the order **ξ = ⟨ω, t⟩, rotation first**, as the thesis'
//!   β = ⟨ω, t⟩: `xi[0..3]` is the rotation vector ω (axis × angle, rad), `xi[3..6]` the translational part t (m).
//!   Note that t is *not* the translation of exp(ξ): that is V t, with V = [`so3::left_jacobian`]`(ω)`.
//! * **Rotation vectors** (elements of so(3)) are [`Vector3<f64>`]; θ = ‖ω‖ is the angle; \[ω\] is [`so3::hat`]`(ω)`.
//! * **Jacobians** are stated for both perturbation sides, and named after the side the perturbation lands on:
//!   the left Jacobian J_l satisfies exp(ξ + δ) ≈ exp(J_l(ξ) δ) · exp(ξ) (a small motion applied on the left, in
//!   frame a of `a_from_b`), the right Jacobian J_r(ξ) = J_l(−ξ) satisfies exp(ξ + δ) ≈ exp(ξ) · exp(J_r(ξ) δ)
//!   (applied on the right, in frame b). Pose uncertainty and updates in this workspace use the **left** perturbation
//!   T ← exp(δ) T unless a function says otherwise; then log(exp(δ) T) ≈ log(T) + J_l⁻¹(log T) δ.
//! * **Adjoint**: T exp(ξ) T⁻¹ = exp(Ad_T ξ), with Ad_T = \[\[R, 0\], \[\[p\] R, R\]\] in the ⟨ω, t⟩ order ([`se3::adjoint`]).
//! * Units are SI (m, rad).
//!
//! # Small angles and bad input
//!
//! Every coefficient (sin θ/θ, (1 − cos θ)/θ², (θ − sin θ)/θ³, …) is a Taylor series in θ² below a threshold, so the
//! maps and Jacobians are exact at θ = 0 and smooth across the threshold; `log` is robust at θ = 0 and θ = π.
//!
//! A non-finite twist or pose has no exp or log. [`se3::exp`], [`se3::log`], [`so3::exp`] and [`so3::log`] **panic**
//! with a message naming the input rather than return a NaN pose; their `try_*` twins ([`se3::try_exp`], …) return
//! [`LieError`] instead, for input from files or optimisers that may diverge. Raw matrices and quaternions enter
//! through validated constructors ([`se3::from_matrix`], [`so3::from_matrix`], [`se3::from_quat_translation`]) that
//! reject non-finite, non-orthonormal and reflecting input. Purely algebraic helpers (hat, Jacobians, adjoint) propagate
//! non-finite values like any arithmetic.
//!
//! The exp map follows the official Grasp-Transfer code (`camera.py`, `Lie.se3_to_SE3`); the thesis (§3.2) misprints
//! its third coefficient as (1 − sin θ)/θ³, see [`se3`].
//!
//! # Feature `tensor`
//!
//! [`tensor::se3_exp`] maps twists `(batch, 6)` (`f32` or `f64` candle tensors) to `(batch, 3, 4)` blocks `[R | p]`
//! through differentiable candle ops with the same small-angle series, so gradients reach the twists (finite and
//! correct at θ = 0); [`tensor::transform_points`] applies such blocks to `(batch, n, 3)` points.
//! [`tensor::rot_trans_from_isometries`] and [`tensor::isometries_from_rot_trans`] are the f64 ↔ tensor crossings.
//!
//! # Example
//!
//! ```
//! use lie::{se3, so3, Isometry3, Point3, Vector3, Vector6};
//!
//! // A twist <omega, t>: a quarter turn about z while moving along x.
//! let xi = Vector6::new(0.0, 0.0, std::f64::consts::FRAC_PI_2, 1.0, 0.0, 0.0);
//! let world_from_object: Isometry3<f64> = se3::exp(&xi);
//!
//! // log inverts exp.
//! assert!((se3::log(&world_from_object) - xi).norm() < 1e-12);
//!
//! // Poses act on points; names check the frames.
//! let p_object = Point3::new(0.1, 0.0, 0.0);
//! let p_world = se3::transform_point(&world_from_object, &p_object);
//! assert!((world_from_object.inverse() * p_world - p_object).norm() < 1e-12);
//!
//! // Halfway along the screw motion from the identity.
//! let halfway = se3::interpolate(&Isometry3::identity(), &world_from_object, 0.5);
//! assert!((halfway * halfway).translation.vector.relative_eq(
//!     &world_from_object.translation.vector, 1e-12, 1e-12));
//!
//! // The rotation part alone.
//! let r = so3::exp(&Vector3::new(0.0, 0.0, 0.3));
//! assert!((so3::log(&r) - Vector3::new(0.0, 0.0, 0.3)).norm() < 1e-12);
//!
//! // Bad input is an error, not a NaN pose.
//! assert!(se3::try_exp(&Vector6::new(f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0)).is_err());
//! ```

mod coefficients;
mod error;
pub mod se3;
pub mod so3;
#[cfg(feature = "tensor")]
pub mod tensor;

pub use error::LieError;
pub use nalgebra::{
    Isometry3, Matrix3, Matrix4, Matrix6, Point3, Quaternion, Rotation3, Similarity3, Translation3,
    UnitQuaternion, Vector3, Vector6,
};
