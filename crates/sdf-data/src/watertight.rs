//! The watertightness check and the [`WatertightMesh`] it produces.
//!
//! A mesh is watertight here when every directed edge `(a, b)` of every face occurs exactly once
//! and its reverse `(b, a)` occurs exactly once too: every edge is shared by exactly two faces
//! that traverse it in opposite directions (a closed, consistently oriented 2-manifold along its
//! edges). The orientation must be outward, i.e. the enclosed signed volume positive.
//! On such meshes the angle-weighted pseudo-normal sign of Bærentzen & Aanæs (2005) is exact.

use std::collections::HashMap;

use crate::error::{Error, Result};
use crate::mesh::TriangleMesh;

/// A [`TriangleMesh`] that passed [`check_watertight`]: closed, consistently and outward oriented.
///
/// Made only by the fallible [`WatertightMesh::new`], so the signed-distance code never re-checks.
#[derive(Clone, Debug, PartialEq)]
pub struct WatertightMesh {
    mesh: TriangleMesh,
}

impl WatertightMesh {
    /// Checks `mesh` ([`TriangleMesh::validate`] and [`check_watertight`]) and wraps it.
    pub fn new(mesh: TriangleMesh) -> Result<Self> {
        mesh.validate()?;
        check_watertight(&mesh)?;
        Ok(WatertightMesh { mesh })
    }

    /// [`WatertightMesh::new`], except that a closed, consistently oriented mesh whose faces all
    /// point inward (negative enclosed volume) is flipped ([`TriangleMesh::flipped`]) instead of
    /// refused; returns the mesh and whether it was flipped, so the caller can say so.
    pub fn new_outward(mesh: TriangleMesh) -> Result<(Self, bool)> {
        mesh.validate()?;
        check_edges(&mesh)?;
        let flip = mesh.signed_volume() < 0.0;
        let mesh = if flip { mesh.flipped() } else { mesh };
        check_volume(&mesh)?;
        Ok((WatertightMesh { mesh }, flip))
    }

    /// The checked mesh.
    pub fn mesh(&self) -> &TriangleMesh {
        &self.mesh
    }

    /// Gives the mesh back.
    pub fn into_inner(self) -> TriangleMesh {
        self.mesh
    }
}

impl AsRef<TriangleMesh> for WatertightMesh {
    fn as_ref(&self) -> &TriangleMesh {
        &self.mesh
    }
}

/// Counts of edge defects, as found by [`edge_defects`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EdgeDefects {
    /// Undirected edges used by exactly one face (holes).
    pub boundary: usize,
    /// Undirected edges used by more than two faces.
    pub non_manifold: usize,
    /// Edges used twice in the same direction (neighbouring faces with opposite orientation).
    pub inconsistent: usize,
    /// Faces with a repeated vertex index.
    pub degenerate_faces: usize,
}

impl EdgeDefects {
    /// `true` when no defect was found.
    pub fn is_empty(&self) -> bool {
        *self == EdgeDefects::default()
    }
}

/// Directed edge counts of a mesh.
fn directed_edges(mesh: &TriangleMesh) -> HashMap<(u32, u32), u32> {
    let mut edges = HashMap::with_capacity(mesh.faces.len() * 3);
    for f in &mesh.faces {
        for k in 0..3 {
            *edges.entry((f[k], f[(k + 1) % 3])).or_insert(0) += 1;
        }
    }
    edges
}

/// Counts every edge defect (boundary, non-manifold, inconsistent orientation, degenerate faces).
pub fn edge_defects(mesh: &TriangleMesh) -> EdgeDefects {
    let edges = directed_edges(mesh);
    let mut d = EdgeDefects {
        degenerate_faces: mesh
            .faces
            .iter()
            .filter(|f| f[0] == f[1] || f[1] == f[2] || f[2] == f[0])
            .count(),
        ..EdgeDefects::default()
    };
    for (&(a, b), &n) in &edges {
        if a == b {
            continue;
        }
        let m = edges.get(&(b, a)).copied().unwrap_or(0);
        // Visit each undirected edge once.
        if (a, b) > (b, a) && m > 0 {
            continue;
        }
        let total = n + m;
        if total == 1 {
            d.boundary += 1;
        } else if total > 2 {
            d.non_manifold += 1;
        } else if n != 1 || m != 1 {
            d.inconsistent += 1;
        }
    }
    d
}

/// Checks that every edge is shared by exactly two oppositely oriented faces and that the mesh
/// encloses a positive volume; the error names the first defect found.
pub fn check_watertight(mesh: &TriangleMesh) -> Result<()> {
    check_edges(mesh)?;
    check_volume(mesh)
}

/// The edge part of [`check_watertight`]: degenerate faces, holes, non-manifold and
/// inconsistently oriented edges.
fn check_edges(mesh: &TriangleMesh) -> Result<()> {
    for (i, f) in mesh.faces.iter().enumerate() {
        if f[0] == f[1] || f[1] == f[2] || f[2] == f[0] {
            return Err(Error::NotWatertight {
                reason: format!("face {i} {f:?} repeats a vertex"),
            });
        }
    }
    let edges = directed_edges(mesh);
    // Deterministic message: report the smallest offending edge.
    let mut bad: Option<((u32, u32), String)> = None;
    for (&(a, b), &n) in &edges {
        let m = edges.get(&(b, a)).copied().unwrap_or(0);
        let reason = if n > 1 && m == 0 {
            Some(format!(
                "edge ({a}, {b}) is traversed {n} times in the same direction: neighbouring faces are inconsistently oriented"
            ))
        } else if n + m == 1 {
            Some(format!(
                "edge ({a}, {b}) belongs to only one face (the mesh has a hole)"
            ))
        } else if n + m > 2 {
            Some(format!(
                "edge ({}, {}) is shared by {} faces (non-manifold)",
                a.min(b),
                a.max(b),
                n + m
            ))
        } else if n != 1 {
            Some(format!(
                "edge ({a}, {b}) is traversed twice in the same direction: neighbouring faces are inconsistently oriented"
            ))
        } else {
            None
        };
        if let Some(r) = reason {
            let key = (a.min(b), a.max(b));
            if bad.as_ref().is_none_or(|(k, _)| key < *k) {
                bad = Some((key, r));
            }
        }
    }
    if let Some((_, reason)) = bad {
        return Err(Error::NotWatertight { reason });
    }
    Ok(())
}

/// The orientation part of [`check_watertight`]: a positive enclosed volume.
fn check_volume(mesh: &TriangleMesh) -> Result<()> {
    let volume = mesh.signed_volume();
    if volume.is_nan() || volume <= 0.0 {
        return Err(Error::NotWatertight {
            reason: format!(
                "faces are oriented inward (enclosed signed volume {volume:e}); flip them with `TriangleMesh::flipped`, or build it with `WatertightMesh::new_outward`"
            ),
        });
    }
    Ok(())
}
