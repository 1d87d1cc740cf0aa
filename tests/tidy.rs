//! Tidy checks in the spirit of rust-analyzer's: rules of the house style that a test can enforce.

use std::path::{Path, PathBuf};

use workspace_tests::workspace_root;

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if path.is_dir() {
            if name == "target" || name.starts_with('.') {
                continue;
            }
            rust_files(&path, out);
        } else if name.ends_with(".rs") {
            out.push(path);
        }
    }
}

fn workspace_rust_files() -> Vec<PathBuf> {
    let root = workspace_root();
    let mut files = Vec::new();
    for dir in ["crates", "xtask", "tests"] {
        rust_files(&root.join(dir), &mut files);
    }
    assert!(
        files.len() > 10,
        "found only {} .rs files: is the root right?",
        files.len()
    );
    files
}

#[test]
fn every_rust_file_starts_with_module_docs() {
    let mut missing = Vec::new();
    for file in workspace_rust_files() {
        let text = std::fs::read_to_string(&file).unwrap_or_default();
        let first = text.lines().find(|l| !l.trim().is_empty()).unwrap_or("");
        if !first.starts_with("//!") {
            missing.push(file.display().to_string());
        }
    }
    assert!(
        missing.is_empty(),
        "files without `//!` docs on their first line:\n{}",
        missing.join("\n")
    );
}

#[test]
fn no_mod_rs_files() {
    let offenders: Vec<_> = workspace_rust_files()
        .into_iter()
        .filter(|f| f.file_name().is_some_and(|n| n == "mod.rs"))
        .map(|f| f.display().to_string())
        .collect();
    assert!(
        offenders.is_empty(),
        "use `foo.rs` + `foo/`, not `mod.rs`:\n{}",
        offenders.join("\n")
    );
}

fn crate_names() -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(workspace_root().join("crates"))
        .expect("crates/ exists")
        .flatten()
        .filter(|e| e.path().join("Cargo.toml").exists())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn the_design_card_crates_exist() {
    let names = crate_names();
    for expected in [
        "grasp-transfer",
        "lie",
        "nf-core",
        "nfmp",
        "robot-io",
        "sdf-data",
    ] {
        assert!(
            names.iter().any(|n| n == expected),
            "crate `{expected}` missing from crates/ (found {names:?})"
        );
    }
}

#[test]
fn every_crate_has_a_readme_and_an_architecture_heading() {
    let root = workspace_root();
    let architecture = std::fs::read_to_string(root.join("docs/ARCHITECTURE.md"))
        .expect("docs/ARCHITECTURE.md exists");
    for name in crate_names() {
        let readme = root.join("crates").join(&name).join("README.md");
        assert!(readme.exists(), "`{}` is missing", readme.display());
        let heading = format!("### `crates/{name}`");
        assert!(
            architecture.contains(&heading),
            "docs/ARCHITECTURE.md has no code-map heading `{heading}`"
        );
    }
}

#[test]
fn one_nalgebra_in_the_tree() {
    let lock = std::fs::read_to_string(workspace_root().join("Cargo.lock"))
        .expect("Cargo.lock is committed");
    let versions: Vec<&str> = lock
        .split("[[package]]")
        .filter(|p| p.contains("\nname = \"nalgebra\"\n"))
        .filter_map(|p| p.lines().find(|l| l.starts_with("version = ")))
        .collect();
    assert_eq!(
        versions.len(),
        1,
        "the tree must contain exactly one nalgebra, found {versions:?}"
    );
}

#[test]
fn ci_runs_the_readme_test_command() {
    let root = workspace_root();
    let readme = std::fs::read_to_string(root.join("README.md")).expect("README.md exists");
    let ci = std::fs::read_to_string(root.join(".ci/run")).expect(".ci/run exists");
    for command in [
        "cargo test --workspace",
        "cargo xtask reproduce-paper all --quick",
    ] {
        assert!(readme.contains(command), "README lacks `{command}`");
    }
    assert!(
        ci.lines().any(|l| l.trim() == "cargo test --workspace"),
        ".ci/run must call the README's test command exactly"
    );
    assert!(
        ci.contains("cargo xtask reproduce-paper all --smoke"),
        ".ci/run must run the main job in its smallest setting"
    );
}
