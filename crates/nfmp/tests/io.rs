//! Integration tests of the demonstration files: round trips and bad inputs.

use std::path::Path;

use nfmp::{Demonstration, Error, SceneImage, Trajectory, read_demos, write_demos};

fn image(w: usize, h: usize, seed: u8) -> SceneImage {
    let rgb = (0..w * h * 3)
        .map(|i| (i as u8).wrapping_mul(31).wrapping_add(seed))
        .collect();
    SceneImage::new(w, h, rgb).unwrap()
}

fn trajectory(steps: usize, dof: usize) -> Trajectory {
    let t = (0..steps).map(|i| i as f64 / (steps - 1) as f64).collect();
    let q = (0..steps * dof)
        .map(|i| (i as f64 * 0.37).sin() * 1.3 + 1e-17 * i as f64)
        .collect();
    Trajectory::new(t, q, dof).unwrap()
}

#[test]
fn png_round_trip_is_exact() {
    let dir = tempfile::tempdir().unwrap();
    let img = image(7, 5, 3);
    let p = dir.path().join("x.png");
    img.write_png(&p).unwrap();
    let back = SceneImage::read_png(&p).unwrap();
    assert_eq!(back, img);
    assert_eq!(back.pixel(4, 6), {
        let i = (4 * 7 + 6) * 3;
        let f = |k: usize| (k as u8).wrapping_mul(31).wrapping_add(3);
        [f(i), f(i + 1), f(i + 2)]
    });
}

#[test]
fn csv_round_trip_is_bit_exact() {
    let dir = tempfile::tempdir().unwrap();
    let tr = trajectory(13, 7);
    let p = dir.path().join("t.csv");
    tr.write_csv(&p).unwrap();
    let back = Trajectory::read_csv(&p).unwrap();
    assert_eq!(back, tr);
    assert_eq!(back.dof(), 7);
    assert!(std::fs::read_to_string(&p).unwrap().starts_with("t,q1,q2,"));
}

#[test]
fn demo_folder_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let demos: Vec<Demonstration> = (0..3)
        .map(|i| Demonstration {
            name: format!("demo_{i:03}"),
            scene: image(8, 6, i as u8),
            trajectory: trajectory(10, 3),
            task_params: Some(vec![i as f64 * 0.1, -0.5]),
        })
        .collect();
    write_demos(dir.path(), &demos).unwrap();
    let back = read_demos(dir.path()).unwrap();
    assert_eq!(back, demos);
}

fn err_text(e: Error) -> String {
    e.to_string()
}

#[test]
fn ragged_rows_are_rejected_with_line() {
    let e = Trajectory::parse_csv("t,q1,q2\n0,1,2\n1,2\n", Path::new("f.csv")).unwrap_err();
    assert!(matches!(e, Error::CsvRagged { line: 3, found: 2, expected: 3, .. }), "{e}");
    assert!(err_text(e).contains("f.csv"));
}

#[test]
fn nan_and_garbage_are_rejected() {
    let e = Trajectory::parse_csv("0,1\n1,NaN\n", Path::new("n.csv")).unwrap_err();
    assert!(matches!(e, Error::CsvNotFinite { line: 2, column: 2, .. }), "{e}");
    let e = Trajectory::parse_csv("0,1\n1,inf\n", Path::new("n.csv")).unwrap_err();
    assert!(matches!(e, Error::CsvNotFinite { .. }), "{e}");
    let e = Trajectory::parse_csv("0,1\n1,x2\n", Path::new("n.csv")).unwrap_err();
    assert!(matches!(e, Error::CsvNumber { line: 2, column: 2, .. }), "{e}");
    assert!(err_text(e).contains("`x2`"));
}

#[test]
fn degenerate_trajectories_are_rejected() {
    for text in ["t\n0\n1\n", "0,1\n", "0,1\n0,2\n", "1,1\n0,2\n", ""] {
        let e = Trajectory::parse_csv(text, Path::new("d.csv")).unwrap_err();
        assert!(matches!(e, Error::Trajectory { .. }), "{text:?}: {e}");
    }
}

#[test]
fn non_rgb_png_is_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("rgba.png");
    {
        let f = std::fs::File::create(&p).unwrap();
        let mut enc = png::Encoder::new(std::io::BufWriter::new(f), 2, 2);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        enc.write_header().unwrap().write_image_data(&[0u8; 16]).unwrap();
    }
    let e = SceneImage::read_png(&p).unwrap_err();
    assert!(matches!(e, Error::ImageFormat { .. }), "{e}");
    assert!(err_text(e).contains("rgba.png"));
    let junk = dir.path().join("junk.png");
    std::fs::write(&junk, b"not a png").unwrap();
    assert!(matches!(SceneImage::read_png(&junk).unwrap_err(), Error::PngDecode { .. }));
}

#[test]
fn inconsistent_demos_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let mk = |name: &str, w: usize| Demonstration {
        name: name.into(),
        scene: image(w, 4, 0),
        trajectory: trajectory(5, 2),
        task_params: None,
    };
    write_demos(dir.path(), &[mk("a", 4), mk("b", 5)]).unwrap();
    let e = read_demos(dir.path()).unwrap_err();
    assert!(matches!(e, Error::ImageSize { width: 5, expected_width: 4, .. }), "{e}");
    assert!(err_text(e).contains("scene.png"));

    let empty = tempfile::tempdir().unwrap();
    assert!(matches!(read_demos(empty.path()).unwrap_err(), Error::NoDemos { .. }));
    std::fs::create_dir(empty.path().join("x")).unwrap();
    let e = read_demos(empty.path()).unwrap_err();
    assert!(matches!(e, Error::Demo { .. }) && err_text(e).contains("scene.png"));
}

#[test]
fn bad_pixel_buffer_is_rejected() {
    assert!(matches!(
        SceneImage::new(2, 2, vec![0; 11]).unwrap_err(),
        Error::PixelBuffer { expected: 12, .. }
    ));
}
