//! Training sets and test observations from `sdf-data`'s procedural objects: the three part
//! models of the official work (handle and rim on mugs, cuboid on boxes and cylinders).
//! The test views of held-out objects are the `experiments` crate's (`grasp::ViewProtocol`).

use nalgebra::{Isometry3, Point3, Translation3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sdf_data::{Category, PartKind, ProceduralObject};

use crate::dataset::{PartDataset, PartInstance, to_f32_points};
use crate::error::{Error, Result};

/// Which part model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Part {
    /// Mug handles (trained on mugs).
    Handle,
    /// Mug rims (trained on mugs).
    Rim,
    /// Sides of boxes and cylinders (the official cuboid set; no pose learning).
    Cuboid,
}

impl Part {
    /// All three.
    pub const ALL: [Part; 3] = [Part::Handle, Part::Rim, Part::Cuboid];

    /// Lower-case name (`handle`, `rim`, `cuboid`).
    pub fn name(self) -> &'static str {
        match self {
            Part::Handle => "handle",
            Part::Rim => "rim",
            Part::Cuboid => "cuboid",
        }
    }

    /// The part from its name.
    pub fn from_name(name: &str) -> Option<Part> {
        Part::ALL.into_iter().find(|p| p.name() == name)
    }

    /// `sdf-data`'s part kind.
    pub fn kind(self) -> PartKind {
        match self {
            Part::Handle => PartKind::Handle,
            Part::Rim => PartKind::Rim,
            Part::Cuboid => PartKind::Side,
        }
    }

    /// Whether instance poses are learned (the official cuboid model does not).
    pub fn learns_pose(self) -> bool {
        !matches!(self, Part::Cuboid)
    }

    /// Test categories: the training category first, then the other categories sharing the part.
    pub fn test_categories(self) -> [Category; 4] {
        match self {
            Part::Handle => [
                Category::Mug,
                Category::Kettle,
                Category::Pan,
                Category::Basket,
            ],
            Part::Rim => [Category::Mug, Category::Bowl, Category::Cup, Category::Pot],
            Part::Cuboid => [
                Category::Box,
                Category::Can,
                Category::Bottle,
                Category::Cylinder,
            ],
        }
    }
}

/// Sizes of the per-object sample pools.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoolConfig {
    /// Surface points per object (paper: 250 000).
    pub surface: usize,
    /// Near-surface SDF points per noise level (paper: 11 750 at each σ).
    pub near_per_sigma: usize,
    /// Noise levels, unit-sphere units (paper's fork: 0.5625 and 0.05625).
    pub sigmas: Vec<f64>,
    /// Uniform points in the unit ball (paper: 1 500).
    pub uniform: usize,
}

impl PoolConfig {
    /// The official mixture (spec §1.2, the mesh_to_sdf fork's ×225 noise).
    pub fn full() -> Self {
        crate::presets::PresetName::Full.preset().pools
    }

    /// One tenth of the points, same mixture.
    pub fn quick() -> Self {
        crate::presets::PresetName::Quick.preset().pools
    }

    /// Smallest.
    pub fn smoke() -> Self {
        crate::presets::PresetName::Smoke.preset().pools
    }
}

fn sd(source: sdf_data::Error) -> Error {
    Error::Geometry {
        context: "sampling a training object",
        source,
    }
}

/// The training objects of `part`: `n` mugs (handle, rim) or the official cuboid set
/// (boxes and cylinders, cycled to `n`), from `seed`.
pub fn training_objects(part: Part, n: usize, seed: u64) -> Vec<ProceduralObject> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    match part {
        Part::Handle | Part::Rim => (0..n)
            .map(|_| sdf_data::generate(Category::Mug, &mut rng))
            .collect(),
        Part::Cuboid => {
            let all = sdf_data::cuboid_training_set(8, 4, sdf_data::PRIMITIVE_UNIT_M);
            // Spread a subset over the whole range of sizes.
            (0..n)
                .map(|i| all[(i * all.len()) / n.max(1)].clone())
                .collect()
        }
    }
}

/// Surface and SDF samples of `obj` normalised to the unit sphere (bounding-box centre,
/// spec §1.3): `(surface, sdf points, sdf values, normalised_from_object)`.
fn normalised_samples(
    obj: &ProceduralObject,
    pools: &PoolConfig,
    rng: &mut ChaCha8Rng,
) -> Result<(
    Vec<Point3<f64>>,
    Vec<Point3<f64>>,
    Vec<f32>,
    nalgebra::Similarity3<f64>,
)> {
    let sim = sdf_data::unit_sphere_transform(&obj.mesh).map_err(sd)?;
    let scale = sim.scaling();
    let union = obj.sdf().map_err(sd)?;
    let surf = sdf_data::sample_surface(
        &obj.mesh,
        pools.surface * 5 / 4,
        sdf_data::SurfaceNormals::Face,
        rng,
    )
    .map_err(sd)?;
    // Drop points on faces buried inside another solid (the concatenated mesh is not the
    // boundary of the union).
    let d = union.signed_distances(&surf.points);
    let surface_n: Vec<Point3<f64>> = surf
        .points
        .iter()
        .zip(&d)
        .filter(|(_, d)| **d > -1e-6)
        .map(|(p, _)| sim * p)
        .take(pools.surface)
        .collect();
    let mut points_n = Vec::new();
    for &sigma in &pools.sigmas {
        points_n.extend(
            sdf_data::sample_near_surface(&surface_n, pools.near_per_sigma, sigma, rng)
                .map_err(sd)?,
        );
    }
    points_n.extend(sdf_data::sample_ball(pools.uniform, 1.0, rng));
    let inv = sim.inverse();
    let points_obj: Vec<Point3<f64>> = points_n.iter().map(|p| inv * p).collect();
    let sdf: Vec<f32> = union
        .signed_distances(&points_obj)
        .iter()
        .map(|d| (d * scale) as f32)
        .collect();
    Ok((surface_n, points_n, sdf, sim))
}

fn instance_in_frame(
    surface_n: &[Point3<f64>],
    points_n: &[Point3<f64>],
    sdf: Vec<f32>,
    frame_from_normalised: &Isometry3<f64>,
) -> PartInstance {
    let map = |v: &[Point3<f64>]| -> Vec<Point3<f64>> {
        v.iter().map(|p| frame_from_normalised * p).collect()
    };
    PartInstance {
        surface: to_f32_points(&map(surface_n)),
        sdf_points: to_f32_points(&map(points_n)),
        sdf_values: sdf,
    }
}

/// One training instance: the object normalised to the unit sphere (bounding-box centre,
/// spec §1.3), then expressed in its part frame (the demonstrated grasp frame).
pub fn part_instance(
    obj: &ProceduralObject,
    kind: PartKind,
    pools: &PoolConfig,
    rng: &mut ChaCha8Rng,
) -> Result<PartInstance> {
    let object_from_part = obj.part(kind).ok_or_else(|| Error::NoSuchPart {
        category: obj.category.name(),
        part: kind.name(),
    })?;
    let (surface_n, points_n, sdf, sim) = normalised_samples(obj, pools, rng)?;
    // Part frame in normalised coordinates: same rotation, origin mapped by the similarity.
    let origin = sim * Point3::from(object_from_part.translation.vector);
    let normalised_from_part =
        Isometry3::from_parts(Translation3::from(origin.coords), object_from_part.rotation);
    Ok(instance_in_frame(
        &surface_n,
        &points_n,
        sdf,
        &normalised_from_part.inverse(),
    ))
}

/// A whole-object instance for the self-alignment experiment: the normalised object moved by
/// `perturbed_from_normalised`; also returns clean normalised surface samples for the Chamfer
/// distance.
pub fn perturbed_object_instance(
    obj: &ProceduralObject,
    perturbed_from_normalised: &Isometry3<f64>,
    pools: &PoolConfig,
    rng: &mut ChaCha8Rng,
) -> Result<(PartInstance, Vec<Point3<f64>>)> {
    let (surface_n, points_n, sdf, _) = normalised_samples(obj, pools, rng)?;
    let (clean, _, _, _) = normalised_samples(
        obj,
        &PoolConfig {
            near_per_sigma: 1,
            uniform: 1,
            ..pools.clone()
        },
        rng,
    )?;
    Ok((
        instance_in_frame(&surface_n, &points_n, sdf, perturbed_from_normalised),
        clean,
    ))
}

/// The dataset of `part` from `objects`.
pub fn part_dataset(
    part: Part,
    objects: &[ProceduralObject],
    pools: &PoolConfig,
    seed: u64,
) -> Result<PartDataset> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let instances = objects
        .iter()
        .map(|o| part_instance(o, part.kind(), pools, &mut rng))
        .collect::<Result<Vec<_>>>()?;
    PartDataset::new(instances)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn handle_instance_is_centred_on_the_handle() {
        // Independent truth: the part frame's origin lies on the handle's centre line, so the
        // nearest surface point is about one tube radius away (a few mm → < 0.1 unit-sphere
        // units), and the exact SDF at the origin is negative (inside the tube).
        let objs = training_objects(Part::Handle, 1, 3);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let inst =
            part_instance(&objs[0], PartKind::Handle, &PoolConfig::smoke(), &mut rng).unwrap();
        let nearest = inst
            .surface
            .iter()
            .map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt())
            .fold(f32::MAX, f32::min);
        assert!(
            nearest > 0.005 && nearest < 0.1,
            "nearest surface point at {nearest}"
        );
        // SDF samples carry the sign: points nearest the origin are inside.
        let (k, _) = inst
            .sdf_points
            .iter()
            .enumerate()
            .map(|(k, p)| (k, p[0] * p[0] + p[1] * p[1] + p[2] * p[2]))
            .fold((0, f32::MAX), |a, b| if b.1 < a.1 { b } else { a });
        assert!(inst.sdf_values[k] < 0.0);
        assert!(PartDataset::new(vec![inst]).is_ok());
    }
}
