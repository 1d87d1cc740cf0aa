//! `cargo xtask bench steps`: the four reference training/inference steps of
//! `docs/performance.md` (`mlp-step`, `hyper-sdf-step`, `grasp-fit-step`, `nfmp-step`), built
//! from `nf-core`'s public API with exactly the shapes of the peers' scripts
//! (`xtask/peers/torch_steps.py`, `xtask/peers/jax_steps.py`): forward + backward + Adam.
//!
//! Each case runs one warm-up step, then `--steps` timed steps (≥ 10); one JSON object per line
//! goes to `target/bench/steps.json` with the peers' fields `case`, `median_ms`, `min_ms`,
//! `gflop` plus `gflops` (at the median), `threads`, `path` (`plain` candle ops or `fused`
//! kernels of `nf_core::fused`) and `commit`.
//!
//! The `plain` path is candle's ops only: `nf_core::mlp_forward`,
//! `HyperNetwork::forward_plain`, `PositionalEncoding::forward_plain`, candle expressions for
//! the pose-and-scale map and the losses, and `nf_core::Adam`. The `fused` path replaces
//! every MLP with `nf_core::fused::fused_mlp`, every encoding with
//! `nf_core::fused::positional_encoding`, the hypernetwork heads' last layers with
//! `nf_core::fused::linear` (`HyperNetwork::forward`), the pose-and-scale map with
//! `nf_core::fused::pose_transform`, the MSE and clamped-L1 losses with
//! `nf_core::fused::{mse, clamped_l1}`, and Adam with `nf_core::FusedAdam`.
//! In both, the peers' se(3) exp comes from `lie::tensor::se3_exp_parts` (closed form with a
//! series near 0, the same map), and the small penalties (translation, codes, deformation)
//! are candle expressions.
//!
//! `--vs-peers` runs the peer scripts of `xtask/peers/` (PyTorch and/or JAX, whichever imports
//! in the peer python, see [`super::peers`]) alternately with the project's cases and prints the
//! ratio per case; `--series N` repeats the alternation N times per case and prints each
//! ratio's median with its range over the rounds. Without any peer it prints the ratio against
//! the PyTorch figures recorded in the design materials' performance notes, labelled as
//! figures measured earlier.

use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::VarMap;
use clap::Args;
use nf_core::{
    Adam, AdamConfig, FieldConfig, HyperNetworkConfig, MlpParams, ParamGroup, PositionalEncoding,
    hypernetwork, mlp_params, seeded_var_builder,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::peers::{self, PeerRecord};
use crate::util::{git_commit, workspace_root, write_atomic};

/// The case names, in the peers' order.
pub const CASES: [&str; 4] = ["mlp-step", "hyper-sdf-step", "grasp-fit-step", "nfmp-step"];

/// PyTorch 2.15 CPU medians (ms) recorded in the design materials' performance notes (not
/// this run).
const TORCH_RECORDED_MS: [(&str, f64); 4] = [
    ("mlp-step", 82.0),
    ("hyper-sdf-step", 600.0),
    ("grasp-fit-step", 313.0),
    ("nfmp-step", 512.0),
];

/// Options of `cargo xtask bench steps`.
#[derive(Args, Clone, Debug, Default)]
pub struct StepsArgs {
    /// Timed steps per case after one warm-up step (10 to 10000; default 10).
    #[arg(long, value_parser = crate::util::bounded(10, 10_000))]
    pub steps: Option<usize>,
    /// Only these cases (comma-separated); default all four.
    #[arg(long, value_delimiter = ',')]
    pub cases: Vec<String>,
    /// Which implementation: `plain` (candle ops), `fused` (nf_core::fused kernels), `both`
    /// (= `plain,fused`), `fused-head` (`fused` + `HeadAdam` for the training cases' hypernetworks) or a
    /// comma-separated list of these.
    /// Default `both`.
    #[arg(long)]
    pub path: Option<String>,
    /// Also run the peers' scripts (`xtask/peers/`: PyTorch / JAX, whichever imports)
    /// alternately and print the ratios.
    #[arg(long)]
    pub vs_peers: bool,
    /// Rounds of the alternation ours / peer per case (1 to 1000; default 1): each round times
    /// every path and then every peer, and each ratio is printed as the median over the rounds
    /// with its range.
    #[arg(long, value_parser = crate::util::bounded(1, 1000))]
    pub series: Option<usize>,
}

impl StepsArgs {
    /// Timed steps per case (`--steps`, default 10).
    fn steps(&self) -> usize {
        self.steps.unwrap_or(10)
    }
}

/// Implementation of a step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepPath {
    /// candle's plain ops and `nf_core::Adam`.
    Plain,
    /// `nf_core::fused` kernels: MLPs, encodings, pose map, losses and Adam.
    Fused,
    /// `Fused`, and in `hyper-sdf-step` and `nfmp-step` the hypernetwork heads' last-layer
    /// weights stepped by `nf_core::HeadAdam` inside the backward (no candle gradient
    /// for them).
    FusedHead,
}

impl StepPath {
    fn name(self) -> &'static str {
        match self {
            StepPath::Plain => "plain",
            StepPath::Fused => "fused",
            StepPath::FusedHead => "fused-head",
        }
    }
}

/// One timed case.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Record {
    /// Case name.
    pub case: String,
    /// Median step time.
    pub median_ms: f64,
    /// Fastest step.
    pub min_ms: f64,
    /// GFLOP per step (the peers' count: 3 × forward matmul FLOPs).
    pub gflop: f64,
    /// `gflop` / median.
    pub gflops: f64,
    /// Threads available to candle / rayon.
    pub threads: usize,
    /// `plain` or `fused`.
    pub path: String,
    /// Git commit of the tree.
    pub commit: String,
}

type StepFn = Box<dyn FnMut() -> candle_core::Result<()>>;

/// 2 Σ in·out over consecutive dims: forward FLOPs per point.
fn flops_per_point(dims: &[usize]) -> f64 {
    dims.windows(2).map(|w| 2.0 * (w[0] * w[1]) as f64).sum()
}

fn uniform(rng: &mut ChaCha8Rng, shape: &[usize], lo: f32, hi: f32) -> candle_core::Result<Tensor> {
    use rand::Rng;
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| rng.random_range(lo..hi)).collect();
    Tensor::from_vec(v, shape, &Device::Cpu)
}

fn normal(rng: &mut ChaCha8Rng, shape: &[usize], std: f32) -> candle_core::Result<Tensor> {
    use rand::Rng;
    // Box–Muller: two uniforms → one standard normal.
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n)
        .map(|_| {
            let u1: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
            let u2: f64 = rng.random::<f64>();
            ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32 * std
        })
        .collect();
    Tensor::from_vec(v, shape, &Device::Cpu)
}

/// The MLP over shared or generated params, by path.
fn run_mlp(path: StepPath, params: &MlpParams, x: &Tensor) -> candle_core::Result<Tensor> {
    match path {
        StepPath::Plain => nf_core::mlp_forward(params, x),
        StepPath::Fused | StepPath::FusedHead => {
            nf_core::fused::fused_mlp_chunked(params, x, chunk_rows())
        }
    }
}

/// Rows per chunk of the fused MLP: `NF_CORE_CHUNK_ROWS` if set to a positive number (a
/// tuning knob, read once), else nf-core's default.
fn chunk_rows() -> usize {
    static ROWS: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *ROWS.get_or_init(|| {
        std::env::var("NF_CORE_CHUNK_ROWS")
            .ok()
            .and_then(|v| v.trim().parse::<usize>().ok())
            .filter(|&n| n > 0)
            .unwrap_or(nf_core::fused::CHUNK_ROWS)
    })
}

/// Γ(x; α), by path.
fn encode(
    path: StepPath,
    enc: &PositionalEncoding,
    x: &Tensor,
    alpha: f64,
) -> candle_core::Result<Tensor> {
    match path {
        StepPath::Plain => enc.forward_plain(x, alpha),
        StepPath::Fused | StepPath::FusedHead => nf_core::fused::positional_encoding(enc, x, alpha),
    }
}

/// The hypernetwork's generated weights, by path (fused: the heads' last layers as
/// `nf_core::fused::linear`, no gradient for frozen weights).
fn generate(
    path: StepPath,
    hyper: &nf_core::HyperNetwork,
    z: &Tensor,
    head: Option<&nf_core::HeadAdam>,
) -> candle_core::Result<MlpParams> {
    match (path, head) {
        (StepPath::Plain, _) => hyper.forward_plain(z),
        (_, Some(h)) => hyper.forward_fused_adam(z, h),
        (StepPath::Fused | StepPath::FusedHead, None) => hyper.forward(z),
    }
}

/// `fused-head` only: Adam with learning rate `lr` inside the backward for the last-layer
/// weights of `hyper`'s heads.
fn head_adam(
    path: StepPath,
    hyper: &nf_core::HyperNetwork,
    lr: f64,
) -> candle_core::Result<Option<nf_core::HeadAdam>> {
    if path == StepPath::FusedHead {
        Ok(Some(nf_core::HeadAdam::new(
            hyper,
            AdamConfig::with_lr(lr),
        )?))
    } else {
        Ok(None)
    }
}

/// `vars` without the weights that `head` steps.
fn without_head(vars: Vec<Var>, head: Option<&nf_core::HeadAdam>) -> Vec<Var> {
    match head {
        Some(h) => {
            let ids: Vec<_> = h.vars().iter().map(|v| v.as_tensor().id()).collect();
            vars.into_iter()
                .filter(|v| !ids.contains(&v.as_tensor().id()))
                .collect()
        }
        None => vars,
    }
}

/// Mean squared error, by path.
fn mse(path: StepPath, pred: &Tensor, target: &Tensor) -> candle_core::Result<Tensor> {
    match path {
        StepPath::Plain => (pred - target)?.sqr()?.mean_all(),
        StepPath::Fused | StepPath::FusedHead => nf_core::fused::mse(pred, target),
    }
}

/// Adam over groups, by path.
enum Opt {
    Plain(Adam),
    Fused(nf_core::FusedAdam),
}

impl Opt {
    fn new(path: StepPath, groups: Vec<ParamGroup>) -> candle_core::Result<Self> {
        Ok(match path {
            StepPath::Plain => Opt::Plain(Adam::new(groups)?),
            StepPath::Fused | StepPath::FusedHead => Opt::Fused(nf_core::FusedAdam::new(groups)?),
        })
    }

    fn backward_step(&mut self, loss: &Tensor) -> candle_core::Result<()> {
        match self {
            Opt::Plain(a) => a.backward_step(loss),
            Opt::Fused(a) => a.backward_step(loss),
        }
    }
}

/// `mlp-step`: 3→256→256→256→1 ReLU, batch 16384, MSE, Adam lr 1e-4.
fn mlp_step(path: StepPath, rng: &mut ChaCha8Rng) -> candle_core::Result<(StepFn, f64)> {
    let dev = Device::Cpu;
    let dims = [3usize, 256, 256, 256, 1];
    let vm = VarMap::new();
    let vb = seeded_var_builder(&vm, rng, DType::F32, &dev);
    let params = mlp_params(&dims, vb)?;
    let x = uniform(rng, &[16384, 3], -1.0, 1.0)?;
    let y = (x.sqr()?.sum_keepdim(1)?.sqrt()? - 0.5)?;
    let mut opt = Opt::new(path, vec![ParamGroup::new(vm.all_vars(), 1e-4)])?;
    let gflop = 3.0 * 16384.0 * flops_per_point(&dims) / 1e9;
    let step = move || {
        let f = run_mlp(path, &params, &x)?;
        let loss = mse(path, &f, &y)?;
        opt.backward_step(&loss)
    };
    Ok((Box::new(step), gflop))
}

/// `hyper-sdf-step` (`train`) and `grasp-fit-step`: the grasp-transfer SDF model.
fn hyper_sdf_step(
    path: StepPath,
    train: bool,
    rng: &mut ChaCha8Rng,
) -> candle_core::Result<(StepFn, f64)> {
    let dev = Device::Cpu;
    let (n_inst, n_pts) = if train { (16, 2000) } else { (32, 1000) };
    let model_cfg = grasp_transfer::ModelConfig::full();
    let field_cfg = model_cfg.field_config();
    let sdf_dims = field_cfg.mlp_dims();
    let target = field_cfg.layer_dims();
    let vm = VarMap::new();
    let vb = seeded_var_builder(&vm, rng, DType::F32, &dev);
    let hyper = hypernetwork(&model_cfg.hyper_config(), &target, vb)?;
    // grasp-fit: the peers freeze the hypernetwork (`requires_grad_(False)`), so no gradient
    // is computed for it; the same here with a copy built from detached tensors.
    let hyper = if train {
        hyper
    } else {
        let frozen: std::collections::HashMap<String, Tensor> = vm
            .data()
            .lock()
            .map_err(|_| candle_core::Error::Msg("poisoned varmap".into()))?
            .iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().detach()))
            .collect();
        let vb = candle_nn::VarBuilder::from_tensors(frozen, DType::F32, &dev);
        hypernetwork(&model_cfg.hyper_config(), &target, vb)?
    };
    let x = uniform(rng, &[n_inst, n_pts, 3], -0.5, 0.5)?;
    let y = (x.sqr()?.sum_keepdim(2)?.sqrt()? - 0.3)?;
    let y_clamped = y.clamp(-0.5f32, 0.5f32)?;
    let z = Var::from_tensor(&normal(rng, &[n_inst, 128], 0.01)?)?;
    let xi = Var::zeros((n_inst, 6), DType::F32, &dev)?;
    let s = Var::ones((n_inst, if train { 3 } else { 1 }), DType::F32, &dev)?;
    // fused-head (training only): the heads' last-layer weights are stepped inside the
    // backward by `HeadAdam` with the hypernetwork group's settings, the rest by FusedAdam.
    let head = if train {
        head_adam(path, &hyper, 1e-4)?
    } else {
        None
    };
    // The frozen grasp-fit hypernetwork has no variables.
    let hyper_vars = if train {
        without_head(hyper.vars()?, head.as_ref())
    } else {
        vec![]
    };
    let groups = if train {
        vec![
            ParamGroup::new(hyper_vars, 1e-4),
            ParamGroup::new(vec![z.clone()], 1e-4),
            ParamGroup::new(vec![xi.clone(), s.clone()], 1e-3),
        ]
    } else {
        vec![ParamGroup {
            vars: vec![z.clone(), xi.clone(), s.clone()],
            config: AdamConfig::with_lr(1e-2),
        }]
    };
    let mut opt = Opt::new(path, groups)?;
    let enc = PositionalEncoding::new(3, 5);
    let step = move || {
        let (r, t) = lie::tensor::se3_exp_parts(xi.as_tensor())?;
        // x' = (R x + t) · s, per instance.
        let xp = match path {
            StepPath::Plain => x
                .matmul(&r.transpose(1, 2)?)?
                .broadcast_add(&t.unsqueeze(1)?)?
                .broadcast_mul(&s.as_tensor().unsqueeze(1)?)?,
            StepPath::Fused | StepPath::FusedHead => {
                nf_core::fused::pose_transform(&x, &r, &t, s.as_tensor())?
            }
        };
        let feats = encode(path, &enc, &xp, 5.0)?;
        let generated = generate(path, &hyper, z.as_tensor(), head.as_ref())?;
        let f = run_mlp(path, &generated, &feats)?;
        let l_sdf = match path {
            StepPath::Plain => (f.clamp(-0.5f32, 0.5f32)? - &y_clamped)?
                .abs()?
                .mean_all()?,
            StepPath::Fused | StepPath::FusedHead => {
                nf_core::fused::clamped_l1(&f, &y_clamped, 0.5)?
            }
        };
        let l_sdf = (l_sdf * 3e3)?;
        let tn = t.sqr()?.sum(1)?.sqrt()?;
        let far = tn.ge(0.5)?;
        let l_t = far.where_cond(&(&tn * 100.0)?, &tn)?.mean_all()?;
        let l_z = (z.as_tensor().sqr()?.mean_all()? * 1e4)?;
        let loss = ((l_sdf + l_z)? + l_t)?;
        opt.backward_step(&loss)
    };
    let hyper_flop: f64 = 2.0
        * n_inst as f64
        * target
            .iter()
            .flat_map(|&(i, o)| [i * o, o])
            .map(|numel| (128 * 256 + 256 * 256 + 256 * numel) as f64)
            .sum::<f64>();
    let gflop = 3.0 * ((n_inst * n_pts) as f64 * flops_per_point(&sdf_dims) + hyper_flop) / 1e9;
    Ok((Box::new(step), gflop))
}

/// `nfmp-step`: deformation (L = 2) + template (L = 8) image field, motion field 1→6 (L = 8).
fn nfmp_step(path: StepPath, rng: &mut ChaCha8Rng) -> candle_core::Result<(StepFn, f64)> {
    let dev = Device::Cpu;
    let (n_scene, n_pix, n_t) = (3usize, 8192usize, 100usize);
    // The peers use plain (not Lipschitz-normalised) MLPs here.
    let dims = |din: usize, dout: usize, l: usize| FieldConfig {
        in_dim: din,
        out_dim: dout,
        hidden: vec![256; 4],
        n_bands: l,
        lipschitz: false,
    };
    let (def_cfg, mp_cfg, tpl_cfg) = (dims(2, 2, 2), dims(1, 6, 8), dims(2, 3, 8));
    let vm = VarMap::new();
    let vb = seeded_var_builder(&vm, rng, DType::F32, &dev);
    // Method B's heads (spec `method-nfmp.md` §2.2): 128 → 64 → 64 → 64 → numel.
    let hcfg = HyperNetworkConfig {
        latent_dim: 128,
        hidden: vec![64; 3],
    };
    let hdef = hypernetwork(&hcfg, &def_cfg.layer_dims(), vb.pp("hdef"))?;
    let hmp = hypernetwork(&hcfg, &mp_cfg.layer_dims(), vb.pp("hmp"))?;
    let tpl = mlp_params(&tpl_cfg.mlp_dims(), vb.pp("tpl"))?;
    let codes = Var::from_tensor(&normal(rng, &[n_scene, 128], 0.01)?)?;
    let px = uniform(rng, &[n_scene, n_pix, 2], -0.5, 0.5)?;
    let rgb = uniform(rng, &[n_scene, n_pix, 3], -0.5, 0.5)?;
    let tt: Vec<f32> = (0..n_t)
        .map(|i| -0.5 + i as f32 / (n_t - 1) as f32)
        .collect();
    let tt = Tensor::from_vec(tt, (1, n_t, 1), &dev)?
        .broadcast_as((n_scene, n_t, 1))?
        .contiguous()?;
    let q = normal(rng, &[n_scene, n_t, 6], 1.0)?;
    // fused-head: the last-layer weights of both hypernetworks stepped inside the backward.
    let (head_def, head_mp) = (head_adam(path, &hdef, 1e-3)?, head_adam(path, &hmp, 1e-3)?);
    let mut net_vars = without_head(hdef.vars()?, head_def.as_ref());
    net_vars.extend(without_head(hmp.vars()?, head_mp.as_ref()));
    net_vars.extend(
        tpl.tensors()
            .iter()
            .map(nf_core::var_of)
            .collect::<candle_core::Result<Vec<_>>>()?,
    );
    let mut opt = Opt::new(
        path,
        vec![
            ParamGroup::new(net_vars, 1e-3),
            ParamGroup::new(vec![codes.clone()], 1e-4),
        ],
    )?;
    let (enc_def, enc_tpl, enc_mp) = (def_cfg.encoding(), tpl_cfg.encoding(), mp_cfg.encoding());
    let gflop = 3.0
        * ((n_scene * n_pix) as f64
            * (flops_per_point(&def_cfg.mlp_dims()) + flops_per_point(&tpl_cfg.mlp_dims()))
            + (n_scene * n_t) as f64 * flops_per_point(&mp_cfg.mlp_dims()))
        / 1e9;
    let step = move || {
        let c = codes.as_tensor();
        let dx = run_mlp(
            path,
            &generate(path, &hdef, c, head_def.as_ref())?,
            &encode(path, &enc_def, &px, 2.0)?,
        )?;
        let warped = (&px + &dx)?.reshape((n_scene * n_pix, 2))?;
        let col = run_mlp(path, &tpl, &encode(path, &enc_tpl, &warped, 8.0)?)?
            .reshape((n_scene, n_pix, 3))?;
        let qp = run_mlp(
            path,
            &generate(path, &hmp, c, head_mp.as_ref())?,
            &encode(path, &enc_mp, &tt, 8.0)?,
        )?;
        let l_rgb = (mse(path, &col, &rgb)? * 3e4)?;
        let l_q = (mse(path, &qp, &q)? * 1e5)?;
        let l_dx = (((dx.sqr()?.sum(2)? + 1e-12)?.sqrt()?.mean_all()?) * 0.1)?;
        let l_c = (c.sqr()?.mean_all()? * 1e6)?;
        let loss = (((l_rgb + l_q)? + l_dx)? + l_c)?;
        opt.backward_step(&loss)
    };
    Ok((Box::new(step), gflop))
}

fn build(case: &str, path: StepPath) -> anyhow::Result<(StepFn, f64)> {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let r = match case {
        "mlp-step" => mlp_step(path, &mut rng),
        "hyper-sdf-step" => hyper_sdf_step(path, true, &mut rng),
        "grasp-fit-step" => hyper_sdf_step(path, false, &mut rng),
        "nfmp-step" => nfmp_step(path, &mut rng),
        other => anyhow::bail!("unknown step case `{other}` (known: {})", CASES.join(", ")),
    };
    r.with_context(|| format!("building case {case} ({})", path.name()))
}

/// Times one case: one warm-up step, then `steps` timed steps.
pub fn time_case(case: &str, path: StepPath, steps: usize, commit: &str) -> anyhow::Result<Record> {
    let (mut step, gflop) = build(case, path)?;
    step().with_context(|| format!("warm-up step of {case}"))?;
    let mut ts = Vec::with_capacity(steps);
    for _ in 0..steps {
        let t0 = Instant::now();
        step().with_context(|| format!("step of {case}"))?;
        ts.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    ts.sort_by(f64::total_cmp);
    let median_ms = ts[ts.len() / 2];
    Ok(Record {
        case: case.to_string(),
        median_ms,
        min_ms: ts[0],
        gflop,
        gflops: gflop / (median_ms / 1e3),
        threads: candle_core::utils::get_num_threads(),
        path: path.name().to_string(),
        commit: commit.to_string(),
    })
}

fn print_table(records: &[Record]) {
    println!(
        "{:<16} {:<6} {:>10} {:>10} {:>8} {:>9} {:>7}",
        "case", "path", "median_ms", "min_ms", "gflop", "gflop/s", "threads"
    );
    for r in records {
        println!(
            "{:<16} {:<6} {:>10.1} {:>10.1} {:>8.2} {:>9.1} {:>7}",
            r.case, r.path, r.median_ms, r.min_ms, r.gflop, r.gflops, r.threads
        );
    }
}

/// `cargo xtask bench steps`.
pub fn run(args: &StepsArgs) -> anyhow::Result<()> {
    // `--steps` is bounded to 10..=10000 by its parser.
    let steps = args.steps();
    let cases: Vec<String> = if args.cases.is_empty() {
        CASES.iter().map(|s| s.to_string()).collect()
    } else {
        args.cases.clone()
    };
    for c in &cases {
        if !CASES.contains(&c.as_str()) {
            anyhow::bail!("unknown step case `{c}` (known: {})", CASES.join(", "));
        }
    }
    let paths = match args.path.as_deref().unwrap_or("both") {
        "plain" => vec![StepPath::Plain],
        "fused" => vec![StepPath::Fused],
        "both" => vec![StepPath::Plain, StepPath::Fused],
        list => list
            .split(',')
            .map(|p| match p.trim() {
                "plain" => Ok(StepPath::Plain),
                "fused" => Ok(StepPath::Fused),
                "fused-head" => Ok(StepPath::FusedHead),
                other => anyhow::bail!(
                    "--path `{other}`: expected plain, fused, fused-head, both or a comma-separated list"
                ),
            })
            .collect::<anyhow::Result<Vec<_>>>()?,
    };
    let commit = git_commit();
    let threads = candle_core::utils::get_num_threads();
    let series = args.series.unwrap_or(1);
    let peer_names = if args.vs_peers {
        peers::available()
    } else {
        vec![]
    };
    if args.vs_peers {
        if peer_names.is_empty() {
            println!(
                "no peer installed (neither `import torch` nor `import jax` works in `{}`; see \
                 xtask/peers/README.md); ratios below are against PyTorch figures MEASURED \
                 EARLIER (the design materials' performance notes), not in this run",
                peers::python()
            );
        } else {
            println!(
                "peers in this run: {} (via `{}`), alternating with ours, {series} round(s) per case",
                peer_names.join(", "),
                peers::python()
            );
        }
    }
    // One entry per (case, path, round) and (case, peer, round).
    let mut records: Vec<(usize, Record)> = Vec::new();
    let mut peer_records: Vec<(usize, String, PeerRecord)> = Vec::new();
    for case in &cases {
        // Alternate: ours (each path), then each peer, case by case, `series` times.
        for round in 0..series {
            for &p in &paths {
                let r = time_case(case, p, steps, &commit)?;
                eprintln!(
                    "[{}/{series}] {} {}: median {:.1} ms",
                    round + 1,
                    r.case,
                    r.path,
                    r.median_ms
                );
                records.push((round, r));
            }
            for peer in &peer_names {
                match peers::run(peer, case, steps, threads) {
                    Ok(r) => {
                        eprintln!(
                            "[{}/{series}] {peer} {}: median {:.1} ms",
                            round + 1,
                            r.case,
                            r.median_ms
                        );
                        peer_records.push((round, peer.to_string(), r));
                    }
                    Err(e) => eprintln!("peer {peer} {case}: {e:#}"),
                }
            }
        }
    }
    let ours: Vec<Record> = records.iter().map(|(_, r)| r.clone()).collect();
    print_table(&ours);
    let mut lines = String::new();
    for (round, r) in &records {
        let mut v = serde_json::to_value(r)?;
        v["round"] = serde_json::json!(round);
        lines.push_str(&serde_json::to_string(&v)?);
        lines.push('\n');
    }
    for (round, peer, r) in &peer_records {
        let v = serde_json::json!({
            "case": r.case, "median_ms": r.median_ms, "min_ms": r.min_ms,
            "peer": peer, "threads": threads, "commit": commit, "round": round,
        });
        lines.push_str(&serde_json::to_string(&v)?);
        lines.push('\n');
    }
    let out = workspace_root().join("target/bench/steps.json");
    std::fs::create_dir_all(out.parent().unwrap_or(Path::new(".")))?;
    write_atomic(&out, lines.as_bytes())?;
    println!("wrote {}", out.display());
    if args.vs_peers {
        print_ratios(&cases, &paths, &records, &peer_records, &peer_names, series);
    }
    Ok(())
}

/// Median of `v` (sorted in place; NaN when empty).
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// Prints ours / peer per case, path and peer: the median over the rounds of the per-round
/// ratio (ours and the peer timed one after the other), with its range.
fn print_ratios(
    cases: &[String],
    paths: &[StepPath],
    records: &[(usize, Record)],
    peer_records: &[(usize, String, PeerRecord)],
    peer_names: &[&str],
    series: usize,
) {
    println!();
    println!(
        "{:<16} {:<10} {:>10} {:<26} {:>10} {:>7} {:>15} {:>6}",
        "case", "path", "ours_ms", "peer", "peer_ms", "ratio", "ratio range", "rounds"
    );
    for case in cases {
        for p in paths {
            let ours: Vec<(usize, f64)> = records
                .iter()
                .filter(|(_, r)| &r.case == case && r.path == p.name())
                .map(|(k, r)| (*k, r.median_ms))
                .collect();
            let mut ours_ms: Vec<f64> = ours.iter().map(|o| o.1).collect();
            let ours_med = median(&mut ours_ms);
            if peer_names.is_empty()
                && let Some((_, t)) = TORCH_RECORDED_MS.iter().find(|(c, _)| c == case)
            {
                println!(
                    "{:<16} {:<10} {:>10.1} {:<26} {:>10.1} {:>7.2} {:>15} {:>6}",
                    case,
                    p.name(),
                    ours_med,
                    "torch (recorded earlier)",
                    t,
                    ours_med / t,
                    "-",
                    ours.len()
                );
            }
            for peer in peer_names {
                let theirs: Vec<(usize, f64)> = peer_records
                    .iter()
                    .filter(|(_, n, r)| n == peer && &r.case == case)
                    .map(|(k, _, r)| (*k, r.median_ms))
                    .collect();
                let mut ratios: Vec<f64> = ours
                    .iter()
                    .filter_map(|(k, o)| theirs.iter().find(|(j, _)| j == k).map(|(_, t)| o / t))
                    .collect();
                if ratios.is_empty() {
                    continue;
                }
                let mut theirs_ms: Vec<f64> = theirs.iter().map(|t| t.1).collect();
                let lo = ratios.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = ratios.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let n = ratios.len();
                println!(
                    "{:<16} {:<10} {:>10.1} {:<26} {:>10.1} {:>7.2} {:>15} {:>6}",
                    case,
                    p.name(),
                    ours_med,
                    format!("{peer} (this run)"),
                    median(&mut theirs_ms),
                    median(&mut ratios),
                    format!("{lo:.2}-{hi:.2}"),
                    n
                );
            }
        }
    }
    println!(
        "ratio = median over {series} round(s) of ours / peer median step time, each round timing \
         ours and then the peer (<= 1.0: ours is as fast or faster)"
    );
}
