//! Dataset files and the official SDF sample mixture, end to end.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sdf_data::{
    DATASET_FORMAT_VERSION, Error, SdfDataset, SdfSamplingConfig, TriangleMesh, WatertightMesh,
    local_surface, read_dataset, sample_sdf, write_dataset,
};

/// An icosphere of radius 2 centred at (1, −2, 3): its unit-sphere frame is known by hand.
fn offset_sphere() -> WatertightMesh {
    let m = TriangleMesh::icosphere(2.0, 3).transformed(&Isometry3::translation(1.0, -2.0, 3.0));
    WatertightMesh::new(m).unwrap()
}

#[test]
fn official_mixture_has_the_official_sizes_and_exact_sdf() {
    let cfg = SdfSamplingConfig::official();
    assert_eq!(
        (cfg.n_near_per_sigma, cfg.n_uniform, cfg.n_surface),
        (11_750, 1_500, 250_000)
    );
    assert_eq!(cfg.sigmas, vec![0.5625, 0.05625]);
    let cfg = cfg.scaled_down(50);
    let s = sample_sdf(&offset_sphere(), &cfg, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
    assert_eq!(s.points.len(), 2 * 235 + 30);
    assert_eq!(s.surface.points.len(), 5_000);
    // Scale 1/2 and the centre to the origin (the bounding box of an icosphere is symmetric).
    assert!((s.normalized_from_object.scaling() - 0.5).abs() < 1e-12);
    let c = s.normalized_from_object * Point3::new(1.0, -2.0, 3.0);
    assert!(c.coords.norm() < 1e-12);
    // In the unit-sphere frame the SDF is |p| − 1 up to faceting (subdivision 3: < 0.005).
    for (p, d) in s.points.iter().zip(&s.sdf) {
        assert!((d - (p.coords.norm() - 1.0)).abs() < 5e-3);
    }
    for p in &s.points[2 * 235..] {
        assert!(p.coords.norm() <= 1.0, "uniform points in the unit ball");
    }
    for p in &s.surface.points {
        assert!((p.coords.norm() - 1.0).abs() < 5e-3);
    }
}

#[test]
fn dataset_round_trip_and_errors() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = SdfSamplingConfig::official().scaled_down(100);
    let s = sample_sdf(&offset_sphere(), &cfg, &mut ChaCha8Rng::seed_from_u64(2)).unwrap();
    let mut ds = SdfDataset::new(s.clone(), "icosphere r=2 at (1,-2,3)", cfg, 2);
    ds.meta
        .extra
        .insert("category".into(), serde_json::json!("sphere"));
    let p = dir.path().join("obj.safetensors");
    write_dataset(&p, &ds).unwrap();
    let back = read_dataset(&p).unwrap();
    assert_eq!(back.meta, ds.meta);
    assert_eq!(back.meta.version, DATASET_FORMAT_VERSION);
    // Arrays are f32 on disk.
    for (a, b) in back.samples.points.iter().zip(&s.points) {
        assert!((a - b).norm() < 1e-6);
    }
    for (a, b) in back.samples.sdf.iter().zip(&s.sdf) {
        assert!((a - b).abs() < 1e-6);
    }
    assert_eq!(back.samples.surface.points.len(), s.surface.points.len());
    assert!(
        (back.samples.normalized_from_object.to_homogeneous()
            - s.normalized_from_object.to_homogeneous())
        .norm()
            < 1e-15
    );

    // Version mismatch.
    let mut old = ds.clone();
    old.meta.version = 0;
    let q = dir.path().join("old.safetensors");
    write_dataset(&q, &old).unwrap();
    let e = read_dataset(&q).unwrap_err();
    assert!(matches!(e, Error::VersionMismatch { found: 0, .. }), "{e}");
    assert!(e.to_string().contains("old.safetensors"));

    // Shape mismatch: a hand-made file whose `sdf` is (n, 2).
    let meta = serde_json::to_string(&ds.meta).unwrap();
    let zeros = vec![0u8; 4 * 6];
    let views = vec![
        (
            "points",
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![2, 3], &zeros)
                .unwrap(),
        ),
        (
            "sdf",
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![3, 2], &zeros)
                .unwrap(),
        ),
        (
            "surface_points",
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![2, 3], &zeros)
                .unwrap(),
        ),
        (
            "surface_normals",
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![2, 3], &zeros)
                .unwrap(),
        ),
    ];
    let mut info = std::collections::HashMap::new();
    info.insert("sdf_data".to_string(), meta);
    let bytes = safetensors::serialize(views, Some(info)).unwrap();
    let r = dir.path().join("bad.safetensors");
    std::fs::write(&r, bytes).unwrap();
    let e = read_dataset(&r).unwrap_err();
    assert!(
        matches!(e, Error::ShapeMismatch { ref name, .. } if name == "sdf"),
        "{e}"
    );

    // Not a safetensors file at all.
    let t = dir.path().join("junk.safetensors");
    std::fs::write(&t, b"\xff\xff\xff\xff\xff\xff\xff\x7fjunk").unwrap();
    assert!(matches!(read_dataset(&t).unwrap_err(), Error::Parse { .. }));
    assert!(matches!(
        read_dataset(&dir.path().join("none.safetensors")).unwrap_err(),
        Error::NotFound { .. }
    ));
}

#[test]
fn local_surface_of_a_sphere_cap() {
    // Points on the unit sphere within 0.5 of the north pole form a cap of height h with
    // 0.5² = 2h (chord formula on the unit sphere), i.e. z ≥ 1 − 0.125.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let s = sdf_data::sample_surface(
        &TriangleMesh::icosphere(1.0, 4),
        20_000,
        sdf_data::SurfaceNormals::Face,
        &mut rng,
    )
    .unwrap();
    let object_from_frame = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 1.0),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.3),
    );
    let l = local_surface(&s.points, &object_from_frame, 0.5).unwrap();
    for (&i, q) in l.indices.iter().zip(&l.points) {
        assert!(q.coords.norm() < 0.5);
        assert!(s.points[i].z > 1.0 - 0.125 - 2e-3);
        assert!((object_from_frame * q - s.points[i]).norm() < 1e-12);
    }
    // Cap area fraction 2πh / 4π = h / 2.
    let frac = l.indices.len() as f64 / 20_000.0;
    assert!((frac - 0.0625).abs() < 0.006, "{frac}");
}

/// The fuzzing findings of `cargo xtask fuzz dataset` (nf-fuzz, seed 0): each input kept in
/// `test_data/fuzz/` as found, each now a clear error naming the file instead of a panic.
#[test]
fn fuzz_findings_are_clear_errors() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("test_data/fuzz");
    // Execution 10714: `"scale":0.0` in the metadata panicked in nalgebra's `Similarity3::from_parts`.
    let path = dir.join("dataset-scale-zero.safetensors");
    let msg = sdf_data::read_dataset(&path).unwrap_err().to_string();
    assert!(
        msg.contains("dataset-scale-zero.safetensors") && msg.contains("scale 0"),
        "{msg}"
    );
    // Same-length edits of that value (the safetensors header keeps its length): a negative
    // scale is refused too, a positive one reads.
    let bytes = std::fs::read(&path).unwrap();
    let at = bytes
        .windows(13)
        .position(|w| w == br#"\"scale\":0.0"#)
        .expect("the finding holds the zero scale")
        + 10;
    let with = |v: &[u8; 3]| {
        let mut b = bytes.clone();
        b[at..at + 3].copy_from_slice(v);
        sdf_data::read_dataset_bytes(&b, &path)
    };
    let msg = with(b"-1 ").unwrap_err().to_string();
    assert!(msg.contains("scale -1"), "{msg}");
    assert_eq!(with(b"1e0").unwrap().meta.normalized_from_object.scale, 1.0);
}
