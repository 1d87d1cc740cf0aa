//! Diagnostics of one transfer query (a developer tool, not part of the reproduction): loads a
//! trained part model, renders the evaluation's first held-out object of the part's first test
//! category exactly as `cargo xtask eval grasp-transfer` does (same seeds), and prints for the
//! exact ground-truth candidate, the perturbed candidate of the evaluation and the automatic
//! search (uniformly random or normal-aligned orientations; selection by loss only or with the
//! support rule): the wall-clock time, and per returned grasp its fit loss, errors, scale and
//! support.
//!
//! ```text
//! cargo run --release -p experiments --example search_probe -- MODEL_DIR PART [SEED] [REPEATS] [ONLY]
//! ```
//!
//! `PART` is `handle`, `rim` or `cuboid`; the quick transfer preset is used (`PROBE_PRESET=full`:
//! the official settings). `REPEATS` > 1
//! repeats the perturbed-candidate query and prints the median time (thread-setting checks:
//! run it with `CANDLE_NUM_THREADS=1` and `=2`); `ONLY` keeps the settings whose name contains it.
//! `PROBE_TRANSFER` holds `[transfer]` keys as TOML lines over the preset (e.g.
//! `PROBE_TRANSFER='search_centres = 16'`).

use std::time::Instant;

use experiments::grasp::{Observation, ViewProtocol, observe};
use grasp_transfer::frames::{grasp_rotation_error, perturb, translation_error};
use grasp_transfer::parts::Part;
use grasp_transfer::{TransferConfig, load_model, transfer};
use nalgebra::{Isometry3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Errors (mm, degrees) against the nearest frame equivalent under the object's rotational
/// symmetry about its vertical axis (rims of bodies of revolution: every point of the rim is
/// the same grasp), searched on a 0.5° grid by translation error.
fn symmetric_error(g: &Isometry3<f64>, obs: &Observation) -> (f64, f64) {
    let object_from_part = obs.world_from_object.inverse() * obs.world_from_part;
    (0..720)
        .map(|k| {
            let turn = Isometry3::rotation(Vector3::new(0.0, 0.0, k as f64 * 0.5f64.to_radians()));
            let f = obs.world_from_object * turn * object_from_part;
            (
                translation_error(g, &f) * 1e3,
                grasp_rotation_error(g, &f).to_degrees(),
            )
        })
        .fold((f64::INFINITY, 0.0), |a, b| if b.0 < a.0 { b } else { a })
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        return Err("usage: search_probe MODEL_DIR PART [SEED] [REPEATS]".into());
    }
    let model = load_model(std::path::Path::new(&args[1]), &candle_core::Device::Cpu)?;
    let part = Part::from_name(&args[2]).ok_or("part: handle, rim or cuboid")?;
    let seed: u64 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(0);
    let repeats: usize = args.get(4).map(|s| s.parse()).transpose()?.unwrap_or(1);
    let cat = part.test_categories()[0];
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_add(1_000 + 10 * part as u64));
    let obj = sdf_data::generate(cat, &mut rng);
    let obs = observe(&obj, part.kind(), &ViewProtocol::new(96), &mut rng)?;
    let perturbed = perturb(&obs.world_from_part, &mut rng, 10.0, 0.01);
    let mut cfg = match std::env::var("PROBE_PRESET").as_deref() {
        Ok("full") => TransferConfig::full(),
        _ => TransferConfig::quick(),
    };
    if let Ok(text) = std::env::var("PROBE_TRANSFER") {
        // `[transfer]` keys as TOML over the preset, e.g. `search_centres = 16`.
        let mut value = toml::Value::try_from(&cfg)?;
        let extra: toml::Table = text.parse()?;
        if let Some(table) = value.as_table_mut() {
            table.extend(extra);
        }
        cfg = value.try_into()?;
    }
    cfg.seed = seed;
    cfg.filter_collisions = false;
    cfg.mesh_resolution = 0;
    println!(
        "{} model on {} #0: {} points; CANDLE_NUM_THREADS={:?}, rayon threads {}",
        part.name(),
        cat.name(),
        obs.cloud.len(),
        std::env::var("CANDLE_NUM_THREADS").ok(),
        rayon::current_num_threads()
    );
    let truth = obs.world_from_part;
    let only: Option<&str> = args.get(5).map(|s| s.as_str());
    let (off, on) = ((0.0, 1.0), TransferConfig::quick().search_support);
    let settings: [(&str, Vec<Isometry3<f64>>, bool, (f64, f64)); 6] = [
        ("exact candidate", vec![truth], true, off),
        ("candidate ±10°, ±1 cm", vec![perturbed], true, off),
        (
            "automatic search, random orientations, loss only",
            vec![],
            false,
            off,
        ),
        (
            "automatic search, random orientations, support",
            vec![],
            false,
            on,
        ),
        (
            "automatic search, normal-aligned, loss only",
            vec![],
            true,
            off,
        ),
        (
            "automatic search, normal-aligned, support",
            vec![],
            true,
            on,
        ),
    ];
    for (name, cands, aligned, support) in settings {
        if only.is_some_and(|o| !name.contains(o)) {
            continue;
        }
        cfg.search_normal_aligned = aligned;
        cfg.search_support = support;
        let n = if name.starts_with("candidate") {
            repeats.max(1)
        } else {
            1
        };
        let mut times = Vec::new();
        let mut last = None;
        for _ in 0..n {
            let start = Instant::now();
            last = Some(transfer(&model, &obs.cloud, &cands, &cfg)?);
            times.push(start.elapsed().as_secs_f64());
        }
        times.sort_by(f64::total_cmp);
        let r = last.ok_or("no run")?;
        println!(
            "{name}: {} hypotheses, median {:.2} s over {n} run(s) (min {:.2} s)",
            r.hypotheses,
            times[times.len() / 2],
            times[0]
        );
        if let Some(g) = r.grasps.first() {
            let (st, sr) = symmetric_error(&g.world_from_gripper, &obs);
            println!(
                "SUMMARY part={} seed={seed} setting=\"{name}\" mm={:.1} deg={:.1} sym_mm={st:.1} sym_deg={sr:.1} support={} loss={:.3}",
                part.name(),
                translation_error(&g.world_from_gripper, &truth) * 1e3,
                grasp_rotation_error(&g.world_from_gripper, &truth).to_degrees(),
                g.support,
                g.fit_loss
            );
        }
        for (k, g) in r.grasps.iter().enumerate() {
            let scale = g
                .world_from_canonical
                .fixed_view::<3, 3>(0, 0)
                .determinant()
                .abs()
                .cbrt();
            println!(
                "  #{k}: loss {:8.3}  {:7.1} mm {:6.1}°  flipped {}  {:.1} mm per canonical unit, support {}",
                g.fit_loss,
                translation_error(&g.world_from_gripper, &truth) * 1e3,
                grasp_rotation_error(&g.world_from_gripper, &truth).to_degrees(),
                g.flipped,
                scale * 1e3,
                g.support
            );
        }
    }
    Ok(())
}
