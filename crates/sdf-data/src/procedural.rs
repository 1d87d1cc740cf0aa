//! Procedural object categories with ground-truth part frames known by construction.
//!
//! [`generate`] draws one object of a [`Category`] from seeded parameter ranges and returns a
//! [`ProceduralObject`]: a mesh, the part frames (`object_from_part`) of the grasp parts it
//! carries ([`PartKind`]), and the parameters that built it (serde, for the metadata files).
//!
//! # Units and frames
//!
//! Metres, at realistic sizes (a mug is 7.4–10 cm across).
//! The object frame has its origin at the centre of the object's base, on the supporting plane
//! (`z = 0`), with `+z` up; a handle, when there is one, lies in the `xz` plane on the `+x` side.
//!
//! Part frames follow the official grasp convention (method spec §5): the gripper approaches
//! along the frame's `+x` axis and its fingers close along the frame's `z` axis
//! (`y = z × x`):
//!
//! - [`PartKind::Handle`]: origin on the handle's centre line at its point farthest from the
//!   body (mugs, kettles, pans: the middle of the outer bar; baskets: the top of the arch);
//!   `x` points from there towards the body, `z = +y` of the object (the normal of the
//!   handle's plane, the direction across the handle's thickness).
//!   For mugs this is the official frame (`R = diag(−1, 1, −1)` in the y-up ShapeNet mug frame).
//! - [`PartKind::Rim`]: origin on the rim's top (the peak of its rounded cap) on the `−x` side,
//!   opposite the handle (baskets: on the `−y` side, away from the arch); `x` points down along the wall (`−z` for a vertical wall),
//!   `z` is the wall's inward normal (`+x` of the object for a vertical wall), as the
//!   official rim frame.
//! - [`PartKind::Side`] (the official "cuboid" part): origin on the side surface on the `−x`
//!   side at the middle of the straight part of the body; `x = +x` (towards the axis),
//!   `y = +z` (along the axis, as the official primitives lie with their axis on the frame's `y`),
//!   `z = −y` of the object.
//!
//! # Meshes: closed solids, and how unions of them carry a sign
//!
//! Every object is a union of closed, consistently oriented solids (counter-clockwise faces
//! seen from outside, positive signed volume; every edge shared by exactly two faces, once in
//! each direction): a body of revolution (the container walls, rim and bottom are one closed
//! surface), plus tubes (handles, a spout) whose capped ends are buried inside the body.
//! [`ProceduralObject::solids`] lists them; [`ProceduralObject::mesh`] is their concatenation
//! (vertices not merged), which passes an edge-manifold watertightness check but is *not* the
//! boundary of the union where solids overlap.
//! For signed distance, use [`ProceduralObject::sdf`] ([`UnionSdf`]): `min` over the solids'
//! own exact signed distances, exact outside the object, the right sign everywhere, and inside
//! only a lower bound of the depth next to a surface buried in another solid (a handle's root).
//! On the concatenated mesh, a generalised-winding-number sign (inside where the winding
//! number is ≥ ½; it is 2 inside an overlap) is also right everywhere, and the unsigned
//! distance is exact outside (a buried face is never the nearest one to an outside point); a
//! pseudo-normal sign on the concatenated mesh is wrong inside an overlap, so use one of the
//! two rules above.

mod build;

use std::f64::consts::PI;

use nalgebra::{Isometry3, Point3, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::mesh::TriangleMesh;
use crate::sdf::MeshSdf;
use crate::watertight::WatertightMesh;
use build::{Rz, arc, concat, cuboid, extend_path, frame, lathe, open_container, segment, tube};

/// Angular steps of the bodies of revolution (chord error 0.12 % of the radius).
const SEGMENTS: usize = 64;
/// Cross-section vertices of the tubes (handles, spouts).
const TUBE_AROUND: usize = 20;
/// Largest spacing of tube path points, metres.
const TUBE_STEP: f64 = 0.002;

/// Metres per unit of the official cuboid primitives (radius 0.05–0.4, height 0.25–1 in the
/// official notebook's units): 0.1, so the primitives are 5–40 mm in radius and 25–100 mm high,
/// graspable by a Panda hand.
pub const PRIMITIVE_UNIT_M: f64 = 0.1;

/// A kind of grasp part; each has one part model in grasp transfer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PartKind {
    /// A handle loop or arch, grasped across its thickness.
    Handle,
    /// The rim of an open container, grasped from above across the wall.
    Rim,
    /// The side of a box or a cylinder (the official "cuboid" part).
    Side,
}

impl PartKind {
    /// All part kinds.
    pub const ALL: [PartKind; 3] = [PartKind::Handle, PartKind::Rim, PartKind::Side];

    /// Lower-case name (`handle`, `rim`, `side`).
    pub fn name(self) -> &'static str {
        match self {
            PartKind::Handle => "handle",
            PartKind::Rim => "rim",
            PartKind::Side => "side",
        }
    }
}

/// A procedural object category.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Category {
    /// Mugs: handle and rim ([`MugParams`]).
    Mug,
    /// Kettles: closed body with a lid knob, a spout and a side handle ([`KettleParams`]).
    Kettle,
    /// Pans: shallow open container with a long loop side handle ([`PanParams`]); rim too.
    Pan,
    /// Baskets: tapered open container with an arched handle over the top ([`BasketParams`]); rim too.
    Basket,
    /// Bowls: open container with a curved wall ([`BowlParams`]).
    Bowl,
    /// Cups without a handle: tapered open container ([`CupParams`]).
    Cup,
    /// Pots: wide open container with a flared lip ([`PotParams`]).
    Pot,
    /// Boxes: the official cuboid primitives' ranges ([`BoxParams`]).
    Box,
    /// Solid cylinders: the official cylinder primitives' ranges ([`CylinderParams`]).
    Cylinder,
    /// Cans: cylinders with chamfered ends ([`CanParams`]).
    Can,
    /// Bottles: body, shoulder, neck and cap ([`BottleParams`]).
    Bottle,
}

impl Category {
    /// All categories.
    pub const ALL: [Category; 11] = [
        Category::Mug,
        Category::Kettle,
        Category::Pan,
        Category::Basket,
        Category::Bowl,
        Category::Cup,
        Category::Pot,
        Category::Box,
        Category::Cylinder,
        Category::Can,
        Category::Bottle,
    ];

    /// Lower-case name (`mug`, `kettle`, …), as in file names and serde.
    pub fn name(self) -> &'static str {
        match self {
            Category::Mug => "mug",
            Category::Kettle => "kettle",
            Category::Pan => "pan",
            Category::Basket => "basket",
            Category::Bowl => "bowl",
            Category::Cup => "cup",
            Category::Pot => "pot",
            Category::Box => "box",
            Category::Cylinder => "cylinder",
            Category::Can => "can",
            Category::Bottle => "bottle",
        }
    }

    /// The category named `name` (as [`Category::name`]), if any.
    pub fn from_name(name: &str) -> Option<Category> {
        Category::ALL.into_iter().find(|c| c.name() == name)
    }

    /// The part kinds every object of this category carries, in [`ProceduralObject::parts`] order.
    pub fn parts(self) -> &'static [PartKind] {
        match self {
            Category::Mug | Category::Pan | Category::Basket => &[PartKind::Handle, PartKind::Rim],
            Category::Kettle => &[PartKind::Handle],
            Category::Bowl | Category::Cup | Category::Pot => &[PartKind::Rim],
            Category::Box | Category::Cylinder | Category::Can | Category::Bottle => {
                &[PartKind::Side]
            }
        }
    }
}

/// One generated object: its solids, their union's mesh, its part frames and its parameters.
#[derive(Clone, Debug)]
pub struct ProceduralObject {
    /// The category it was drawn from.
    pub category: Category,
    /// All solids concatenated (see the module docs for what the union means for signs).
    pub mesh: TriangleMesh,
    /// The closed solids whose union is the object: the body first, then tubes.
    pub solids: Vec<TriangleMesh>,
    /// Ground-truth part frames, `object_from_part`, in [`Category::parts`] order.
    pub parts: Vec<(PartKind, Isometry3<f64>)>,
    /// The parameters that built it.
    pub params: Params,
}

impl ProceduralObject {
    /// The frame `object_from_part` of the first part of kind `kind`, if the object has one.
    pub fn part(&self, kind: PartKind) -> Option<Isometry3<f64>> {
        self.parts.iter().find(|(k, _)| *k == kind).map(|(_, f)| *f)
    }

    fn new(
        category: Category,
        solids: Vec<TriangleMesh>,
        parts: Vec<(PartKind, Isometry3<f64>)>,
        params: Params,
    ) -> Self {
        ProceduralObject {
            category,
            mesh: concat(&solids),
            solids,
            parts,
            params,
        }
    }
}

impl ProceduralObject {
    /// The union's signed distance ([`UnionSdf`]), the right one for SDF samples of this object.
    pub fn sdf(&self) -> Result<UnionSdf> {
        UnionSdf::new(&self.solids)
    }
}

/// Signed distance to a union of closed solids: the minimum of the solids' exact signed
/// distances (pseudo-normal sign on each closed solid).
///
/// Exact outside the union; inside, the sign is right everywhere and the depth is exact except
/// next to a surface buried in another solid (a handle's root), where it is a lower bound.
#[derive(Clone, Debug)]
pub struct UnionSdf {
    solids: Vec<MeshSdf>,
}

impl UnionSdf {
    /// Checks each solid ([`WatertightMesh::new`]) and prepares it for queries.
    pub fn new(solids: &[TriangleMesh]) -> Result<Self> {
        let solids = solids
            .iter()
            .map(|s| Ok(MeshSdf::new(&WatertightMesh::new(s.clone())?)))
            .collect::<Result<Vec<_>>>()?;
        Ok(UnionSdf { solids })
    }

    /// Signed distances at `points` (same frame and units as the solids), negative inside.
    pub fn signed_distances(&self, points: &[Point3<f64>]) -> Vec<f64> {
        let mut out = vec![f64::INFINITY; points.len()];
        for s in &self.solids {
            for (o, d) in out.iter_mut().zip(s.signed_distances(points)) {
                *o = o.min(d);
            }
        }
        out
    }
}

/// The parameters of one object, tagged by category (serde: `{"category": "mug", ...}`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "category", rename_all = "snake_case")]
pub enum Params {
    /// A mug.
    Mug(MugParams),
    /// A kettle.
    Kettle(KettleParams),
    /// A pan.
    Pan(PanParams),
    /// A basket.
    Basket(BasketParams),
    /// A bowl.
    Bowl(BowlParams),
    /// A cup.
    Cup(CupParams),
    /// A pot.
    Pot(PotParams),
    /// A box.
    Box(BoxParams),
    /// A cylinder.
    Cylinder(CylinderParams),
    /// A can.
    Can(CanParams),
    /// A bottle.
    Bottle(BottleParams),
}

impl Params {
    /// Draws the parameters of one object of `category` from its documented ranges.
    pub fn sample<R: Rng + ?Sized>(category: Category, rng: &mut R) -> Params {
        match category {
            Category::Mug => Params::Mug(MugParams::sample(rng)),
            Category::Kettle => Params::Kettle(KettleParams::sample(rng)),
            Category::Pan => Params::Pan(PanParams::sample(rng)),
            Category::Basket => Params::Basket(BasketParams::sample(rng)),
            Category::Bowl => Params::Bowl(BowlParams::sample(rng)),
            Category::Cup => Params::Cup(CupParams::sample(rng)),
            Category::Pot => Params::Pot(PotParams::sample(rng)),
            Category::Box => Params::Box(BoxParams::sample(rng)),
            Category::Cylinder => Params::Cylinder(CylinderParams::sample(rng)),
            Category::Can => Params::Can(CanParams::sample(rng)),
            Category::Bottle => Params::Bottle(BottleParams::sample(rng)),
        }
    }

    /// Builds the object these parameters describe.
    pub fn build(&self) -> ProceduralObject {
        match self {
            Params::Mug(p) => p.build(),
            Params::Kettle(p) => p.build(),
            Params::Pan(p) => p.build(),
            Params::Basket(p) => p.build(),
            Params::Bowl(p) => p.build(),
            Params::Cup(p) => p.build(),
            Params::Pot(p) => p.build(),
            Params::Box(p) => p.build(),
            Params::Cylinder(p) => p.build(),
            Params::Can(p) => p.build(),
            Params::Bottle(p) => p.build(),
        }
    }
}

/// Draws one object of `category` (parameters from the ranges documented on its `*Params`
/// struct) and builds it. The principal function of this module.
pub fn generate<R: Rng + ?Sized>(category: Category, rng: &mut R) -> ProceduralObject {
    Params::sample(category, rng).build()
}

fn uniform<R: Rng + ?Sized>(rng: &mut R, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// A rounded rectangle's corner radius: `lo`–`hi` × `limit`, but at least 1.25 × the tube's
/// in-plane half width (so the tube does not fold inside the corner) and at most `limit`.
fn corner<R: Rng + ?Sized>(rng: &mut R, lo: f64, hi: f64, limit: f64, half_width: f64) -> f64 {
    (uniform(rng, lo, hi) * limit)
        .max(1.25 * half_width)
        .min(limit)
}

// ---------------------------------------------------------------------------------------------
// Handles.

/// The shape of a handle loop's centre line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HandleShape {
    /// A half circle (a torus section) of diameter `top − bottom`; `reach` is its radius.
    TorusSection,
    /// A rounded rectangle: out from the body at `top`, down at `reach`, back at `bottom`,
    /// corners of radius `corner_radius`.
    RoundedRectangle,
}

/// A side handle: a tube along a loop in the object's `xz` plane on the `+x` side.
///
/// The loop leaves the body horizontally at height `top`, reaches `reach` beyond the body's
/// surface and comes back horizontally at height `bottom`; straight stubs continue each end
/// `embed` into the body, where the capped tube ends are buried.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HandleParams {
    /// Centre-line shape.
    pub shape: HandleShape,
    /// Height of the upper attachment's centre line, m.
    pub top: f64,
    /// Height of the lower attachment's centre line, m.
    pub bottom: f64,
    /// Distance of the loop's outermost centre-line point beyond the body surface, m.
    pub reach: f64,
    /// Corner radius of a rounded rectangle, m (unused for a torus section).
    pub corner_radius: f64,
    /// Cross-section semi-axis in the handle's plane, m.
    pub half_width: f64,
    /// Cross-section semi-axis across the handle's plane (along the object's `y`), m.
    pub half_depth: f64,
}

/// The handle tube and its frame. The body surface is at `x_top` / `x_bottom` at the two
/// attachment heights; the loop starts at `x0 = max(x_top, x_bottom)`.
fn side_handle(
    h: &HandleParams,
    x_top: f64,
    x_bottom: f64,
    embed: f64,
) -> (TriangleMesh, Isometry3<f64>) {
    let x0 = x_top.max(x_bottom);
    let span = h.top - h.bottom;
    let mut path: Vec<(f64, f64)> = Vec::new();
    extend_path(
        &mut path,
        &segment((x_top - embed, h.top), (x0, h.top), TUBE_STEP),
    );
    let x_out = match h.shape {
        HandleShape::TorusSection => {
            let r = span / 2.0;
            let n = ((PI * r / TUBE_STEP).ceil() as usize).max(8);
            extend_path(&mut path, &arc((x0, h.top - r), r, PI / 2.0, -PI / 2.0, n));
            x0 + r
        }
        HandleShape::RoundedRectangle => {
            let rc = h.corner_radius;
            let xo = x0 + h.reach;
            let n = ((PI / 2.0 * rc / TUBE_STEP).ceil() as usize).max(4);
            extend_path(
                &mut path,
                &segment((x0, h.top), (xo - rc, h.top), TUBE_STEP),
            );
            extend_path(&mut path, &arc((xo - rc, h.top - rc), rc, PI / 2.0, 0.0, n));
            extend_path(
                &mut path,
                &segment((xo, h.top - rc), (xo, h.bottom + rc), TUBE_STEP),
            );
            extend_path(
                &mut path,
                &arc((xo - rc, h.bottom + rc), rc, 0.0, -PI / 2.0, n),
            );
            extend_path(
                &mut path,
                &segment((xo - rc, h.bottom), (x0, h.bottom), TUBE_STEP),
            );
            xo
        }
    };
    extend_path(
        &mut path,
        &segment((x0, h.bottom), (x_bottom - embed, h.bottom), TUBE_STEP),
    );
    let pts: Vec<Point3<f64>> = path.iter().map(|&(x, z)| Point3::new(x, 0.0, z)).collect();
    let n = pts.len();
    let mesh = tube(
        &pts,
        &Vector3::y(),
        &vec![h.half_width; n],
        &vec![h.half_depth; n],
        TUBE_AROUND,
    );
    let origin = Point3::new(x_out, 0.0, (h.top + h.bottom) / 2.0);
    (mesh, frame(origin, -Vector3::x(), Vector3::y()))
}

/// The rim frame at the rim peak `(r, z)` with the wall's upward tangent `tau`, placed on the `−x` side.
fn rim_frame(peak: Rz, tau: Rz) -> Isometry3<f64> {
    rim_frame_at(peak, tau, PI)
}

/// The rim frame at azimuth `az` (rad, from `+x` towards `+y`).
fn rim_frame_at(peak: Rz, tau: Rz, az: f64) -> Isometry3<f64> {
    let (c, s) = (az.cos(), az.sin());
    let origin = Point3::new(peak.0 * c, peak.0 * s, peak.1);
    let x = Vector3::new(-tau.0 * c, -tau.0 * s, -tau.1); // −τ: down the wall
    // The inward normal −n, with n = (τz, −τr) the outward normal in the (r, z) plane.
    let inward_normal = Vector3::new(-tau.1 * c, -tau.1 * s, tau.0);
    frame(origin, x, inward_normal)
}

/// The side frame on the `−x` side at radius `r` and height `z`.
fn side_frame(r: f64, z: f64) -> Isometry3<f64> {
    frame(Point3::new(-r, 0.0, z), Vector3::x(), -Vector3::y())
}

// ---------------------------------------------------------------------------------------------
// Mugs.

/// A mug: a cylindrical shell with a bottom and a rounded rim, and a side handle.
///
/// Ranges drawn by [`MugParams::sample`] (uniform unless noted):
/// `radius` 0.037–0.050 m, `height` 0.080–0.115 m, `wall` 0.003–0.006 m,
/// `bottom` = `wall` × 1.3–2.5; handle shape torus section or rounded rectangle (½ each),
/// `top` = `height` − 0.012–0.025 m, `top − bottom` 0.045–0.070 m (and `bottom` ≥ 0.012 m),
/// `reach` = (`top − bottom`)/2 for a torus section, 0.018–0.032 m for a rounded rectangle,
/// `corner_radius` 0.3–0.45 × min(`reach`, (`top − bottom`)/2) (at least 1.25 × `half_width`),
/// `half_width` 0.0035–0.006 m, `half_depth` = `half_width` × 1.0–1.6.
/// Parts: handle, rim.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MugParams {
    /// Outer radius of the wall, m.
    pub radius: f64,
    /// Height up to the rim's top, m.
    pub height: f64,
    /// Wall thickness, m.
    pub wall: f64,
    /// Bottom thickness (height of the inner bottom), m.
    pub bottom: f64,
    /// The handle.
    pub handle: HandleParams,
}

impl MugParams {
    /// Draws mug parameters from the ranges in the struct docs.
    pub fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self {
        let radius = uniform(rng, 0.037, 0.050);
        let height = uniform(rng, 0.080, 0.115);
        let wall = uniform(rng, 0.003, 0.006);
        let bottom = wall * uniform(rng, 1.3, 2.5);
        let shape = if rng.random_bool(0.5) {
            HandleShape::TorusSection
        } else {
            HandleShape::RoundedRectangle
        };
        let top = height - uniform(rng, 0.012, 0.025);
        let h_bottom = (top - uniform(rng, 0.045, 0.070)).max(0.012);
        let span = top - h_bottom;
        let reach = match shape {
            HandleShape::TorusSection => span / 2.0,
            HandleShape::RoundedRectangle => uniform(rng, 0.018, 0.032),
        };
        let half_width = uniform(rng, 0.0035, 0.006);
        let corner_radius = corner(rng, 0.3, 0.45, reach.min(span / 2.0), half_width);
        let half_depth = half_width * uniform(rng, 1.0, 1.6);
        MugParams {
            radius,
            height,
            wall,
            bottom,
            handle: HandleParams {
                shape,
                top,
                bottom: h_bottom,
                reach,
                corner_radius,
                half_width,
                half_depth,
            },
        }
    }

    /// Builds the mug: body (outer wall, rim, inner wall, inner bottom as one closed surface) and handle.
    pub fn build(&self) -> ProceduralObject {
        let (r, t) = (self.radius, self.wall);
        let wall_top = self.height - t / 2.0;
        let (profile, peak, tau) = open_container(&[(r, 0.0), (r, wall_top)], t, self.bottom);
        let body = lathe(&profile, SEGMENTS);
        // Stubs end in the middle of the wall, so the caps are buried in it.
        let (handle, handle_frame) = side_handle(&self.handle, r, r, t / 2.0);
        ProceduralObject::new(
            Category::Mug,
            vec![body, handle],
            vec![
                (PartKind::Handle, handle_frame),
                (PartKind::Rim, rim_frame(peak, tau)),
            ],
            Params::Mug(*self),
        )
    }
}

// ---------------------------------------------------------------------------------------------
// Handle categories.

/// A kettle: a closed body of revolution (bulging wall, shoulder, lid, knob), a spout on the
/// `−x` side and a side handle on `+x`.
///
/// Ranges: `radius` (at the base) 0.065–0.095 m, `belly` = `radius` × 1.05–1.25 (largest
/// radius, at 35 % of the height), `shoulder` = `radius` × 0.55–0.8 (radius of the lid),
/// `height` (lid) 0.13–0.20 m, knob 0.012–0.02 m high;
/// handle rounded rectangle or torus section (½ each), `top` = `height` − 0.01–0.02 m,
/// `top − bottom` 0.07–0.11 m (and `bottom` ≥ 0.3 × `height`), `reach` (rounded rectangle) 0.03–0.05 m,
/// `corner_radius` 0.3–0.45 × min(`reach`, (`top − bottom`)/2) (at least 1.25 × `half_width`),
/// `half_width` 0.007–0.011 m, `half_depth` = `half_width` × 1.0–1.4;
/// spout at 40–55 % of the height, 0.05–0.09 m long beyond the body, rising at 35–55°.
/// Parts: handle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct KettleParams {
    /// Base radius, m.
    pub radius: f64,
    /// Largest radius of the bulging wall, m.
    pub belly: f64,
    /// Radius of the lid at the top of the shoulder, m.
    pub shoulder: f64,
    /// Height of the lid, m.
    pub height: f64,
    /// Height of the knob above the lid, m.
    pub knob: f64,
    /// Height of the spout's root on the axis side, m.
    pub spout_height: f64,
    /// Spout length beyond the body, m.
    pub spout_length: f64,
    /// Spout elevation angle, rad.
    pub spout_angle: f64,
    /// The handle.
    pub handle: HandleParams,
}

impl KettleParams {
    /// Draws kettle parameters from the ranges in the struct docs.
    pub fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self {
        let radius = uniform(rng, 0.065, 0.095);
        let height = uniform(rng, 0.13, 0.20);
        let shape = if rng.random_bool(0.5) {
            HandleShape::TorusSection
        } else {
            HandleShape::RoundedRectangle
        };
        let top = height - uniform(rng, 0.01, 0.02);
        let bottom = (top - uniform(rng, 0.07, 0.11)).max(0.3 * height);
        let span = top - bottom;
        let reach = match shape {
            HandleShape::TorusSection => span / 2.0,
            HandleShape::RoundedRectangle => uniform(rng, 0.03, 0.05),
        };
        let half_width = uniform(rng, 0.007, 0.011);
        KettleParams {
            radius,
            belly: radius * uniform(rng, 1.05, 1.25),
            shoulder: radius * uniform(rng, 0.55, 0.8),
            height,
            knob: uniform(rng, 0.012, 0.02),
            spout_height: height * uniform(rng, 0.40, 0.55),
            spout_length: uniform(rng, 0.05, 0.09),
            spout_angle: uniform(rng, 35f64.to_radians(), 55f64.to_radians()),
            handle: HandleParams {
                shape,
                top,
                bottom,
                reach,
                corner_radius: corner(rng, 0.3, 0.45, reach.min(span / 2.0), half_width),
                half_width,
                half_depth: half_width * uniform(rng, 1.0, 1.4),
            },
        }
    }

    /// The body radius at height `z` (0 ≤ z ≤ `height`).
    fn radius_at(&self, z: f64) -> f64 {
        let zb = 0.35 * self.height;
        if z <= zb {
            let s = z / zb;
            self.radius + (self.belly - self.radius) * (s * PI / 2.0).sin()
        } else {
            let s = (z - zb) / (self.height - zb);
            self.shoulder + (self.belly - self.shoulder) * (s * PI / 2.0).cos()
        }
    }

    /// Builds the kettle.
    pub fn build(&self) -> ProceduralObject {
        let mut profile = vec![(0.0, 0.0)];
        let n = 24;
        for i in 0..=n {
            let z = self.height * i as f64 / n as f64;
            profile.push((self.radius_at(z), z));
        }
        let knob_r = 0.35 * self.shoulder;
        profile.push((knob_r, self.height));
        profile.push((knob_r * 0.6, self.height + self.knob * 0.6));
        profile.push((knob_r, self.height + self.knob));
        profile.push((0.0, self.height + self.knob));
        let body = lathe(&profile, SEGMENTS);
        let h = &self.handle;
        let embed = 2.0 * h.half_width.max(h.half_depth);
        let (handle, handle_frame) =
            side_handle(h, self.radius_at(h.top), self.radius_at(h.bottom), embed);
        // Spout: a tapered tube on −x, its root buried 60 % of the way to the axis.
        let r_root = self.radius_at(self.spout_height);
        let dir = Vector3::new(-self.spout_angle.cos(), 0.0, self.spout_angle.sin());
        let start = Point3::new(-0.4 * r_root, 0.0, self.spout_height);
        let length = 0.6 * r_root / self.spout_angle.cos() + self.spout_length;
        let steps = ((length / 0.004).ceil() as usize).max(4);
        let pts: Vec<Point3<f64>> = (0..=steps)
            .map(|i| start + dir * (length * i as f64 / steps as f64))
            .collect();
        let radii: Vec<f64> = (0..=steps)
            .map(|i| 0.016 + (0.007 - 0.016) * i as f64 / steps as f64)
            .collect();
        let spout = tube(&pts, &Vector3::y(), &radii, &radii, TUBE_AROUND);
        ProceduralObject::new(
            Category::Kettle,
            vec![body, handle, spout],
            vec![(PartKind::Handle, handle_frame)],
            Params::Kettle(*self),
        )
    }
}

/// A pan: a shallow, wide open container with a long, flat loop handle on `+x`.
///
/// Ranges: `radius` 0.08–0.12 m, `height` 0.045–0.07 m, `wall` 0.003–0.005 m,
/// `bottom` = `wall` × 1.3–2; handle a rounded rectangle, `top` = `height` − 0.008–0.012 m,
/// `top − bottom` 0.02–0.03 m, `reach` 0.06–0.10 m, `corner_radius` 0.35–0.45 × (`top − bottom`)/2 (at least 1.25 × `half_width`),
/// `half_width` 0.004–0.006 m, `half_depth` = `half_width` × 1.0–1.5.
/// Parts: handle, rim.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PanParams {
    /// Outer radius, m.
    pub radius: f64,
    /// Height up to the rim's top, m.
    pub height: f64,
    /// Wall thickness, m.
    pub wall: f64,
    /// Bottom thickness, m.
    pub bottom: f64,
    /// The handle.
    pub handle: HandleParams,
}

impl PanParams {
    /// Draws pan parameters from the ranges in the struct docs.
    pub fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self {
        let height = uniform(rng, 0.045, 0.07);
        let wall = uniform(rng, 0.003, 0.005);
        let top = height - uniform(rng, 0.008, 0.012);
        let span = uniform(rng, 0.02, 0.03);
        let half_width = uniform(rng, 0.004, 0.006);
        PanParams {
            radius: uniform(rng, 0.08, 0.12),
            height,
            wall,
            bottom: wall * uniform(rng, 1.3, 2.0),
            handle: HandleParams {
                shape: HandleShape::RoundedRectangle,
                top,
                bottom: top - span,
                reach: uniform(rng, 0.06, 0.10),
                corner_radius: corner(rng, 0.35, 0.45, span / 2.0, half_width),
                half_width,
                half_depth: half_width * uniform(rng, 1.0, 1.5),
            },
        }
    }

    /// Builds the pan.
    pub fn build(&self) -> ProceduralObject {
        let (r, t) = (self.radius, self.wall);
        let (profile, peak, tau) =
            open_container(&[(r, 0.0), (r, self.height - t / 2.0)], t, self.bottom);
        let body = lathe(&profile, SEGMENTS);
        let (handle, handle_frame) = side_handle(&self.handle, r, r, t / 2.0);
        ProceduralObject::new(
            Category::Pan,
            vec![body, handle],
            vec![
                (PartKind::Handle, handle_frame),
                (PartKind::Rim, rim_frame(peak, tau)),
            ],
            Params::Pan(*self),
        )
    }
}

/// A basket: a tapered open container with a thick wall and an arched handle spanning the
/// top in the `xz` plane.
///
/// Ranges: `radius` (base) 0.08–0.12 m, `top_radius` = `radius` + 0–0.15 × `height`,
/// `height` 0.08–0.14 m, `wall` 0.006–0.010 m, `bottom` = `wall` × 1.2–1.8,
/// `arch` (height of the arch's centre line above the rim) 0.08–0.16 m,
/// `half_width` and `half_depth` 0.3–0.42 × `wall`.
/// The arch is a half ellipse from the middle of the wall top on `+x` to the one on `−x`;
/// its ends continue 0.012 m down the middle of the wall.
/// Parts: handle (top of the arch, approach downwards), rim (on `−y`, mid-wall on the flat top).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BasketParams {
    /// Base radius (outer), m.
    pub radius: f64,
    /// Outer radius at the wall top, m.
    pub top_radius: f64,
    /// Height of the flat wall top, m.
    pub height: f64,
    /// Wall thickness (horizontal), m.
    pub wall: f64,
    /// Bottom thickness, m.
    pub bottom: f64,
    /// Height of the arch's centre line above the wall top, m.
    pub arch: f64,
    /// Tube semi-axis in the arch's plane, m.
    pub half_width: f64,
    /// Tube semi-axis across the arch's plane, m.
    pub half_depth: f64,
}

impl BasketParams {
    /// Draws basket parameters from the ranges in the struct docs.
    pub fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self {
        let radius = uniform(rng, 0.08, 0.12);
        let height = uniform(rng, 0.08, 0.14);
        let wall = uniform(rng, 0.006, 0.010);
        BasketParams {
            radius,
            top_radius: radius + uniform(rng, 0.0, 0.15) * height,
            height,
            wall,
            bottom: wall * uniform(rng, 1.2, 1.8),
            arch: uniform(rng, 0.08, 0.16),
            half_width: wall * uniform(rng, 0.3, 0.42),
            half_depth: wall * uniform(rng, 0.3, 0.42),
        }
    }

    /// Builds the basket.
    pub fn build(&self) -> ProceduralObject {
        let (h, t) = (self.height, self.wall);
        let (rb, rt) = (self.radius, self.top_radius);
        // Flat-topped wall: outer wall, flat top, inner wall (horizontal offset t), inner bottom.
        let slope = (rt - rb) / h; // dr/dz of the wall
        let inner_at = |z: f64| rb + slope * z - t;
        let profile = vec![
            (0.0, 0.0),
            (rb, 0.0),
            (rt, h),
            (rt - t, h),
            (inner_at(self.bottom), self.bottom),
            (0.0, self.bottom),
        ];
        let body = lathe(&profile, SEGMENTS);
        // Arch: down the wall's mid-line, up over the top, down into the other side.
        let rm = rt - t / 2.0;
        let depth = 0.012;
        let stub_foot = (rm - slope * depth, h - depth);
        let mut path = Vec::new();
        extend_path(&mut path, &segment(stub_foot, (rm, h), TUBE_STEP));
        let n = 96;
        let ellipse: Vec<(f64, f64)> = (0..=n)
            .map(|i| {
                let a = PI * i as f64 / n as f64;
                (rm * a.cos(), h + self.arch * a.sin())
            })
            .collect();
        extend_path(&mut path, &ellipse);
        extend_path(
            &mut path,
            &segment((-rm, h), (-stub_foot.0, stub_foot.1), TUBE_STEP),
        );
        let pts: Vec<Point3<f64>> = path.iter().map(|&(x, z)| Point3::new(x, 0.0, z)).collect();
        let m = pts.len();
        let handle = tube(
            &pts,
            &Vector3::y(),
            &vec![self.half_width; m],
            &vec![self.half_depth; m],
            TUBE_AROUND,
        );
        let handle_frame = frame(
            Point3::new(0.0, 0.0, h + self.arch),
            -Vector3::z(),
            Vector3::y(),
        );
        // Rim frame on the flat top, mid-wall, on −y (the arch takes ±x); "down the wall" is
        // along the wall's slant.
        let tau_len = (slope * slope + 1.0).sqrt();
        let rim = rim_frame_at((rm, h), (slope / tau_len, 1.0 / tau_len), -PI / 2.0);
        ProceduralObject::new(
            Category::Basket,
            vec![body, handle],
            vec![(PartKind::Handle, handle_frame), (PartKind::Rim, rim)],
            Params::Basket(*self),
        )
    }
}

// ---------------------------------------------------------------------------------------------
// Rim categories.

/// A bowl: an open container whose outer wall curves from a flat foot to a vertical rim,
/// `r(u) = foot + (radius − foot) sin(uπ/2)`, `z(u) = (height − wall/2)(1 − cos(uπ/2))`, `u ∈ [0, 1]`.
///
/// Ranges: `radius` 0.06–0.10 m, `foot` = `radius` × 0.35–0.55, `height` 0.04–0.07 m,
/// `wall` 0.003–0.006 m, `bottom` = `wall` × 1.2–2.
/// Parts: rim.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BowlParams {
    /// Outer radius at the rim, m.
    pub radius: f64,
    /// Radius of the flat foot, m.
    pub foot: f64,
    /// Height up to the rim's top, m.
    pub height: f64,
    /// Wall thickness, m.
    pub wall: f64,
    /// Bottom thickness, m.
    pub bottom: f64,
}

impl BowlParams {
    /// Draws bowl parameters from the ranges in the struct docs.
    pub fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self {
        let radius = uniform(rng, 0.06, 0.10);
        let wall = uniform(rng, 0.003, 0.006);
        BowlParams {
            radius,
            foot: radius * uniform(rng, 0.35, 0.55),
            height: uniform(rng, 0.04, 0.07),
            wall,
            bottom: wall * uniform(rng, 1.2, 2.0),
        }
    }

    /// Builds the bowl.
    pub fn build(&self) -> ProceduralObject {
        let zt = self.height - self.wall / 2.0;
        let n = 24;
        let outer: Vec<Rz> = (0..=n)
            .map(|i| {
                let a = PI / 2.0 * i as f64 / n as f64;
                (
                    self.foot + (self.radius - self.foot) * a.sin(),
                    zt * (1.0 - a.cos()),
                )
            })
            .collect();
        let (profile, peak, tau) = open_container(&outer, self.wall, self.bottom);
        ProceduralObject::new(
            Category::Bowl,
            vec![lathe(&profile, SEGMENTS)],
            vec![(PartKind::Rim, rim_frame(peak, tau))],
            Params::Bowl(*self),
        )
    }
}

/// A cup without a handle: a tapered open container.
///
/// Ranges: `base_radius` 0.024–0.034 m, `radius` (top, outer) = `base_radius` + 0.006–0.014 m,
/// `height` 0.07–0.11 m, `wall` 0.002–0.004 m, `bottom` = `wall` × 1.3–2.5.
/// Parts: rim.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CupParams {
    /// Outer radius at the base, m.
    pub base_radius: f64,
    /// Outer radius at the top, m.
    pub radius: f64,
    /// Height up to the rim's top, m.
    pub height: f64,
    /// Wall thickness, m.
    pub wall: f64,
    /// Bottom thickness, m.
    pub bottom: f64,
}

impl CupParams {
    /// Draws cup parameters from the ranges in the struct docs.
    pub fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self {
        let base_radius = uniform(rng, 0.024, 0.034);
        let wall = uniform(rng, 0.002, 0.004);
        CupParams {
            base_radius,
            radius: base_radius + uniform(rng, 0.006, 0.014),
            height: uniform(rng, 0.07, 0.11),
            wall,
            bottom: wall * uniform(rng, 1.3, 2.5),
        }
    }

    /// Builds the cup.
    pub fn build(&self) -> ProceduralObject {
        let outer = [
            (self.base_radius, 0.0),
            (self.radius, self.height - self.wall / 2.0),
        ];
        let (profile, peak, tau) = open_container(&outer, self.wall, self.bottom);
        ProceduralObject::new(
            Category::Cup,
            vec![lathe(&profile, SEGMENTS)],
            vec![(PartKind::Rim, rim_frame(peak, tau))],
            Params::Cup(*self),
        )
    }
}

/// A pot: a wide open container with vertical walls and a lip flaring out over the top 12 mm.
///
/// Ranges: `radius` 0.08–0.13 m, `height` 0.09–0.16 m, `wall` 0.003–0.006 m,
/// `bottom` = `wall` × 1.3–2, `lip` 0.003–0.008 m.
/// Parts: rim.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PotParams {
    /// Outer radius of the wall, m.
    pub radius: f64,
    /// Height up to the rim's top, m.
    pub height: f64,
    /// Wall thickness, m.
    pub wall: f64,
    /// Bottom thickness, m.
    pub bottom: f64,
    /// How far the lip flares out beyond the wall, m.
    pub lip: f64,
}

impl PotParams {
    /// Draws pot parameters from the ranges in the struct docs.
    pub fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self {
        let wall = uniform(rng, 0.003, 0.006);
        PotParams {
            radius: uniform(rng, 0.08, 0.13),
            height: uniform(rng, 0.09, 0.16),
            wall,
            bottom: wall * uniform(rng, 1.3, 2.0),
            lip: uniform(rng, 0.003, 0.008),
        }
    }

    /// Builds the pot.
    pub fn build(&self) -> ProceduralObject {
        let zt = self.height - self.wall / 2.0;
        let r = self.radius;
        let outer = [
            (r, 0.0),
            (r, zt - 0.012),
            (r + self.lip * 0.5, zt - 0.005),
            (r + self.lip, zt),
        ];
        let (profile, peak, tau) = open_container(&outer, self.wall, self.bottom);
        ProceduralObject::new(
            Category::Pot,
            vec![lathe(&profile, SEGMENTS)],
            vec![(PartKind::Rim, rim_frame(peak, tau))],
            Params::Pot(*self),
        )
    }
}

// ---------------------------------------------------------------------------------------------
// Side ("cuboid") categories.

/// A box `2 half_x × 2 half_y × height` standing on its base.
///
/// Ranges ([`PRIMITIVE_UNIT_M`] × the official ones): `half_x` 0.005–0.04 m (the official
/// radius 0.05–0.4), `half_y` = `half_x` × 1.0–1.6 (official boxes are square: 1.0),
/// `height` 0.025–0.1 m (official 0.25–1).
/// Parts: side (on the `−x` face, at mid-height).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoxParams {
    /// Half extent along `x` (the approach direction), m.
    pub half_x: f64,
    /// Half extent along `y` (the closing direction), m.
    pub half_y: f64,
    /// Height, m.
    pub height: f64,
}

impl BoxParams {
    /// Draws box parameters from the ranges in the struct docs.
    pub fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self {
        let half_x = uniform(rng, 0.05, 0.4) * PRIMITIVE_UNIT_M;
        BoxParams {
            half_x,
            half_y: half_x * uniform(rng, 1.0, 1.6),
            height: uniform(rng, 0.25, 1.0) * PRIMITIVE_UNIT_M,
        }
    }

    /// Builds the box.
    pub fn build(&self) -> ProceduralObject {
        ProceduralObject::new(
            Category::Box,
            vec![cuboid(self.half_x, self.half_y, 0.0, self.height)],
            vec![(PartKind::Side, side_frame(self.half_x, self.height / 2.0))],
            Params::Box(*self),
        )
    }
}

/// A solid cylinder standing on its base.
///
/// Ranges ([`PRIMITIVE_UNIT_M`] × the official ones): `radius` 0.005–0.04 m, `height` 0.025–0.1 m.
/// Parts: side (at mid-height).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CylinderParams {
    /// Radius, m.
    pub radius: f64,
    /// Height, m.
    pub height: f64,
}

impl CylinderParams {
    /// Draws cylinder parameters from the ranges in the struct docs.
    pub fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self {
        CylinderParams {
            radius: uniform(rng, 0.05, 0.4) * PRIMITIVE_UNIT_M,
            height: uniform(rng, 0.25, 1.0) * PRIMITIVE_UNIT_M,
        }
    }

    /// Builds the cylinder.
    pub fn build(&self) -> ProceduralObject {
        let (r, h) = (self.radius, self.height);
        let profile = [(0.0, 0.0), (r, 0.0), (r, h), (0.0, h)];
        ProceduralObject::new(
            Category::Cylinder,
            vec![lathe(&profile, SEGMENTS)],
            vec![(PartKind::Side, side_frame(r, h / 2.0))],
            Params::Cylinder(*self),
        )
    }
}

/// A can: a cylinder whose ends are chamfered by `chamfer` (the rolled seams).
///
/// Ranges: `radius` 0.026–0.042 m, `height` 0.07–0.16 m, `chamfer` 0.002–0.005 m.
/// Parts: side (at mid-height).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CanParams {
    /// Radius, m.
    pub radius: f64,
    /// Height, m.
    pub height: f64,
    /// Chamfer at both ends, m.
    pub chamfer: f64,
}

impl CanParams {
    /// Draws can parameters from the ranges in the struct docs.
    pub fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self {
        CanParams {
            radius: uniform(rng, 0.026, 0.042),
            height: uniform(rng, 0.07, 0.16),
            chamfer: uniform(rng, 0.002, 0.005),
        }
    }

    /// Builds the can.
    pub fn build(&self) -> ProceduralObject {
        let (r, h, c) = (self.radius, self.height, self.chamfer);
        let profile = [
            (0.0, 0.0),
            (r - c, 0.0),
            (r, c),
            (r, h - c),
            (r - c, h),
            (0.0, h),
        ];
        ProceduralObject::new(
            Category::Can,
            vec![lathe(&profile, SEGMENTS)],
            vec![(PartKind::Side, side_frame(r, h / 2.0))],
            Params::Can(*self),
        )
    }
}

/// A bottle: a cylindrical body up to `body_height`, a shoulder (quarter sine) up to
/// `body_height + shoulder`, a neck of radius `neck_radius` up to `height`, and a cap
/// 1.5 mm wider than the neck over the top 15 mm.
///
/// Ranges: `radius` 0.025–0.040 m, `height` 0.15–0.30 m, `body_height` = `height` × 0.5–0.65,
/// `shoulder` = `height` × 0.12–0.2, `neck_radius` 0.010–0.016 m.
/// Parts: side (at the middle of the cylindrical body).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BottleParams {
    /// Body radius, m.
    pub radius: f64,
    /// Total height, m.
    pub height: f64,
    /// Height of the cylindrical body, m.
    pub body_height: f64,
    /// Height of the shoulder, m.
    pub shoulder: f64,
    /// Neck radius, m.
    pub neck_radius: f64,
}

impl BottleParams {
    /// Draws bottle parameters from the ranges in the struct docs.
    pub fn sample<R: Rng + ?Sized>(rng: &mut R) -> Self {
        let height = uniform(rng, 0.15, 0.30);
        BottleParams {
            radius: uniform(rng, 0.025, 0.040),
            height,
            body_height: height * uniform(rng, 0.5, 0.65),
            shoulder: height * uniform(rng, 0.12, 0.2),
            neck_radius: uniform(rng, 0.010, 0.016),
        }
    }

    /// Builds the bottle.
    pub fn build(&self) -> ProceduralObject {
        let (r, rn) = (self.radius, self.neck_radius);
        let mut profile = vec![(0.0, 0.0), (r, 0.0)];
        let n = 12;
        for i in 0..=n {
            let s = i as f64 / n as f64;
            let z = self.body_height + self.shoulder * s;
            profile.push((rn + (r - rn) * (s * PI / 2.0).cos(), z));
        }
        let cap_z = self.height - 0.015;
        profile.push((rn, cap_z));
        profile.push((rn + 0.0015, cap_z));
        profile.push((rn + 0.0015, self.height));
        profile.push((0.0, self.height));
        ProceduralObject::new(
            Category::Bottle,
            vec![lathe(&profile, SEGMENTS)],
            vec![(PartKind::Side, side_frame(r, self.body_height / 2.0))],
            Params::Bottle(*self),
        )
    }
}

/// The official cuboid training set (method spec §4.2): radius `linspace(0.05, 0.4, n_radii)` ×
/// height `linspace(0.25, 1, n_heights)` × {box `2r × 2r × h`, cylinder `r, h`}, each length
/// multiplied by `unit` (metres per official unit: [`PRIMITIVE_UNIT_M`] for graspable sizes,
/// 1.0 for the official numbers). The official set is `n_radii = 8`, `n_heights = 4` (64 objects).
///
/// Order: for each radius, for each height, the box then the cylinder.
/// The objects stand on their base in the object frame of this module; the official notebook
/// instead lies them in the part frame (axis along `y`, side through the origin), which is
/// `part_from_object = object_from_part⁻¹` of the returned [`PartKind::Side`] frame.
pub fn cuboid_training_set(n_radii: usize, n_heights: usize, unit: f64) -> Vec<ProceduralObject> {
    let lin = |lo: f64, hi: f64, n: usize, i: usize| {
        if n <= 1 {
            lo
        } else {
            lo + (hi - lo) * i as f64 / (n - 1) as f64
        }
    };
    let mut out = Vec::with_capacity(2 * n_radii * n_heights);
    for i in 0..n_radii {
        let r = lin(0.05, 0.4, n_radii, i) * unit;
        for j in 0..n_heights {
            let h = lin(0.25, 1.0, n_heights, j) * unit;
            out.push(
                BoxParams {
                    half_x: r,
                    half_y: r,
                    height: h,
                }
                .build(),
            );
            out.push(
                CylinderParams {
                    radius: r,
                    height: h,
                }
                .build(),
            );
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use nalgebra::{Point3, Vector3};
    use parry3d_f64::query::{PointQuery, Ray, RayCast};
    use parry3d_f64::shape::{TriMesh, TriMeshFlags};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::build::{lathe, signed_volume};
    use super::*;

    /// Independent watertightness check: every directed edge occurs exactly once and its
    /// reverse exactly once (closed, edge-manifold, consistently oriented), no degenerate face.
    fn check_closed(mesh: &TriangleMesh, what: &str) {
        let mut directed: HashMap<(u32, u32), usize> = HashMap::new();
        for f in &mesh.faces {
            assert!(
                f[0] != f[1] && f[1] != f[2] && f[0] != f[2],
                "{what}: degenerate face {f:?}"
            );
            for k in 0..3 {
                *directed.entry((f[k], f[(k + 1) % 3])).or_default() += 1;
            }
        }
        for (&(a, b), &n) in &directed {
            assert_eq!(n, 1, "{what}: directed edge ({a}, {b}) used {n} times");
            assert_eq!(
                directed.get(&(b, a)).copied(),
                Some(1),
                "{what}: edge ({a}, {b}) has no opposite half-edge"
            );
        }
        assert!(
            signed_volume(mesh) > 0.0,
            "{what}: signed volume not positive"
        );
    }

    fn trimesh(mesh: &TriangleMesh) -> TriMesh {
        TriMesh::with_flags(
            mesh.vertices.clone(),
            mesh.faces.clone(),
            TriMeshFlags::ORIENTED,
        )
        .expect("procedural meshes are valid parry meshes")
    }

    /// Area factor of a regular n-gon inscribed in the unit circle, relative to the circle.
    fn polygon_factor(n: usize) -> f64 {
        n as f64 * (2.0 * PI / n as f64).sin() / (2.0 * PI)
    }

    fn all_objects() -> Vec<ProceduralObject> {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut out = Vec::new();
        for c in Category::ALL {
            for _ in 0..6 {
                out.push(generate(c, &mut rng));
            }
        }
        out
    }

    #[test]
    fn every_solid_is_closed_and_outward() {
        for obj in all_objects() {
            for (i, s) in obj.solids.iter().enumerate() {
                check_closed(s, &format!("{} solid {i}", obj.category.name()));
            }
            check_closed(&obj.mesh, obj.category.name());
            // The crate's own check agrees (a second implementation).
            crate::watertight::check_watertight(&obj.mesh).unwrap();
            assert!(
                obj.mesh
                    .vertices
                    .iter()
                    .all(|v| v.coords.iter().all(|c| c.is_finite()))
            );
            // Standing on the plane z = 0.
            let zmin = obj
                .mesh
                .vertices
                .iter()
                .map(|v| v.z)
                .fold(f64::INFINITY, f64::min);
            assert!(
                zmin.abs() < 1e-12,
                "{}: lowest point at {zmin}",
                obj.category.name()
            );
        }
    }

    #[test]
    fn lathe_cylinder_volume_is_the_inscribed_prism() {
        let (r, h, n) = (0.3, 0.7, 12);
        let m = lathe(&[(0.0, 0.0), (r, 0.0), (r, h), (0.0, h)], n);
        check_closed(&m, "cylinder");
        let prism = 0.5 * n as f64 * r * r * (2.0 * PI / n as f64).sin() * h;
        assert!((signed_volume(&m) - prism).abs() < 1e-12);
    }

    #[test]
    fn mug_body_volume_matches_the_analytic_shell() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..5 {
            let p = MugParams::sample(&mut rng);
            let obj = p.build();
            let (r, t) = (p.radius, p.wall);
            let wall_top = p.height - t / 2.0;
            let rho = t / 2.0;
            let k = 8.0; // segments of the rim's half circle
            let rim_area = 0.5 * k * rho * rho * (PI / k).sin();
            let exact = PI * r * r * wall_top - PI * (r - t) * (r - t) * (wall_top - p.bottom)
                + 2.0 * PI * (r - t / 2.0) * rim_area;
            let expected = polygon_factor(SEGMENTS) * exact;
            let got = signed_volume(&obj.solids[0]);
            assert!(
                (got - expected).abs() < 1e-9 * expected,
                "body volume {got} vs {expected}"
            );
        }
    }

    #[test]
    fn handle_tube_volume_matches_pappus() {
        // Torus section: stubs of t/2 each plus a half circle of radius span/2 (Pappus:
        // volume = cross-section area × centre-line length, the section is centred on the line).
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut tried = 0;
        while tried < 4 {
            let p = MugParams::sample(&mut rng);
            let h = p.handle;
            if h.shape != HandleShape::TorusSection {
                continue;
            }
            tried += 1;
            let length = p.wall + PI * (h.top - h.bottom) / 2.0;
            let area = PI * h.half_width * h.half_depth * polygon_factor(TUBE_AROUND);
            let got = signed_volume(&p.build().solids[1]);
            let expected = area * length;
            assert!(
                (got - expected).abs() < 0.01 * expected,
                "tube {got} vs {expected}"
            );
        }
    }

    #[test]
    fn box_and_cylinder_volumes() {
        let b = BoxParams {
            half_x: 0.02,
            half_y: 0.03,
            height: 0.05,
        }
        .build();
        assert!((signed_volume(&b.mesh) - 8.0 * 0.02 * 0.03 * 0.025).abs() < 1e-15);
        let c = CylinderParams {
            radius: 0.02,
            height: 0.05,
        }
        .build();
        let v = polygon_factor(SEGMENTS) * PI * 0.02 * 0.02 * 0.05;
        assert!((signed_volume(&c.mesh) - v).abs() < 1e-15);
    }

    #[test]
    fn part_frames_sit_on_their_parts() {
        for obj in all_objects() {
            let name = obj.category.name();
            let kinds: Vec<PartKind> = obj.parts.iter().map(|(k, _)| *k).collect();
            assert_eq!(kinds, obj.category.parts(), "{name}");
            let whole = trimesh(&obj.mesh);
            for &(kind, object_from_part) in &obj.parts {
                let rot = object_from_part.rotation.to_rotation_matrix();
                assert!((rot.matrix().determinant() - 1.0).abs() < 1e-12);
                let o = Point3::from(object_from_part.translation.vector);
                let x = rot * Vector3::x();
                let z = rot * Vector3::z();
                let dist = whole.distance_to_local_point(&o, true);
                // The approach ray, started 0.2 m back, hits the object at the part (nudged off
                // the mesh's vertices and edges by a few µm, where a ray cast may slip through).
                let y = rot * Vector3::y();
                let ray = Ray::new(o - x * 0.2 + y * 3.7e-6, x);
                let toi = whole
                    .cast_local_ray(&ray, 1.0, false)
                    .expect("approach ray hits");
                match kind {
                    PartKind::Handle => {
                        // On the centre line: the surface is half a tube width away, along −x (outside).
                        let (hw, hd) = handle_size(&obj.params);
                        let tol = 1e-3 * hw + hw * (1.0 - (PI / TUBE_AROUND as f64).cos());
                        assert!((dist - hw.min(hd)).abs() < tol, "{name}: {dist} vs {hw}");
                        assert!((toi - (0.2 - hw)).abs() < tol, "{name}: handle hit {toi}");
                        // Across the handle (fingers along z), the surface is half_depth away.
                        let ray = Ray::new(o + z * 0.05 + y * 3.7e-6, -z);
                        let toi = trimesh(&obj.solids[1]).cast_local_ray(&ray, 1.0, false);
                        let toi = toi.expect("finger ray hits the handle");
                        assert!(
                            (toi - (0.05 - hd)).abs() < 2.0 * tol,
                            "{name}: finger hit {toi}"
                        );
                    }
                    PartKind::Rim | PartKind::Side => {
                        assert!(
                            dist < 2e-4,
                            "{name} {kind:?}: origin {dist} m off the surface"
                        );
                        assert!((toi - 0.2).abs() < 2e-4, "{name} {kind:?}: hit at {toi}");
                        // The body continues beyond the origin along +x (into the wall or the solid).
                        let body = trimesh(&obj.solids[0]);
                        let inside = body.contains_local_point(&(o + x * 1e-3));
                        assert!(inside, "{name} {kind:?}: +x does not enter the body");
                        if kind == PartKind::Rim {
                            // The fingers close across the wall: surfaces on both sides along z.
                            let t = container_wall(&obj.params);
                            for s in [1.0, -1.0] {
                                let ray = Ray::new(o + x * t + z * (s * 0.03) + y * 3.7e-6, -z * s);
                                let toi = body
                                    .cast_local_ray(&ray, 1.0, false)
                                    .unwrap_or_else(|| panic!("{name}: no wall, side {s}"));
                                assert!((toi - 0.03).abs() < 1.5 * t, "{name}: wall at {toi}");
                            }
                        }
                    }
                }
            }
        }
    }

    fn handle_size(p: &Params) -> (f64, f64) {
        match p {
            Params::Mug(m) => (m.handle.half_width, m.handle.half_depth),
            Params::Kettle(k) => (k.handle.half_width, k.handle.half_depth),
            Params::Pan(k) => (k.handle.half_width, k.handle.half_depth),
            Params::Basket(b) => (b.half_width, b.half_depth),
            _ => panic!("no handle"),
        }
    }

    fn container_wall(p: &Params) -> f64 {
        match p {
            Params::Mug(m) => m.wall,
            Params::Pan(m) => m.wall,
            Params::Basket(m) => m.wall,
            Params::Bowl(m) => m.wall,
            Params::Cup(m) => m.wall,
            Params::Pot(m) => m.wall,
            _ => panic!("no rim"),
        }
    }

    #[test]
    fn union_sdf_is_exact_outside_and_signed_right_inside() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        for c in [Category::Mug, Category::Kettle, Category::Basket] {
            let obj = generate(c, &mut rng);
            let sdf = obj.sdf().unwrap();
            let whole = trimesh(&obj.mesh);
            let solids: Vec<TriMesh> = obj.solids.iter().map(trimesh).collect();
            let aabb = whole.local_aabb();
            let pts: Vec<Point3<f64>> = (0..3000)
                .map(|_| {
                    Point3::from(aabb.mins.coords.zip_map(&aabb.maxs.coords, |lo, hi| {
                        uniform(&mut rng, lo - 0.01, hi + 0.01)
                    }))
                })
                .collect();
            let d = sdf.signed_distances(&pts);
            let mut n_inside = 0;
            for (p, &d) in pts.iter().zip(&d) {
                // Independent truth from parry: membership in any solid, distance to the surface.
                let inside = solids.iter().any(|s| s.contains_local_point(p));
                let dist = whole.distance_to_local_point(p, false);
                assert_eq!(d < 0.0, inside, "{}: sign at {p:?} (sdf {d})", c.name());
                if inside {
                    n_inside += 1;
                    assert!(-d >= dist - 1e-12, "inside depth below the nearest face");
                } else {
                    assert!((d - dist).abs() < 1e-12, "outside distance {d} vs {dist}");
                }
            }
            assert!(
                n_inside > 10,
                "{}: only {n_inside} samples inside",
                c.name()
            );
        }
    }

    #[test]
    fn parameters_are_seeded_and_in_range() {
        let draw = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            (0..20)
                .map(|_| MugParams::sample(&mut rng))
                .collect::<Vec<_>>()
        };
        assert_eq!(draw(1), draw(1));
        assert_ne!(draw(1), draw(2));
        for p in draw(5) {
            let obj = p.build();
            // Across: the body's extent along y (the handle lies in xz) is its diameter.
            let ys = obj.solids[0].vertices.iter().map(|v| v.y);
            let width = ys.clone().fold(f64::MIN, f64::max) - ys.fold(f64::MAX, f64::min);
            assert!((0.074..=0.100).contains(&width), "mug {width} m across");
            let top = obj
                .mesh
                .vertices
                .iter()
                .map(|v| v.z)
                .fold(f64::MIN, f64::max);
            assert!(
                (top - p.height).abs() < 1e-12,
                "rim top {top} vs height {}",
                p.height
            );
            assert!(p.handle.bottom >= 0.012 && p.handle.top < p.height);
        }
        // Params round-trip through JSON, tagged by category.
        let p = Params::sample(Category::Kettle, &mut ChaCha8Rng::seed_from_u64(9));
        let json = serde_json::to_string(&p).unwrap();
        assert!(json.contains("\"category\":\"kettle\""));
        assert_eq!(serde_json::from_str::<Params>(&json).unwrap(), p);
    }

    #[test]
    fn official_cuboid_set() {
        let set = cuboid_training_set(8, 4, 1.0);
        assert_eq!(set.len(), 64);
        match (&set[0].params, &set[63].params) {
            (Params::Box(b), Params::Cylinder(c)) => {
                assert!((b.half_x - 0.05).abs() < 1e-15 && (b.height - 0.25).abs() < 1e-15);
                assert!((c.radius - 0.4).abs() < 1e-15 && (c.height - 1.0).abs() < 1e-15);
            }
            other => panic!("unexpected order {other:?}"),
        }
        for c in Category::ALL {
            assert_eq!(Category::from_name(c.name()), Some(c));
        }
    }
}
