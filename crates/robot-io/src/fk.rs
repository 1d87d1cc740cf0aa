//! Forward kinematics: `base_from_link` of every link (or of one) for a joint vector.
//!
//! For link `k` with parent `p` and parent joint `j`:
//! `base_from_link[k] = base_from_link[p] * parent_from_joint[j] * motion_j(q)`,
//! where `motion_j` rotates about (revolute, continuous) or translates along (prismatic) the
//! joint axis. The base frame is the root link's frame.
//! The hot path ([`Chain::forward_kinematics`], [`Chain::link_pose`]) does not allocate.

use nalgebra::Isometry3;
use rayon::prelude::*;

use crate::chain::{Chain, JointKind};
use crate::error::{Error, Result};

/// A joint-vector entry outside its joint's URDF limits (see [`Chain::limit_violations`]).
#[derive(Clone, Debug, PartialEq)]
pub struct LimitViolation {
    /// Index into the joint vector.
    pub index: usize,
    /// The joint's URDF name.
    pub joint: String,
    /// The value given (rad or m).
    pub value: f64,
    /// The joint's lower limit.
    pub lower: f64,
    /// The joint's upper limit.
    pub upper: f64,
}

impl std::fmt::Display for LimitViolation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "joint `{}` (index {}) is {}, outside its limits [{}, {}]",
            self.joint, self.index, self.value, self.lower, self.upper
        )
    }
}

impl Chain {
    /// Writes `base_from_link` of every link (topological order, see [`Chain::links`]) into
    /// `base_from_links` (length [`Chain::num_links`]) for the joint vector `q`
    /// (length [`Chain::dof`], rad and m). Does not allocate.
    pub fn forward_kinematics(
        &self,
        q: &[f64],
        base_from_links: &mut [Isometry3<f64>],
    ) -> Result<()> {
        self.check_q(q)?;
        if base_from_links.len() != self.links.len() {
            return Err(Error::Length {
                what: "link pose buffer",
                got: base_from_links.len(),
                expected: self.links.len(),
            });
        }
        self.fk_unchecked(q, base_from_links);
        Ok(())
    }

    /// The entries of `q` (length [`Chain::dof`]) outside their joints' URDF limits, in
    /// joint-vector order; empty when every value is within its limits (bounds included).
    /// Forward kinematics itself accepts any finite value; callers decide whether a violation
    /// is a warning or an error.
    pub fn limit_violations(&self, q: &[f64]) -> Result<Vec<LimitViolation>> {
        self.check_q(q)?;
        Ok(self
            .independent_joints()
            .zip(q)
            .enumerate()
            .filter(|(_, (j, v))| **v < j.limits.lower || **v > j.limits.upper)
            .map(|(index, (j, &value))| LimitViolation {
                index,
                joint: j.name.clone(),
                value,
                lower: j.limits.lower,
                upper: j.limits.upper,
            })
            .collect())
    }

    #[inline]
    pub(crate) fn fk_unchecked(&self, q: &[f64], base_from_links: &mut [Isometry3<f64>]) {
        base_from_links[0] = Isometry3::identity();
        for (j, joint) in self.joints.iter().enumerate() {
            let parent = base_from_links[joint.parent_link];
            let parent_from_child = if joint.kind == JointKind::Fixed {
                joint.parent_from_joint
            } else {
                joint.parent_from_joint * joint.motion(joint.value_of(q))
            };
            base_from_links[j + 1] = parent * parent_from_child;
        }
    }

    /// All links' `base_from_link` for `q`, allocating the result.
    pub fn fk(&self, q: &[f64]) -> Result<Vec<Isometry3<f64>>> {
        let mut out = vec![Isometry3::identity(); self.links.len()];
        self.forward_kinematics(q, &mut out)?;
        Ok(out)
    }

    /// `base_from_link` of one link (by index), composing only the joints between it and the
    /// root. Does not allocate.
    pub fn link_pose(&self, q: &[f64], link: usize) -> Result<Isometry3<f64>> {
        self.check_q(q)?;
        self.check_link(link)?;
        Ok(self.link_pose_unchecked(q, link))
    }

    #[inline]
    pub(crate) fn link_pose_unchecked(&self, q: &[f64], link: usize) -> Isometry3<f64> {
        // Walking up from the link: base_from_link = parent_from_child(root side) · … · parent_from_child(link).
        let mut base_from_link = Isometry3::identity();
        for j in self.parent_joints(link) {
            let joint = &self.joints[j];
            if joint.kind != JointKind::Fixed {
                base_from_link = joint.motion(joint.value_of(q)) * base_from_link;
            }
            base_from_link = joint.parent_from_joint * base_from_link;
        }
        base_from_link
    }

    /// `base_from_link` of the link called `name`.
    pub fn link_pose_by_name(&self, q: &[f64], name: &str) -> Result<Isometry3<f64>> {
        let link = self.link_index(name)?;
        self.link_pose(q, link)
    }

    /// Batched forward kinematics over many joint vectors, in parallel (rayon).
    ///
    /// `qs`: `(batch, dof)` row-major; `base_from_links`: `(batch, num_links)` row-major,
    /// overwritten.
    pub fn forward_kinematics_batch(
        &self,
        qs: &[f64],
        base_from_links: &mut [Isometry3<f64>],
    ) -> Result<()> {
        let dof = self.dof();
        let n_links = self.links.len();
        let batch = qs
            .len()
            .checked_div(dof)
            .unwrap_or(base_from_links.len() / n_links);
        if qs.len() != batch * dof {
            return Err(Error::Length {
                what: "batched joint vectors",
                got: qs.len(),
                expected: batch * dof,
            });
        }
        if base_from_links.len() != batch * n_links {
            return Err(Error::Length {
                what: "batched link pose buffer",
                got: base_from_links.len(),
                expected: batch * n_links,
            });
        }
        if let Some(index) = qs.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                what: "batched joint vectors",
                index,
            });
        }
        // Chunks of rows so that each rayon task amortises its overhead over many evaluations.
        const ROWS_PER_TASK: usize = 64;
        base_from_links
            .par_chunks_mut(n_links * ROWS_PER_TASK)
            .enumerate()
            .for_each(|(t, out)| {
                let first = t * ROWS_PER_TASK;
                for (r, row_out) in out.chunks_mut(n_links).enumerate() {
                    let row = first + r;
                    self.fk_unchecked(&qs[row * dof..(row + 1) * dof], row_out);
                }
            });
        Ok(())
    }
}
