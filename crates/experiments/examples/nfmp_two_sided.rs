//! Runs the multi-valued benchmark of issue 15 item 1 (`experiments::nfmp::two_sided`) at the
//! quick settings and prints its numbers; `CONTOUR=<file.png>` also writes the cost contour.
//! `cargo run --release -p experiments --example nfmp_two_sided` (`SEED`, `EPOCHS`, `SIZE`).

use experiments::nfmp::generate::Generator;
use experiments::nfmp::two_sided;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn env_f(name: &str) -> Option<f64> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (mut t, i) = two_sided::quick_configs();
    if let Some(e) = env_f("EPOCHS") {
        t.epochs = e as usize;
        t.c2f_scale = 1200.0 / e;
    }
    let size = env_f("SIZE").unwrap_or(64.0) as usize;
    let seed = env_f("SEED").unwrap_or(0.0) as u64;
    let mut path = nfmp::cost::PathConfig::default();
    if let Some(v) = env_f("PATH_LR") {
        path.lr = v;
    }
    if let Some(v) = env_f("PATH_ITERS") {
        path.iterations = v as usize;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let g = Generator::new()?;
    let r = two_sided::run(&g, size, &t, &i, &path, &mut rng)?;
    println!(
        "two-sided: {} epochs, {size}x{size} scenes, seed {seed}, path generation {} iterations at lr {}: training {:.1} s, inference {:.1} s, mean |c| on the training paths {:.4}",
        t.epochs, path.iterations, path.lr, r.train_seconds, r.infer_seconds, r.train_cost_on_paths
    );
    let mut reached = 0;
    let mut both = 0;
    let (mut own, mut init, mut ret, mut shape) = (0.0, 0.0, 0.0, 0.0);
    for (p, sides) in &r.scenes {
        let line: Vec<String> = sides
            .iter()
            .map(|s| {
                format!(
                    "{} {:.1}/{:.1} mm, shape {:.1} (init {:.1}, retrieval {:.1})",
                    if s.reached { "reached" } else { "MISSED" },
                    s.to_own * 1e3,
                    s.to_other * 1e3,
                    s.shape_to_own * 1e3,
                    s.init_to_own * 1e3,
                    s.retrieval_to_own * 1e3
                )
            })
            .collect();
        println!("scene ({:.3}, {:.3}): {}", p[0], p[1], line.join("; "));
        reached += sides.iter().filter(|s| s.reached).count();
        both += usize::from(sides.iter().all(|s| s.reached));
        for s in sides {
            own += s.to_own;
            shape += s.shape_to_own;
            init += s.init_to_own;
            ret += s.retrieval_to_own;
        }
    }
    let n = (2 * r.scenes.len()) as f64;
    println!(
        "sides reached {reached}/{}, scenes with both {both}/{}; mean distance to the own side's true path: generated {:.1} mm (shape {:.1} mm), initial path {:.1} mm, retrieval {:.1} mm",
        2 * r.scenes.len(),
        r.scenes.len(),
        own / n * 1e3,
        shape / n * 1e3,
        init / n * 1e3,
        ret / n * 1e3
    );
    if let Ok(path) = std::env::var("CONTOUR") {
        let dir = std::path::Path::new(&path);
        experiments::figure::write_files(dir, &r.contour.files("two_sided_cost")?)?;
    }
    Ok(())
}
