//! The `thesis` reproduction: the thesis' figures for the shared parts of `nf-core`
//! (spectral bias, Fig. 2.2; coarse-to-fine pose alignment, Fig. 2.3).
//!
//! Writes `<out>/thesis/REPORT.md`, `thesis.json` (config, seed, commit, timings, every measured
//! number) and the figures (`crate::figure`): for each of the two, its pictures as an SVG of PNG
//! panels, and its curves as SVG plots with their data as CSV. Both images are drawn
//! procedurally (no download): a synthetic test image for Fig. 2.2 and a hand-drawn "6" glyph
//! in place of the thesis' MNIST sixes for Fig. 2.3.

pub mod align;
pub mod image;
pub mod spectral;

use std::fmt::Write as _;
use std::time::Instant;

use serde::Serialize;

use crate::figure::{
    Axis, BarChart, LinePlot, Picture, PictureGrid, PictureRow, Series, write_files,
};
use crate::{Outcome, Progress, Reproduction, Result, Size};
pub use align::{AlignBaseline, AlignConfig, AlignImages, AlignVariant};
pub use image::Image;
pub use spectral::{SpectralConfig, SpectralVariant};

/// Both experiments' settings for one size (one file `presets/thesis-<size>.toml`).
#[derive(Clone, Debug, Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThesisConfig {
    /// Fig. 2.2: spectral bias.
    pub spectral: SpectralConfig,
    /// Fig. 2.3: coarse-to-fine alignment.
    pub align: AlignConfig,
}

/// The TOML text of the preset of each size, `presets/thesis-{smoke,quick,full}.toml`.
pub fn config_text(size: Size) -> &'static str {
    match size {
        Size::Smoke => include_str!("../presets/thesis-smoke.toml"),
        Size::Quick => include_str!("../presets/thesis-quick.toml"),
        Size::Full => include_str!("../presets/thesis-full.toml"),
    }
}

/// The repository path of the preset file of each size.
pub fn config_file(size: Size) -> String {
    let name = format!("{size:?}").to_lowercase();
    format!("crates/experiments/presets/thesis-{name}.toml")
}

/// The configuration of each size, parsed from its embedded preset file.
pub fn config(size: Size) -> ThesisConfig {
    // The shipped files are checked by the tests below; a failure is a build error.
    toml::from_str(config_text(size)).unwrap_or_else(|e| {
        panic!(
            "the shipped preset {} does not parse: {e}",
            config_file(size)
        )
    })
}

/// Everything the JSON records.
#[derive(Serialize)]
struct Record<'a> {
    mode: String,
    seed: u64,
    git_commit: String,
    config: &'a ThesisConfig,
    preset_file: serde_json::Value,
    #[serde(skip)]
    config_label: String,
    timings_s: Timings,
    spectral_bias: &'a [SpectralVariant],
    alignment_baseline: &'a AlignBaseline,
    alignment: &'a [AlignVariant],
}

#[derive(Serialize)]
struct Timings {
    spectral_bias: f64,
    alignment: f64,
    total: f64,
}

/// A variant counts as aligned below these mean per-copy errors.
const ALIGNED_ROT_DEG: f64 = 2.0;
/// See [`ALIGNED_ROT_DEG`].
const ALIGNED_TRANS_PX: f64 = 0.5;

/// Fig. 2.2's pictures: the target and each variant's fit, captioned with its PSNR.
fn spectral_figure(images: &[Image], results: &[SpectralVariant]) -> PictureGrid {
    let size = images[0].width;
    let captions = std::iter::once("target".to_string()).chain(
        results
            .iter()
            .map(|r| format!("{}: {:.2} dB", r.name, r.psnr_db)),
    );
    PictureGrid {
        title: "Spectral bias: one image fitted by the same ReLU MLP".into(),
        scale: (128 / size).max(1),
        rows: vec![PictureRow {
            caption: String::new(),
            pictures: captions
                .zip(images)
                .map(|(caption, img)| Picture {
                    caption,
                    image: img.to_rgb8(),
                })
                .collect(),
        }],
    }
}

/// Fig. 2.2's training curves: PSNR of the fit against the Adam step, one curve per variant.
fn spectral_curves(results: &[SpectralVariant]) -> LinePlot {
    LinePlot {
        title: "Spectral bias: PSNR during training".into(),
        x: Axis::linear("Adam step (full batch)"),
        y: Axis::linear("PSNR (dB)"),
        series: results
            .iter()
            .map(|r| {
                let pts = r.psnr_curve.iter().map(|&(k, db)| (k as f64, db)).collect();
                Series::new(r.name.clone(), pts)
            })
            .collect(),
    }
}

/// Fig. 2.3's pictures: the targets, then per variant its reconstructions and its codes
/// rendered with the poses removed, at most `max_cols` copies per row.
fn align_figure(images: &AlignImages, results: &[AlignVariant], max_cols: usize) -> PictureGrid {
    let size = images.targets[0].width;
    let row = |caption: String, imgs: &[Image]| PictureRow {
        caption,
        pictures: imgs
            .iter()
            .take(max_cols)
            .map(|img| Picture {
                caption: String::new(),
                image: img.to_rgb8(),
            })
            .collect(),
    };
    let mut rows = vec![row("observed copies (targets)".into(), &images.targets)];
    for (v, r) in results.iter().enumerate() {
        rows.push(row(
            format!(
                "{}: reconstructions (rotation error {:.1}°, translation error {:.2} px, PSNR {:.1} dB)",
                r.name, r.rotation_error_deg, r.translation_error_px, r.reconstruction_psnr_db
            ),
            &images.reconstructions[v],
        ));
        rows.push(row(
            format!(
                "{}: same codes, poses removed (aligned: all one upright 6)",
                r.name
            ),
            &images.canonical[v],
        ));
    }
    PictureGrid {
        title: "Coarse-to-fine pose alignment".into(),
        scale: (64 / size).max(1),
        rows,
    }
}

/// Fig. 2.3's training curves: the reconstruction loss against the Adam step.
fn align_curves(results: &[AlignVariant]) -> LinePlot {
    LinePlot {
        title: "Pose alignment: reconstruction loss during training".into(),
        x: Axis::linear("Adam step"),
        y: Axis::log("reconstruction MSE (intensity², log scale)"),
        series: results
            .iter()
            .map(|r| {
                let pts = r.loss_curve.iter().map(|&(k, l)| (k as f64, l)).collect();
                Series::new(r.name.clone(), pts)
            })
            .collect(),
    }
}

/// Fig. 2.3's per-copy rotation errors, one bar per variant and copy.
fn align_errors(results: &[AlignVariant]) -> BarChart {
    let n = results
        .iter()
        .map(|r| r.per_copy_rotation_error_deg.len())
        .max()
        .unwrap_or(0);
    BarChart {
        title: "Pose alignment: rotation error of each copy after training".into(),
        x_label: "copy (index)".into(),
        categories: (0..n).map(|i| i.to_string()).collect(),
        y_label: "rotation error (°)".into(),
        series: results
            .iter()
            .map(|r| (r.name.clone(), r.per_copy_rotation_error_deg.clone()))
            .collect(),
    }
}

/// Runs both figures and writes the report into `<out_root>/thesis/`.
pub fn reproduce(ctx: &Reproduction, progress: Progress) -> Result<Outcome> {
    let total = Instant::now();
    let run: crate::config::RunConfig<ThesisConfig> = crate::config::run_config(
        &config_file(ctx.size),
        config_text(ctx.size),
        ctx.config.as_deref(),
    )?;
    let cfg = run.value.clone();
    let dir = ctx.out_root.join("thesis");

    let t = Instant::now();
    let (spectral, spectral_images) = spectral::run(&cfg.spectral, ctx.seed, progress)?;
    let spectral_s = t.elapsed().as_secs_f64();
    let mut files = spectral_figure(&spectral_images, &spectral).files("fig2_2_spectral_bias")?;
    files.extend(spectral_curves(&spectral).files("fig2_2_psnr")?);

    let t = Instant::now();
    let (baseline, align, align_images) = align::run(&cfg.align, ctx.seed, progress)?;
    let align_s = t.elapsed().as_secs_f64();
    files.extend(align_figure(&align_images, &align, 8).files("fig2_3_coarse_to_fine")?);
    files.extend(align_curves(&align).files("fig2_3_loss")?);
    files.extend(align_errors(&align).files("fig2_3_rotation_errors")?);
    write_files(&dir, &files)?;

    let timings = Timings {
        spectral_bias: spectral_s,
        alignment: align_s,
        total: total.elapsed().as_secs_f64(),
    };
    let record = Record {
        mode: format!("{:?}", ctx.size).to_lowercase(),
        seed: ctx.seed,
        git_commit: ctx.commit.clone(),
        config: &cfg,
        preset_file: run.record.clone(),
        config_label: run.label.clone(),
        timings_s: timings,
        spectral_bias: &spectral,
        alignment_baseline: &baseline,
        alignment: &align,
    };
    let json = serde_json::to_vec_pretty(&record)?;
    nf_io::write_atomic(&dir.join("thesis.json"), &json)?;

    let report = report_markdown(&record);
    let report_path = dir.join("REPORT.md");
    nf_io::write_atomic(&report_path, report.as_bytes())?;

    let psnrs: Vec<String> = spectral
        .iter()
        .map(|r| format!("{} {:.1}", r.name, r.psnr_db))
        .collect();
    let aligns: Vec<String> = align
        .iter()
        .map(|r| {
            format!(
                "{} {:.1}°/{:.1}px/{:.1}dB",
                r.name, r.rotation_error_deg, r.translation_error_px, r.reconstruction_psnr_db
            )
        })
        .collect();
    let summary = format!(
        "spectral PSNR dB: {}; alignment rot/trans/recon: {}",
        psnrs.join(", "),
        aligns.join(", ")
    );
    Ok(Outcome {
        report: report_path,
        summary,
        results: serde_json::to_value(&record)?,
    })
}

/// The spectral-bias section of the report.
fn spectral_section(s: &mut String, r: &Record) {
    let c = r.config;
    let _ = writeln!(s, "## Spectral bias (thesis Fig. 2.2)\n");
    let sc = &c.spectral;
    let _ = writeln!(
        s,
        "One procedurally drawn {0}×{0} RGB image (gradient, soft blob, sharp shapes, a chirped grating, a checkerboard) fitted by the same ReLU MLP (hidden {1:?}, {2} full-batch Adam steps, lr {3}) on raw coordinates and with positional encodings Γ(x) of L bands (`nf_core::Field`, all bands on).\n",
        sc.size, sc.hidden, sc.steps, sc.lr
    );
    let _ = writeln!(s, "![spectral bias](fig2_2_spectral_bias.svg)\n");
    let _ = writeln!(
        s,
        "![PSNR during training](fig2_2_psnr.svg) (data: [fig2_2_psnr.csv](fig2_2_psnr.csv))\n"
    );
    let _ = writeln!(s, "| variant | L | parameters | PSNR (dB) | time (s) |");
    let _ = writeln!(s, "|---|---|---|---|---|");
    for v in r.spectral_bias {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.2} | {:.1} |",
            v.name, v.n_bands, v.n_params, v.psnr_db, v.seconds
        );
    }
    let ordered = r
        .spectral_bias
        .windows(2)
        .all(|w| w[1].psnr_db > w[0].psnr_db);
    let _ = writeln!(
        s,
        "\nThe thesis' claim is that without an encoding the field learns only the low frequencies, and that higher-frequency encodings capture more detail. In this run PSNR {} with the encoding's highest frequency ({}).\n",
        if ordered {
            "rises"
        } else {
            "does **not** rise monotonically"
        },
        r.spectral_bias
            .iter()
            .map(|v| format!("{} {:.2} dB", v.name, v.psnr_db))
            .collect::<Vec<_>>()
            .join(" → ")
    );
}

/// The report's check of the thesis' alignment claim, variant by variant.
fn alignment_claim(s: &mut String, r: &Record) {
    let find = |name: &str| r.alignment.iter().find(|v| v.name == name);
    if let (Some(none), Some(high), Some(c2f)) = (
        find("no encoding"),
        find("high frequency"),
        find("coarse-to-fine"),
    ) {
        let aligned = |v: &AlignVariant| {
            v.rotation_error_deg < ALIGNED_ROT_DEG && v.translation_error_px < ALIGNED_TRANS_PX
        };
        let yes = |b: bool| if b { "yes" } else { "**no**" };
        let smooth = none.reconstruction_psnr_db < high.reconstruction_psnr_db
            && none.reconstruction_psnr_db < c2f.reconstruction_psnr_db;
        let best = c2f.reconstruction_psnr_db >= high.reconstruction_psnr_db
            && c2f.reconstruction_psnr_db >= none.reconstruction_psnr_db;
        let _ = writeln!(
            s,
            "\nThe thesis' claim, checked part by part (a variant counts as *aligned* when its rotation error is below {ALIGNED_ROT_DEG}° and its translation error below {ALIGNED_TRANS_PX} px):\n"
        );
        let _ = writeln!(
            s,
            "- no encoding aligns but reconstructs overly smoothly (lowest PSNR): aligned {}, lowest PSNR {}",
            yes(aligned(none)),
            yes(smooth)
        );
        let _ = writeln!(
            s,
            "- the high-frequency encoding fails to align: {}",
            yes(!aligned(high))
        );
        let _ = writeln!(
            s,
            "- coarse-to-fine aligns and reconstructs best: aligned {}, best PSNR {}",
            yes(aligned(c2f)),
            yes(best)
        );
        let stuck = |v: &AlignVariant| {
            v.per_copy_rotation_error_deg
                .iter()
                .filter(|&&e| e >= ALIGNED_ROT_DEG)
                .count()
        };
        let _ = writeln!(
            s,
            "\nCopies left with a rotation error of {ALIGNED_ROT_DEG}° or more: no encoding {}, high frequency {}, coarse-to-fine {} (of {}); a mean error is dominated by such copies.",
            stuck(none),
            stuck(high),
            stuck(c2f),
            none.per_copy_rotation_error_deg.len()
        );
        let all = aligned(none) && smooth && !aligned(high) && aligned(c2f) && best;
        let _ = writeln!(
            s,
            "\nIn this run the claim is {}.",
            if all {
                "reproduced"
            } else {
                "**not** reproduced in full"
            }
        );
    }
}

/// The thesis report in Markdown.
fn report_markdown(r: &Record) -> String {
    let mut s = String::new();
    let c = r.config;
    let _ = writeln!(s, "# Thesis figures for the shared parts (nf-core)\n");
    let _ = writeln!(
        s,
        "Mode `{}`, seed {}, commit `{}`, total {:.1} s (spectral bias {:.1} s, alignment {:.1} s).",
        r.mode,
        r.seed,
        r.git_commit,
        r.timings_s.total,
        r.timings_s.spectral_bias,
        r.timings_s.alignment
    );
    let _ = writeln!(
        s,
        "Configuration {}; its text is in `thesis.json`.",
        r.config_label
    );
    let _ = writeln!(
        s,
        "Every number below was measured by this run; the full record is `thesis.json`.\n"
    );

    spectral_section(&mut s, r);

    let _ = writeln!(s, "## Coarse-to-fine pose alignment (thesis Fig. 2.3)\n");
    let a = &c.align;
    let _ = writeln!(
        s,
        "{n} copies of a procedurally drawn \"6\" ({sz}×{sz}, stroke half-width in [{hw0}, {hw1}]) under random SE(2) perturbations (rotation U(±{rot}°), translation U(±{tr})² in normalised units where the image spans [−1, 1], i.e. up to {trpx:.1} px per axis).\nAn auto-decoded field (code width {ld}, hypernetwork heads {hh:?} generating a ReLU field with hidden {hid:?}) and one pose per copy, starting at the identity, are trained jointly on the reconstruction loss alone ({steps} Adam steps, {ppc} random pixels per copy per step; lr: network {ln}, codes {lc}, poses {lp}).\nThe three variants differ only in the encoding: none, L = {l} from the start, and L = {l} opened coarse-to-fine (BARF mask, α from 0 to L between {w0:.0}% and {w1:.0}% of training).",
        n = a.n_copies,
        sz = a.size,
        hw0 = a.half_width.0,
        hw1 = a.half_width.1,
        rot = a.max_rotation_deg,
        tr = a.max_translation,
        trpx = a.max_translation * (a.size - 1) as f64 / 2.0,
        ld = a.latent_dim,
        hh = a.hyper_hidden,
        hid = a.hidden,
        steps = a.steps,
        ppc = a.pixels_per_copy,
        ln = a.lr_net,
        lc = a.lr_codes,
        lp = a.lr_pose,
        l = a.n_bands,
        w0 = a.c2f_window.0 * 100.0,
        w1 = a.c2f_window.1 * 100.0,
    );
    let _ = writeln!(
        s,
        "Pose errors are per copy after fitting the one global transform by which the learned canonical frame may differ from the drawing's (pairwise relative-pose errors need no such fit and are given too).\n"
    );
    let _ = writeln!(
        s,
        "![coarse-to-fine alignment](fig2_3_coarse_to_fine.svg)\n"
    );
    let _ = writeln!(
        s,
        "![reconstruction loss](fig2_3_loss.svg) (data: [fig2_3_loss.csv](fig2_3_loss.csv))\n"
    );
    let _ = writeln!(
        s,
        "![rotation error per copy](fig2_3_rotation_errors.svg) (data: [fig2_3_rotation_errors.csv](fig2_3_rotation_errors.csv))\n"
    );
    let _ = writeln!(
        s,
        "| variant | rotation error (°) | translation error (px) | pairwise rot. (°) | pairwise trans. (px) | reconstruction PSNR (dB) | MSE | time (s) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|");
    let b = r.alignment_baseline;
    let _ = writeln!(
        s,
        "| identity poses (before training) | {:.2} | {:.2} | | | | | |",
        b.rotation_error_deg, b.translation_error_px
    );
    for v in r.alignment {
        let _ = writeln!(
            s,
            "| {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.5} | {:.1} |",
            v.name,
            v.rotation_error_deg,
            v.translation_error_px,
            v.pairwise_rotation_error_deg,
            v.pairwise_translation_error_px,
            v.reconstruction_psnr_db,
            v.reconstruction_mse,
            v.seconds
        );
    }
    alignment_claim(&mut s, r);
    let _ = writeln!(
        s,
        "\nHow the configuration was chosen: the perturbation range and the code regulariser were set after four quick-mode tuning runs (seed 0). With ±25° rotations every variant aligned; with ±45–60° and a weak code regulariser (weight 1e-3) the codes absorbed part of the misalignment and coarse-to-fine aligned no better than the high-frequency encoding (both about 14° at ±60°). The regulariser weight 10 used here keeps the codes small, so that the poses, not the codes, have to account for the misalignment. The coarse-to-fine window is method A's (10%–50%), not tuned."
    );
    let _ = writeln!(
        s,
        "\nThe reconstruction PSNR is measured on the training copies themselves (the field is free to explain pose through the codes, which is exactly the failure the thesis attributes to the high-frequency variant); the pose errors say whether it did."
    );
    let _ = writeln!(
        s,
        "\nDifferences from the thesis: a drawn glyph instead of MNIST sixes, a small network and few steps in the `smoke` and `quick` modes; one seed, no error bars; the numbers are this run's only."
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped files parse, and hold the values the thesis reproduction used before they
    /// were files (the smoke and quick sizes of commit 8ab38fe, written out here by hand).
    #[test]
    fn the_shipped_presets_parse_and_keep_the_former_values() {
        for size in [Size::Smoke, Size::Quick, Size::Full] {
            let c = config(size);
            assert_eq!(c.spectral.variants.len(), 3, "{size:?}");
            assert_eq!(c.spectral.variants[0], ("no encoding".to_string(), 0));
        }
        let s = config(Size::Smoke);
        assert_eq!(
            (s.spectral.size, s.spectral.steps, s.spectral.lr),
            (24, 300, 3e-3)
        );
        assert_eq!(s.spectral.hidden, [32, 32]);
        assert_eq!(s.spectral.variants[2], ("high L=4".to_string(), 4));
        assert_eq!(
            (
                s.align.n_copies,
                s.align.size,
                s.align.steps,
                s.align.pixels_per_copy
            ),
            (4, 16, 400, 64)
        );
        assert_eq!((s.align.n_bands, s.align.latent_dim), (4, 8));
        assert_eq!(s.align.hyper_hidden, [16]);
        assert_eq!(
            (s.align.half_width, s.align.c2f_window),
            ((0.1, 0.13), (0.1, 0.5))
        );
        assert_eq!(
            (
                s.align.lr_net,
                s.align.lr_codes,
                s.align.lr_pose,
                s.align.code_reg
            ),
            (1e-3, 1e-3, 3e-3, 10.0)
        );
        let q = config(Size::Quick);
        assert_eq!(q.spectral.hidden, [96, 96, 96]);
        assert_eq!(q.spectral.variants[1], ("low L=2".to_string(), 2));
        assert_eq!(
            (q.align.n_copies, q.align.steps, q.align.pixels_per_copy),
            (8, 1000, 192)
        );
        let f = config(Size::Full);
        assert_eq!((f.spectral.size, f.spectral.steps), (128, 3000));
        assert_eq!(f.align.hidden, [128, 128, 128]);
        assert_eq!(f.spectral.variants[2], ("high L=7".to_string(), 7));
    }

    #[test]
    fn a_preset_with_an_unknown_key_is_refused() {
        let text = config_text(Size::Smoke).replace("[align]\n", "[align]\nnot_a_key = 1\n");
        assert!(toml::from_str::<ThesisConfig>(&text).is_err());
    }
}
