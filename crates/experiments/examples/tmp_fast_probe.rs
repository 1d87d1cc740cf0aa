use candle_core::Device;
use experiments::grasp::{ViewProtocol, observe};
use grasp_transfer::frames::perturb;
use grasp_transfer::parts::Part;
use grasp_transfer::{PartModel, TrainConfig, TransferConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn main() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let obj = sdf_data::generate(sdf_data::Category::Mug, &mut rng);
    let obs = observe(&obj, Part::Handle.kind(), &ViewProtocol::new(96), &mut rng).unwrap();
    let model = PartModel::new("handle", &TrainConfig::full(), &Device::Cpu).unwrap();
    let candidates = [perturb(&obs.world_from_part, &mut rng, 10.0, 0.01)];
    for (label, f) in [
        (
            "fast",
            Box::new(|_c: &mut TransferConfig| {}) as Box<dyn Fn(&mut TransferConfig)>,
        ),
        (
            "fast mesh0",
            Box::new(|c: &mut TransferConfig| c.mesh_resolution = 0),
        ),
        (
            "fast nofilter mesh0",
            Box::new(|c: &mut TransferConfig| {
                c.mesh_resolution = 0;
                c.filter_collisions = false;
            }),
        ),
        (
            "fast mesh24",
            Box::new(|c: &mut TransferConfig| c.mesh_resolution = 24),
        ),
        (
            "fast steps30",
            Box::new(|c: &mut TransferConfig| c.steps = 30),
        ),
        (
            "fast keep1",
            Box::new(|c: &mut TransferConfig| c.candidate_keep = 1),
        ),
        ("fast", Box::new(|_c: &mut TransferConfig| {})),
    ] {
        let mut cfg = TransferConfig::fast();
        f(&mut cfg);
        let t = std::time::Instant::now();
        let r = grasp_transfer::transfer(&model, &obs.cloud, &candidates, &cfg).unwrap();
        println!(
            "{label}: {:.2} s ({} grasps, top_k {}, mesh {})",
            t.elapsed().as_secs_f64(),
            r.grasps.len(),
            cfg.top_k,
            cfg.mesh_resolution
        );
    }
}
