//! Tidy checks in the spirit of rust-analyzer's: rules of the house style that a test can enforce.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use workspace_tests::{
    Graph, LONG_FUNCTION_MARKER, env_reads, escaping_includes, graph_block, graph_mismatches,
    long_functions, normal_dependencies, outside_references, parse_graph, relative_images,
    unlisted_crates, unused_dependencies, workspace_dependencies, workspace_root,
};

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
        "cargo xtask reproduce-paper all --preset quick",
    ] {
        assert!(readme.contains(command), "README lacks `{command}`");
    }
    assert!(
        ci.lines().any(|l| l.trim() == "cargo test --workspace"),
        ".ci/run must call the README's test command exactly"
    );
    assert!(
        ci.contains("cargo xtask reproduce-paper all --preset smoke"),
        ".ci/run must run the main job in its smallest setting"
    );
}

fn architecture() -> String {
    std::fs::read_to_string(workspace_root().join("docs/ARCHITECTURE.md"))
        .expect("docs/ARCHITECTURE.md exists")
}

/// The workspace crates: every folder of `crates/` with a `Cargo.toml`, and `xtask`.
fn workspace_crates() -> BTreeSet<String> {
    let mut names: BTreeSet<String> = crate_names().into_iter().collect();
    names.insert("xtask".to_string());
    names
}

#[test]
fn cargo_dependencies_match_the_documented_graph() {
    let root = workspace_root();
    let workspace = workspace_crates();
    let arch = architecture();
    let block = graph_block(&arch).unwrap_or_else(|e| panic!("{e}"));
    let documented = parse_graph(block, &workspace).unwrap_or_else(|e| panic!("{e}"));
    let mut actual = Graph::new();
    for name in &workspace {
        let dir = if name == "xtask" {
            root.join("xtask")
        } else {
            root.join("crates").join(name)
        };
        let toml = std::fs::read_to_string(dir.join("Cargo.toml"))
            .unwrap_or_else(|e| panic!("{}: {e}", dir.join("Cargo.toml").display()));
        actual.insert(name.clone(), workspace_dependencies(&toml, &workspace));
    }
    let mismatches = graph_mismatches(&documented, &actual);
    assert!(
        mismatches.is_empty(),
        "docs/ARCHITECTURE.md's dependency graph and the Cargo.toml files disagree:\n{}",
        mismatches.join("\n")
    );
}

#[test]
fn library_sources_do_not_read_the_environment() {
    let root = workspace_root();
    let mut files = Vec::new();
    for name in crate_names() {
        rust_files(&root.join("crates").join(name).join("src"), &mut files);
    }
    assert!(files.len() > 10, "found only {} library files", files.len());
    // A crate's own binary (`src/main.rs`, `src/bin/`) is a front end like xtask: it may read
    // its command line; the rule is about library code.
    let is_binary = |f: &std::path::Path| {
        f.ends_with("src/main.rs") || f.components().any(|c| c.as_os_str() == "bin")
    };
    let reads: Vec<String> = files
        .iter()
        .filter(|f| !is_binary(f))
        .flat_map(|f| {
            let text = std::fs::read_to_string(f).unwrap_or_default();
            env_reads(&f.display().to_string(), &text)
        })
        .collect();
    assert!(
        reads.is_empty(),
        "only xtask reads the environment (pass the value down instead):\n{}",
        reads.join("\n")
    );
}

/// Sources, manifests, docs and scripts of the repository (not `target/`, not hidden
/// folders other than `.ci` and `.cargo`).
fn repository_text_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        if path.is_dir() {
            let hidden = name.starts_with('.') && name != ".ci" && name != ".cargo";
            if name != "target" && !hidden {
                repository_text_files(&path, out);
            }
        } else if [".rs", ".md", ".toml", ".py", ".sh"]
            .iter()
            .any(|e| name.ends_with(e))
            || path
                .parent()
                .is_some_and(|p| p.file_name().is_some_and(|n| n == ".ci"))
        {
            out.push(path);
        }
    }
}

#[test]
fn nothing_refers_to_files_outside_the_repository() {
    let root = workspace_root();
    let mut files = Vec::new();
    repository_text_files(&root, &mut files);
    assert!(files.len() > 20, "found only {} files", files.len());
    let refs: Vec<String> = files
        .iter()
        .flat_map(|f| {
            let text = std::fs::read_to_string(f).unwrap_or_default();
            let rel = f.strip_prefix(&root).unwrap_or(f).display().to_string();
            outside_references(&rel, &text)
        })
        .filter(|r| !r.starts_with("tests/lib.rs:"))
        .collect();
    assert!(
        refs.is_empty(),
        "references to files outside the repository (a clone has none of them):\n{}",
        refs.join("\n")
    );
}

#[test]
fn the_code_map_and_the_graph_list_every_crate() {
    let missing = unlisted_crates(&architecture(), &crate_names());
    assert!(
        missing.is_empty(),
        "docs/ARCHITECTURE.md:\n{}",
        missing.join("\n")
    );
}

#[test]
fn crates_are_complete_when_packaged() {
    let root = workspace_root();
    let mut problems = Vec::new();
    for name in crate_names() {
        let krate = root.join("crates").join(&name);
        let mut files = Vec::new();
        rust_files(&krate.join("src"), &mut files);
        for f in files {
            let depth = f
                .strip_prefix(&krate)
                .map(|p| p.components().count() - 1)
                .unwrap_or(0);
            let text = std::fs::read_to_string(&f).unwrap_or_default();
            problems.extend(escaping_includes(&f.display().to_string(), depth, &text));
        }
        let readme = krate.join("README.md");
        let text = std::fs::read_to_string(&readme).unwrap_or_default();
        problems.extend(relative_images(&readme.display().to_string(), &text));
    }
    assert!(
        problems.is_empty(),
        "files a published crate would not contain (keep assets inside the crate, README images as https:// URLs):\n{}",
        problems.join("\n")
    );
}

/// The longest a function may be without a `// long-function: <why>` comment (issue 17).
const MAX_FUNCTION_LINES: usize = 150;

#[test]
fn no_long_function_without_a_reason() {
    let root = workspace_root();
    let mut files = Vec::new();
    for name in crate_names() {
        rust_files(&root.join("crates").join(name).join("src"), &mut files);
    }
    rust_files(&root.join("xtask").join("src"), &mut files);
    assert!(files.len() > 10, "found only {} source files", files.len());
    files.sort();
    let long: Vec<String> = files
        .iter()
        .flat_map(|f| {
            let text = std::fs::read_to_string(f).unwrap_or_default();
            let rel = f.strip_prefix(&root).unwrap_or(f).display().to_string();
            long_functions(&rel, &text, MAX_FUNCTION_LINES)
        })
        .collect();
    assert!(
        long.is_empty(),
        "functions over {MAX_FUNCTION_LINES} lines (split them, or say why above the `fn` with `{LONG_FUNCTION_MARKER} <why>`):\n{}",
        long.join("\n")
    );
}

/// Each `[dependencies]` entry of every crate is named in its sources (`src/`, `build.rs`):
/// an entry nothing names only costs build time (issue 17).
#[test]
fn every_dependency_is_used() {
    let root = workspace_root();
    let mut problems = Vec::new();
    for name in workspace_crates() {
        let dir = if name == "xtask" {
            root.join("xtask")
        } else {
            root.join("crates").join(&name)
        };
        let toml = std::fs::read_to_string(dir.join("Cargo.toml")).unwrap_or_default();
        let mut files = Vec::new();
        rust_files(&dir.join("src"), &mut files);
        files.push(dir.join("build.rs"));
        let sources: Vec<String> = files
            .iter()
            .filter_map(|f| std::fs::read_to_string(f).ok())
            .collect();
        for dep in unused_dependencies(&normal_dependencies(&toml), &sources) {
            problems.push(format!(
                "{name}: `{dep}` is in [dependencies] but no source names it"
            ));
        }
    }
    assert!(
        problems.is_empty(),
        "unused dependencies (remove them, or move them to [dev-dependencies]):\n{}",
        problems.join("\n")
    );
}

#[test]
fn the_unused_dependency_check_finds_an_unnamed_entry() {
    let toml = "[package]\nname = \"x\"\n[dependencies]\ncandle-core.workspace = true\nserde = { workspace = true }\n[dependencies.rayon]\nversion = \"1\"\n[dev-dependencies]\napprox = \"1\"\n";
    let deps = normal_dependencies(toml);
    assert_eq!(
        deps.iter().map(String::as_str).collect::<Vec<_>>(),
        ["candle-core", "rayon", "serde"]
    );
    let sources = vec!["use candle_core::Tensor;\n#[derive(serde::Serialize)]".to_string()];
    assert_eq!(unused_dependencies(&deps, &sources), ["rayon"]);
}
