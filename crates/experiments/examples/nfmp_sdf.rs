//! Runs the SDF-scene benchmark of issue 15 item 2 (`experiments::nfmp::sdf_scenes`) at the
//! quick settings with the deviations switchable, and prints its numbers:
//! `cargo run --release -p experiments --example nfmp_sdf -- <out dir>` (`SEED`, `W_CODE`
//! for the code weight, `START_LOGIT` for the scene fit's start, 0 = the official uniform
//! start).

use experiments::nfmp::generate::Generator;
use experiments::nfmp::sdf_scenes;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn env_f(name: &str) -> Option<f64> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args()
        .nth(1)
        .ok_or("usage: nfmp_sdf <out dir> (meshes are written there)")?;
    let mut cfg = sdf_scenes::size_configs(experiments::Size::Quick);
    if let Some(v) = env_f("W_CODE") {
        cfg.train.w_code = v;
    }
    if let Some(v) = env_f("START_LOGIT") {
        cfg.fit.start_logit = v;
    }
    let seed = env_f("SEED").unwrap_or(0.0) as u64;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let g = Generator::new()?;
    let r = sdf_scenes::run(&g, &cfg, std::path::Path::new(&out), &mut rng, &mut |s| {
        eprintln!("{s}")
    })?;
    println!(
        "sdf scenes: seed {seed}, code weight {:e}, start logit {}:",
        cfg.train.w_code, cfg.fit.start_logit
    );
    for m in &r.test_scores {
        println!(
            "  {}: {:.2}° mean, {:.2}° worst",
            m.method, m.mean_deg, m.worst_deg
        );
    }
    println!(
        "  training scenes {:.2}°; one-hot {} of 16; sdf error train {:.1} mm, unseen fitted {:.1} mm, retrieved {:.1} mm; meshes {:.1} mm; final losses {:?}",
        r.train_score.mean_deg,
        r.test_one_hot,
        r.train_sdf_error * 1e3,
        r.test_sdf_error[0] * 1e3,
        r.test_sdf_error[1] * 1e3,
        r.mesh_mean_abs_sdf * 1e3,
        r.train_losses_every_50.last()
    );
    Ok(())
}
