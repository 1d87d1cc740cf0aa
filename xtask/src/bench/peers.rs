//! The peers of `cargo xtask bench steps --vs-peers`: the PyTorch and JAX scripts of
//! `xtask/peers/` (part of this repository), embedded in the binary and run with `python -c`,
//! so no folder outside the repository is needed.
//!
//! The interpreter is `$NF_PEER_PYTHON` if set, else the venv `target/peers/venv` of this
//! project if it exists (the install line in `xtask/peers/README.md`), else `python3`.

use anyhow::Context;

use crate::util::workspace_root;

/// The PyTorch peer (`xtask/peers/torch_steps.py`).
const TORCH: &str = include_str!("../../peers/torch_steps.py");
/// The JAX peer (`xtask/peers/jax_steps.py`).
const JAX: &str = include_str!("../../peers/jax_steps.py");

/// The known peers: (module to import, script text).
const PEERS: [(&str, &str); 2] = [("torch", TORCH), ("jax", JAX)];

/// A peer's JSON line.
#[derive(Clone, Debug, serde::Deserialize)]
pub struct PeerRecord {
    /// Case name.
    pub case: String,
    /// Median step time.
    pub median_ms: f64,
    /// Fastest step.
    pub min_ms: f64,
}

/// The python that runs the peers (see the module documentation).
pub fn python() -> String {
    if let Ok(p) = std::env::var("NF_PEER_PYTHON") {
        return p;
    }
    let venv = workspace_root().join("target/peers/venv/bin/python");
    if venv.is_file() {
        return venv.display().to_string();
    }
    "python3".to_string()
}

/// The peers whose module imports in [`python`]: a subset of `torch`, `jax`.
pub fn available() -> Vec<&'static str> {
    PEERS
        .iter()
        .map(|(m, _)| *m)
        .filter(|m| {
            std::process::Command::new(python())
                .args(["-c", &format!("import {m}")])
                .output()
                .map(|o| o.status.success())
                .unwrap_or(false)
        })
        .collect()
}

/// Runs `peer`'s script on one case with `steps` timed steps on `threads` threads.
pub fn run(peer: &str, case: &str, steps: usize, threads: usize) -> anyhow::Result<PeerRecord> {
    let (_, script) = PEERS
        .iter()
        .find(|(m, _)| *m == peer)
        .with_context(|| format!("unknown peer `{peer}` (known: torch, jax)"))?;
    let name = format!("xtask/peers/{peer}_steps.py");
    let out = std::process::Command::new(python())
        .args(["-c", script, case])
        .args([
            "--steps",
            &steps.to_string(),
            "--threads",
            &threads.to_string(),
        ])
        .output()
        .with_context(|| format!("running {name} with {}", python()))?;
    if !out.status.success() {
        anyhow::bail!(
            "{name} {case} failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with('{'))
        .with_context(|| format!("no JSON line from {name} {case}"))?;
    serde_json::from_str(line).with_context(|| format!("parsing `{line}` from {name}"))
}
