//! Mugs made the way a CAD library exports them, independent of `sdf-data`'s procedural
//! categories: a body revolved from a tapered profile with a rounded rim (one closed shell) and
//! a handle that is a torus segment of circular cross-section with flat end caps, sunk into the
//! wall (a second closed shell overlapping the first, as CAD parts are often exported without a
//! boolean union). Written as OBJ text with one `o` group per part.
//!
//! Object frame: origin at the centre of the base, `+z` up, the handle in the `xz` plane on the
//! `+x` side. The handle grasp frame follows the workspace's convention (approach `+x`, fingers
//! closing along `z`): origin on the handle's centre line at its outermost point, `x` towards the
//! body (`−x` of the object), `z` across the handle's plane (`+y` of the object).

#![allow(dead_code)]

use std::f64::consts::PI;
use std::fmt::Write as _;

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Segments around the axis of revolution and around the handle tube.
const AROUND: usize = 48;
const TUBE_AROUND: usize = 16;
const ARC_STEPS: usize = 28;

/// The shape parameters of one mug, metres and radians.
#[derive(Clone, Copy, Debug)]
pub struct CadMug {
    /// Outer radius at the base.
    pub r_base: f64,
    /// Outer radius at the rim.
    pub r_top: f64,
    /// Height.
    pub height: f64,
    /// Wall thickness.
    pub wall: f64,
    /// Bottom thickness.
    pub bottom: f64,
    /// Radius of the handle's centre-line arc.
    pub arc_radius: f64,
    /// Half-angle of the arc (> π/2: the arc wraps back into the wall).
    pub arc_half_angle: f64,
    /// Radius of the handle tube.
    pub tube: f64,
    /// Height of the arc's centre.
    pub arc_centre_z: f64,
}

/// A plain triangle soup of one or more closed shells.
#[derive(Clone, Debug, Default)]
pub struct Shells {
    /// Vertices, metres.
    pub vertices: Vec<Point3<f64>>,
    /// Counter-clockwise triangles seen from outside.
    pub faces: Vec<[u32; 3]>,
    /// First face of each named part.
    pub parts: Vec<(String, usize)>,
}

impl CadMug {
    /// Draws a mug from `seed`: base radius 36–46 mm, taper 0–15 %, height 85–110 mm, wall
    /// 3–5 mm, handle arc radius 20–27 mm over ±100–115°, tube radius 4–5.5 mm.
    pub fn sample(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6d75_675f_6361_6400);
        let r_base = rng.random_range(0.036..0.046);
        let r_top = r_base * rng.random_range(1.0..1.15);
        let height = rng.random_range(0.085..0.110);
        let wall = rng.random_range(0.003..0.005);
        let bottom = wall * rng.random_range(1.2..2.0);
        let arc_radius = rng.random_range(0.020..0.027);
        let arc_half_angle = rng.random_range(100f64..115.0).to_radians();
        let tube = rng.random_range(0.004..0.0055);
        let top_end = height - rng.random_range(0.012..0.02);
        let arc_centre_z = top_end - arc_radius * arc_half_angle.sin();
        CadMug {
            r_base,
            r_top,
            height,
            wall,
            bottom,
            arc_radius,
            arc_half_angle,
            tube,
            arc_centre_z,
        }
    }

    /// Outer radius of the wall at height `z`.
    pub fn outer_radius(&self, z: f64) -> f64 {
        let t = (z / self.height).clamp(0.0, 1.0);
        self.r_base + (self.r_top - self.r_base) * t
    }

    /// x of the arc's centre: the arc's ends sit in the middle of the wall.
    fn arc_centre_x(&self) -> f64 {
        let end_z = self.arc_centre_z + self.arc_radius * self.arc_half_angle.sin();
        self.outer_radius(end_z) - self.wall / 2.0 - self.arc_radius * self.arc_half_angle.cos()
    }

    /// The handle grasp frame in the object frame (see the module docs).
    pub fn handle_frame(&self) -> Isometry3<f64> {
        let origin = Point3::new(
            self.arc_centre_x() + self.arc_radius,
            0.0,
            self.arc_centre_z,
        );
        let x = -Vector3::x();
        let z = Vector3::y();
        let y = z.cross(&x);
        let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
        Isometry3::from_parts(
            Translation3::from(origin.coords),
            UnitQuaternion::from_rotation_matrix(&rot),
        )
    }

    /// The body and the handle.
    pub fn shells(&self) -> Shells {
        let mut s = Shells::default();
        s.parts.push(("body".into(), 0));
        let body = self.body();
        append(&mut s, body);
        s.parts.push(("handle".into(), s.faces.len()));
        let handle = self.handle();
        append(&mut s, handle);
        s
    }

    fn body(&self) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
        // Profile (r, z) from the outer base centre round to the inner base centre.
        let (t, h) = (self.wall, self.height);
        let mut prof: Vec<(f64, f64)> = vec![(0.0, 0.0), (self.r_base * 0.5, 0.0)];
        let rim_z = h - t / 2.0;
        for k in 0..=8 {
            let z = rim_z * k as f64 / 8.0;
            prof.push((self.outer_radius(z), z));
        }
        let rc = self.outer_radius(rim_z) - t / 2.0;
        for k in 1..8 {
            let a = PI * k as f64 / 8.0;
            prof.push((rc + t / 2.0 * a.cos(), rim_z + t / 2.0 * a.sin()));
        }
        for k in 0..=8 {
            let z = rim_z - (rim_z - self.bottom) * k as f64 / 8.0;
            prof.push((self.outer_radius(z) - t, z));
        }
        prof.push(((self.r_base - t) * 0.5, self.bottom));
        prof.push((0.0, self.bottom));
        revolve(&prof)
    }

    fn handle(&self) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
        let (xc, zc, r) = (self.arc_centre_x(), self.arc_centre_z, self.arc_radius);
        let a = self.arc_half_angle;
        let mut verts = Vec::new();
        let mut faces = Vec::new();
        let centre = |th: f64| Point3::new(xc + r * th.cos(), 0.0, zc + r * th.sin());
        for i in 0..=ARC_STEPS {
            let th = -a + 2.0 * a * i as f64 / ARC_STEPS as f64;
            let c = centre(th);
            let n = Vector3::new(th.cos(), 0.0, th.sin());
            for j in 0..TUBE_AROUND {
                let ph = 2.0 * PI * j as f64 / TUBE_AROUND as f64;
                verts.push(c + (n * ph.cos() + Vector3::y() * ph.sin()) * self.tube);
            }
        }
        let ring = |i: usize, j: usize| (i * TUBE_AROUND + j % TUBE_AROUND) as u32;
        for i in 0..ARC_STEPS {
            for j in 0..TUBE_AROUND {
                faces.push([ring(i, j), ring(i + 1, j), ring(i + 1, j + 1)]);
                faces.push([ring(i, j), ring(i + 1, j + 1), ring(i, j + 1)]);
            }
        }
        for (i, th) in [(0, -a), (ARC_STEPS, a)] {
            let c = verts.len() as u32;
            verts.push(centre(th));
            for j in 0..TUBE_AROUND {
                if i == 0 {
                    faces.push([c, ring(i, j), ring(i, j + 1)]);
                } else {
                    faces.push([c, ring(i, j + 1), ring(i, j)]);
                }
            }
        }
        outward(verts, faces)
    }

    /// The mug as OBJ text, one `o` group per part, like a CAD export.
    pub fn obj(&self, name: &str) -> String {
        let s = self.shells();
        let mut out = format!("# {name}: exported by the cad_mug test fixture, units m\n");
        for v in &s.vertices {
            let _ = writeln!(out, "v {:.7} {:.7} {:.7}", v.x, v.y, v.z);
        }
        for (k, f) in s.faces.iter().enumerate() {
            if let Some((part, _)) = s.parts.iter().find(|(_, first)| *first == k) {
                let _ = writeln!(out, "o {part}");
            }
            let _ = writeln!(out, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1);
        }
        out
    }
}

fn append(s: &mut Shells, (v, f): (Vec<Point3<f64>>, Vec<[u32; 3]>)) {
    let base = s.vertices.len() as u32;
    s.vertices.extend(v);
    s.faces.extend(
        f.into_iter()
            .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
    );
}

/// Revolves a profile whose first and last points lie on the axis (poles) about `z`.
fn revolve(prof: &[(f64, f64)]) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
    let mut verts = vec![Point3::new(0.0, 0.0, prof[0].1)];
    let inner = &prof[1..prof.len() - 1];
    for &(r, z) in inner {
        for j in 0..AROUND {
            let ph = 2.0 * PI * j as f64 / AROUND as f64;
            verts.push(Point3::new(r * ph.cos(), r * ph.sin(), z));
        }
    }
    let last = verts.len() as u32;
    verts.push(Point3::new(0.0, 0.0, prof[prof.len() - 1].1));
    let ring = |i: usize, j: usize| (1 + i * AROUND + j % AROUND) as u32;
    let mut faces = Vec::new();
    for j in 0..AROUND {
        faces.push([0, ring(0, j + 1), ring(0, j)]);
    }
    for i in 0..inner.len() - 1 {
        for j in 0..AROUND {
            faces.push([ring(i, j), ring(i, j + 1), ring(i + 1, j + 1)]);
            faces.push([ring(i, j), ring(i + 1, j + 1), ring(i + 1, j)]);
        }
    }
    let k = inner.len() - 1;
    for j in 0..AROUND {
        faces.push([last, ring(k, j), ring(k, j + 1)]);
    }
    outward(verts, faces)
}

/// Flips the faces when the enclosed signed volume is negative.
fn outward(v: Vec<Point3<f64>>, mut f: Vec<[u32; 3]>) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
    let vol: f64 = f
        .iter()
        .map(|t| {
            let (a, b, c) = (v[t[0] as usize], v[t[1] as usize], v[t[2] as usize]);
            a.coords.dot(&b.coords.cross(&c.coords)) / 6.0
        })
        .sum();
    if vol < 0.0 {
        for t in &mut f {
            t.swap(1, 2);
        }
    }
    (v, f)
}
