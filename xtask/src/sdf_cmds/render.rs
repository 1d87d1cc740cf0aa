//! `cargo xtask render`: a partial view of meshes with the virtual depth camera, from a
//! `--camera` spec.

use std::time::Instant;

use anyhow::{Context, bail};
use nalgebra::{Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sdf_data::{
    DepthCamera, DepthNoise, Intrinsics, PointCloud, Scene, read_mesh, table_box, write_cloud,
};

use super::RenderArgs;

/// Points at or below `table top + this` are removed as table (at least; 5 σ of the noise if larger).
const TABLE_MARGIN_M: f64 = 0.005;

/// A parsed `--camera` spec.
struct CameraSpec {
    eye: Point3<f64>,
    target: Point3<f64>,
    up: Vector3<f64>,
    fov_deg: f64,
    width: u32,
    height: u32,
}

fn parse_vec3(key: &str, s: &str) -> anyhow::Result<[f64; 3]> {
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 3 {
        bail!("camera `{key}` needs three comma-separated numbers, got `{s}`");
    }
    let mut out = [0.0; 3];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p
            .trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .with_context(|| format!("camera `{key}`: `{p}` is not a finite number"))?;
    }
    Ok(out)
}

/// Parses `eye=X,Y,Z target=X,Y,Z [up=X,Y,Z] [fov=DEG] [size=WxH]`.
fn parse_camera(spec: &str) -> anyhow::Result<CameraSpec> {
    let mut eye = None;
    let mut target = None;
    let mut cam = CameraSpec {
        eye: Point3::origin(),
        target: Point3::origin(),
        up: Vector3::z(),
        fov_deg: 45.0,
        width: 640,
        height: 480,
    };
    for tok in spec.split_whitespace() {
        let (key, value) = tok
            .split_once('=')
            .with_context(|| format!("camera spec item `{tok}` is not `key=value`"))?;
        match key {
            "eye" => eye = Some(Point3::from(parse_vec3(key, value)?)),
            "target" => target = Some(Point3::from(parse_vec3(key, value)?)),
            "up" => cam.up = Vector3::from(parse_vec3(key, value)?),
            "fov" => {
                cam.fov_deg = value
                    .parse::<f64>()
                    .ok()
                    .filter(|v| *v > 0.0 && *v < 180.0)
                    .with_context(|| {
                        format!("camera `fov` must be in (0, 180) degrees, got `{value}`")
                    })?
            }
            "size" => {
                let (w, h) = value.split_once('x').with_context(|| {
                    format!("camera `size` must be `WIDTHxHEIGHT`, got `{value}`")
                })?;
                let parse = |v: &str| {
                    v.parse::<u32>()
                        .ok()
                        .filter(|n| (1..=8192).contains(n))
                        .with_context(|| {
                            format!("camera `size`: `{v}` is not a pixel count in 1..=8192")
                        })
                };
                cam.width = parse(w)?;
                cam.height = parse(h)?;
            }
            other => {
                bail!("unknown camera spec key `{other}` (expected eye, target, up, fov, size)")
            }
        }
    }
    cam.eye = eye.context("camera spec needs `eye=X,Y,Z`")?;
    cam.target = target.context("camera spec needs `target=X,Y,Z`")?;
    Ok(cam)
}

pub fn render(args: RenderArgs) -> anyhow::Result<()> {
    let spec = parse_camera(&args.camera)?;
    // The output guard ran in `sdf_cmds::render`, before this.
    let mut meshes = Vec::new();
    for path in &args.meshes {
        let mesh = read_mesh(path).with_context(|| format!("reading mesh `{}`", path.display()))?;
        let (lo, hi) = mesh.bounding_box().context("mesh without vertices")?;
        println!(
            "read `{}`: {} vertices, {} faces, bounding box [{:.4}, {:.4}, {:.4}] – [{:.4}, {:.4}, {:.4}]",
            path.display(),
            mesh.vertices.len(),
            mesh.faces.len(),
            lo.x,
            lo.y,
            lo.z,
            hi.x,
            hi.y,
            hi.z
        );
        meshes.push(mesh);
    }
    if let Some(h) = args.table_height {
        anyhow::ensure!(h.is_finite(), "--table-height must be finite");
        meshes.push(table_box(1.0, 1.0, 0.04, h));
    }
    let intrinsics = Intrinsics::from_fov_y(spec.fov_deg.to_radians(), spec.width, spec.height)?;
    let camera = DepthCamera::look_at(spec.eye, spec.target, spec.up, intrinsics)?;
    let noise = DepthNoise {
        sigma: args.noise,
        dropout: args.dropout,
    };
    let scene = Scene::new(&meshes)?;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let t0 = Instant::now();
    let mut view = scene.partial_view(&camera, &noise, &mut rng)?;
    let seen = view.points.len();
    if let Some(h) = args.table_height {
        let threshold = h + TABLE_MARGIN_M.max(5.0 * args.noise);
        view.remove_below(threshold);
        let removed = seen - view.points.len();
        println!(
            "table: top at z = {h} m (2 m × 2 m), removed {removed} points at z ≤ {threshold:.4} m"
        );
    }
    println!(
        "camera: eye ({}, {}, {}), target ({}, {}, {}), fov {}°, {}×{} px; noise σ = {} m, dropout {}, seed {}",
        spec.eye.x,
        spec.eye.y,
        spec.eye.z,
        spec.target.x,
        spec.target.y,
        spec.target.z,
        spec.fov_deg,
        spec.width,
        spec.height,
        args.noise,
        args.dropout,
        args.seed
    );
    for (i, path) in args.meshes.iter().enumerate() {
        let n = view.mesh_index.iter().filter(|&&m| m == i as u32).count();
        println!("  {} points on `{}`", n, path.display());
    }
    if view.points.is_empty() {
        bail!("the camera sees none of the meshes: nothing to write (check eye, target and fov)");
    }
    write_cloud(&args.out, &PointCloud::from_points(view.points.clone()))
        .with_context(|| format!("writing `{}`", args.out.display()))?;
    println!(
        "wrote {} points (world frame, m) to `{}` in {:.2} s",
        view.points.len(),
        args.out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_spec_parses_and_rejects_bad_input() {
        let c = parse_camera("eye=0.5,0,0.4 target=0,0,0.05 fov=60 size=320x200 up=0,1,0").unwrap();
        assert_eq!((c.eye.x, c.target.z, c.up.y), (0.5, 0.05, 1.0));
        assert_eq!((c.fov_deg, c.width, c.height), (60.0, 320, 200));
        let d = parse_camera("target=1,2,3 eye=0,0,1").unwrap();
        assert_eq!(
            (d.fov_deg, d.width, d.height, d.up.z),
            (45.0, 640, 480, 1.0)
        );
        for bad in [
            "target=0,0,0",
            "eye=0,0,1",
            "eye=0,0 target=0,0,0",
            "eye=0,0,x target=0,0,0",
            "eye=0,0,1 target=0,0,0 fov=0",
            "eye=0,0,1 target=0,0,0 size=640",
            "eye=0,0,1 target=0,0,0 size=0x10",
            "eye=0,0,1 target=0,0,0 zoom=2",
            "eye=0,0,nan target=0,0,0",
        ] {
            assert!(parse_camera(bad).is_err(), "accepted `{bad}`");
        }
    }
}
