//! What the xtask integration tests share: running the binary.
// Each test file uses a subset of these.
#![allow(dead_code)]

use std::path::Path;
use std::process::Command;

/// Runs `xtask args…` in `dir` (with `RUST_LOG=error`); returns (exit code, stdout, stderr).
/// `XTASK_BIN` runs another build of the binary instead (to check that these tests fail on an
/// older commit).
pub fn xtask_out(dir: &Path, args: &[&str]) -> (i32, String, String) {
    let bin = std::env::var("XTASK_BIN").unwrap_or_else(|_| env!("CARGO_BIN_EXE_xtask").into());
    let out = Command::new(bin)
        .args(args)
        .current_dir(dir)
        .env("RUST_LOG", "error")
        .output()
        .expect("the xtask binary runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Runs `xtask args…` in `dir`; returns (exit code, stderr).
pub fn xtask(dir: &Path, args: &[&str]) -> (i32, String) {
    let (code, _, err) = xtask_out(dir, args);
    (code, err)
}

/// Runs `xtask args…` in `dir`, asserts that it exits 0 and returns its stdout.
pub fn ok(dir: &Path, args: &[&str]) -> String {
    let (code, out, err) = xtask_out(dir, args);
    assert_eq!(code, 0, "{args:?}\nstdout: {out}\nstderr: {err}");
    out
}
