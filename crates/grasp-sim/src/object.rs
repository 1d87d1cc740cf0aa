//! Objects as unions of convex parts: parry's V-HACD on a triangle mesh with bounded
//! parameters ([`DecompositionConfig`]), checked ([`decompose`]), and cached per mesh
//! ([`DecompositionCache`]) so that many trials on one object decompose it once.

use std::collections::HashMap;
use std::sync::Arc;

use nalgebra::Point3;
use parry3d_f64::shape::ConvexPolyhedron;
use parry3d_f64::transformation::vhacd::{VHACD, VHACDParameters};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Largest V-HACD voxel resolution accepted (voxels along the longest side).
pub const MAX_RESOLUTION: u32 = 128;
/// Largest number of convex parts accepted.
pub const MAX_CONVEX_HULLS: u32 = 64;
/// Largest mesh accepted for decomposition, in triangles.
pub const MAX_TRIANGLES: usize = 200_000;
/// Smallest extent of a mesh along each axis, m: flatter meshes have no volume to simulate.
pub const MIN_EXTENT_M: f64 = 1e-4;

/// Parameters of the convex decomposition (a bounded subset of parry's `VHACDParameters`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DecompositionConfig {
    /// Voxels along the mesh's longest side (8 to [`MAX_RESOLUTION`]).
    pub resolution: u32,
    /// Largest number of convex parts (1 to [`MAX_CONVEX_HULLS`]).
    pub max_convex_hulls: u32,
    /// Concavity below which a part is not split further, as a fraction of the mesh's size
    /// (0 to 1).
    pub concavity: f64,
}

impl Default for DecompositionConfig {
    /// Resolution 64, at most 24 parts, concavity 0.01 (V-HACD's default).
    fn default() -> Self {
        DecompositionConfig {
            resolution: 64,
            max_convex_hulls: 24,
            concavity: 0.01,
        }
    }
}

impl DecompositionConfig {
    fn check(&self) -> Result<()> {
        if !(8..=MAX_RESOLUTION).contains(&self.resolution) {
            return Err(Error::BadConfig {
                what: "decomposition resolution",
                value: self.resolution.to_string(),
                allowed: "8 to 128",
            });
        }
        if !(1..=MAX_CONVEX_HULLS).contains(&self.max_convex_hulls) {
            return Err(Error::BadConfig {
                what: "decomposition max_convex_hulls",
                value: self.max_convex_hulls.to_string(),
                allowed: "1 to 64",
            });
        }
        if !(self.concavity.is_finite() && (0.0..=1.0).contains(&self.concavity)) {
            return Err(Error::BadConfig {
                what: "decomposition concavity",
                value: self.concavity.to_string(),
                allowed: "0 to 1",
            });
        }
        Ok(())
    }
}

/// One convex part of an object, in the object's (mesh) frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConvexPart {
    /// Hull vertices (m).
    pub vertices: Vec<Point3<f64>>,
    /// Hull triangles.
    pub faces: Vec<[u32; 3]>,
}

/// An object as the simulation sees it: convex parts in the mesh frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectShape {
    /// The convex parts.
    pub parts: Vec<ConvexPart>,
    /// Total volume of the parts, m³ (overlaps counted twice; V-HACD parts barely overlap).
    pub volume_m3: f64,
    /// Lowest z of the mesh, in the mesh frame (m).
    pub min_z_m: f64,
}

impl ObjectShape {
    /// The parts as parry convex polyhedra.
    pub(crate) fn polyhedra(&self) -> Vec<ConvexPolyhedron> {
        self.parts
            .iter()
            .filter_map(|p| {
                ConvexPolyhedron::from_convex_mesh(p.vertices.clone(), &p.faces)
                    .or_else(|| ConvexPolyhedron::from_convex_hull(&p.vertices))
            })
            .collect()
    }
}

/// Decomposes `mesh` (named `name` in errors) into at most `cfg.max_convex_hulls` convex parts.
///
/// Refused with [`Error::Decomposition`]: an empty mesh, more than [`MAX_TRIANGLES`] triangles,
/// a non-finite vertex, a face index out of range, a mesh thinner than [`MIN_EXTENT_M`] along
/// an axis, or one V-HACD turns into no convex part with volume.
pub fn decompose(
    mesh: &sdf_data::TriangleMesh,
    cfg: &DecompositionConfig,
    name: &str,
) -> Result<ObjectShape> {
    cfg.check()?;
    let fail = |reason: String| Error::Decomposition {
        name: name.to_string(),
        reason,
    };
    if mesh.vertices.is_empty() || mesh.faces.is_empty() {
        return Err(fail(format!(
            "{} vertices and {} faces",
            mesh.vertices.len(),
            mesh.faces.len()
        )));
    }
    if mesh.faces.len() > MAX_TRIANGLES {
        return Err(fail(format!(
            "{} triangles, over the limit of {MAX_TRIANGLES}",
            mesh.faces.len()
        )));
    }
    if let Some((i, v)) = mesh
        .vertices
        .iter()
        .enumerate()
        .find(|(_, v)| !v.coords.iter().all(|c| c.is_finite()))
    {
        return Err(fail(format!("vertex {i} is not finite: {v:?}")));
    }
    let n = mesh.vertices.len();
    if let Some((i, f)) = mesh
        .faces
        .iter()
        .enumerate()
        .find(|(_, f)| f.iter().any(|&k| k as usize >= n))
    {
        return Err(fail(format!("face {i} {f:?} refers past the {n} vertices")));
    }
    let (mut lo, mut hi) = (mesh.vertices[0].coords, mesh.vertices[0].coords);
    for v in &mesh.vertices {
        lo = lo.inf(&v.coords);
        hi = hi.sup(&v.coords);
    }
    let extent = hi - lo;
    if extent.min() < MIN_EXTENT_M {
        return Err(fail(format!(
            "extent {:.6} × {:.6} × {:.6} m is flat (under {MIN_EXTENT_M} m along an axis)",
            extent.x, extent.y, extent.z
        )));
    }
    let params = VHACDParameters {
        resolution: cfg.resolution,
        concavity: cfg.concavity,
        max_convex_hulls: cfg.max_convex_hulls,
        ..VHACDParameters::default()
    };
    let vhacd = VHACD::decompose(&params, &mesh.vertices, &mesh.faces, true);
    let hulls = vhacd.compute_exact_convex_hulls(&mesh.vertices, &mesh.faces);
    let mut parts = Vec::new();
    let mut volume = 0.0;
    for (vertices, faces) in hulls {
        let Some(poly) = ConvexPolyhedron::from_convex_mesh(vertices.clone(), &faces) else {
            continue;
        };
        use parry3d_f64::shape::Shape;
        let v = poly.mass_properties(1.0).mass();
        if !(v.is_finite() && v > 0.0) {
            continue;
        }
        volume += v;
        parts.push(ConvexPart { vertices, faces });
    }
    if parts.is_empty() {
        return Err(fail(
            "v-hacd produced no convex part with volume (is the mesh closed?)".to_string(),
        ));
    }
    Ok(ObjectShape {
        parts,
        volume_m3: volume,
        min_z_m: lo.z,
    })
}

/// Decompositions by mesh content: a mesh decomposed once is looked up afterwards (keyed by a
/// 64-bit FNV-1a hash of its vertex bits and faces, compared in full on a hit).
#[derive(Debug, Default)]
pub struct DecompositionCache {
    config: DecompositionConfig,
    entries: HashMap<u64, Vec<(sdf_data::TriangleMesh, Arc<ObjectShape>)>>,
}

impl DecompositionCache {
    /// An empty cache decomposing with `config`.
    pub fn new(config: DecompositionConfig) -> Self {
        DecompositionCache {
            config,
            entries: HashMap::new(),
        }
    }

    /// The decomposition of `mesh`, computed on first use (see [`decompose`]).
    pub fn get(&mut self, mesh: &sdf_data::TriangleMesh, name: &str) -> Result<Arc<ObjectShape>> {
        let key = mesh_hash(mesh);
        if let Some(hit) = self
            .entries
            .get(&key)
            .and_then(|v| v.iter().find(|(m, _)| m == mesh))
        {
            return Ok(hit.1.clone());
        }
        let shape = Arc::new(decompose(mesh, &self.config, name)?);
        self.entries
            .entry(key)
            .or_default()
            .push((mesh.clone(), shape.clone()));
        Ok(shape)
    }

    /// Number of meshes decomposed so far.
    pub fn len(&self) -> usize {
        self.entries.values().map(Vec::len).sum()
    }

    /// Whether nothing was decomposed yet.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

fn mesh_hash(mesh: &sdf_data::TriangleMesh) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |x: u64| {
        for b in x.to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    for v in &mesh.vertices {
        v.coords.iter().for_each(|c| eat(c.to_bits()));
    }
    for f in &mesh.faces {
        f.iter().for_each(|&k| eat(u64::from(k)));
    }
    h
}
