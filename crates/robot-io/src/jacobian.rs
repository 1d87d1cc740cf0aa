//! The geometric Jacobian of a link.
//!
//! Rows follow the workspace's rotation-first tangent convention (β = ⟨ω, t⟩, see `lie`):
//! rows 0..3 are the link's angular velocity ω, rows 3..6 the linear velocity v of the link
//! frame's origin, both in the base frame, so that `[ω; v] = J(q) q̇`.
//! For a revolute joint with base-frame axis `a` through point `p`, the column is
//! `[a; a × (o − p)]` with `o` the link origin; for a prismatic joint it is `[0; a]`.
//! A mimic joint adds `multiplier ×` its column to the column of the joint it follows;
//! joints that do not move the link have zero columns.

use nalgebra::{Isometry3, Matrix6xX, Vector3};

use crate::chain::{Chain, JointKind, JointValue};
use crate::error::{Error, Result};

impl Chain {
    /// Geometric Jacobian of `link` at `q`: `(6, dof)`, rows `[ω; v]` in the base frame.
    pub fn jacobian(&self, q: &[f64], link: usize) -> Result<Matrix6xX<f64>> {
        let mut frames = vec![Isometry3::identity(); self.links.len()];
        let mut jac = Matrix6xX::zeros(self.dof());
        self.jacobian_into(q, link, &mut frames, &mut jac)?;
        Ok(jac)
    }

    /// Allocation-free Jacobian: `frames` (length [`Chain::num_links`]) receives all links'
    /// `base_from_link`, `jacobian` (`(6, dof)`) is overwritten; returns `base_from_link` of `link`.
    pub fn jacobian_into(
        &self,
        q: &[f64],
        link: usize,
        frames: &mut [Isometry3<f64>],
        jacobian: &mut Matrix6xX<f64>,
    ) -> Result<Isometry3<f64>> {
        self.check_link(link)?;
        if jacobian.ncols() != self.dof() {
            return Err(Error::Length {
                what: "jacobian columns",
                got: jacobian.ncols(),
                expected: self.dof(),
            });
        }
        self.forward_kinematics(q, frames)?;
        self.jacobian_from_frames(link, frames, jacobian);
        Ok(frames[link])
    }

    /// Fills `jacobian` from precomputed `frames` (see [`Chain::forward_kinematics`]).
    pub(crate) fn jacobian_from_frames(
        &self,
        link: usize,
        frames: &[Isometry3<f64>],
        jacobian: &mut Matrix6xX<f64>,
    ) {
        jacobian.fill(0.0);
        let origin = frames[link].translation.vector;
        for j in self.parent_joints(link) {
            let joint = &self.joints[j];
            let (index, multiplier) = match joint.value {
                JointValue::Fixed => continue,
                JointValue::Independent { index } => (index, 1.0),
                JointValue::Mimic {
                    index, multiplier, ..
                } => (index, multiplier),
            };
            // The joint frame; its motion does not change the axis or the point on it.
            let base_from_joint = frames[joint.parent_link] * joint.parent_from_joint;
            let axis: Vector3<f64> = base_from_joint.rotation * joint.axis.into_inner();
            let (w, v) = match joint.kind {
                JointKind::Revolute | JointKind::Continuous => {
                    let p = base_from_joint.translation.vector;
                    (axis, axis.cross(&(origin - p)))
                }
                JointKind::Prismatic => (Vector3::zeros(), axis),
                JointKind::Fixed => continue,
            };
            let mut col = jacobian.column_mut(index);
            for r in 0..3 {
                col[r] += multiplier * w[r];
                col[r + 3] += multiplier * v[r];
            }
        }
    }
}
