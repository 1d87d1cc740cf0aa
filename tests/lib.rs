//! Workspace-wide checks live in `tidy.rs`; this library locates the workspace root and holds
//! the rules as pure functions (text in, violations out), each tested here on a broken input.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Root of the workspace (the parent of `tests/`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .expect("invariant: tests/ sits inside the workspace root")
}

/// Crate → the workspace crates it depends on.
pub type Graph = BTreeMap<String, BTreeSet<String>>;

/// The `text` block of the section "The dependency graph" of `docs/ARCHITECTURE.md`, or a
/// message saying what is missing.
pub fn graph_block(architecture: &str) -> Result<&str, String> {
    let start = architecture
        .find("## The dependency graph")
        .ok_or("docs/ARCHITECTURE.md has no section `## The dependency graph`")?;
    let rest = &architecture[start..];
    let open = rest
        .find("```text\n")
        .ok_or("the dependency-graph section has no ```text block")?;
    let body = &rest[open + "```text\n".len()..];
    let close = body
        .find("```")
        .ok_or("the dependency-graph ```text block is not closed")?;
    Ok(&body[..close])
}

/// The documented graph restricted to `workspace` crates: one line `crate → a, b[feature], c
/// (note)` per crate; parenthesised notes and `[features]` are dropped, names that are not
/// workspace crates (external crates) are ignored, and `everything` stands for every
/// workspace crate except the line's own and `xtask`. Errors name a line that has no `→`
/// or a crate listed twice.
pub fn parse_graph(block: &str, workspace: &BTreeSet<String>) -> Result<Graph, String> {
    let mut graph = Graph::new();
    for line in block.lines().filter(|l| !l.trim().is_empty()) {
        let Some((from, to)) = line.split_once('→') else {
            return Err(format!("graph line without `→`: `{line}`"));
        };
        let from = from.trim().to_string();
        let mut deps = BTreeSet::new();
        for item in strip_parentheses(to).split(',') {
            let name = item.split('[').next().unwrap_or("").trim();
            if name == "everything" {
                deps.extend(
                    workspace
                        .iter()
                        .filter(|c| **c != from && *c != "xtask")
                        .cloned(),
                );
            } else if workspace.contains(name) {
                deps.insert(name.to_string());
            }
        }
        if graph.insert(from.clone(), deps).is_some() {
            return Err(format!("crate `{from}` has two lines in the graph"));
        }
    }
    Ok(graph)
}

/// `text` without its parenthesised parts (nesting allowed).
fn strip_parentheses(text: &str) -> String {
    let mut depth = 0usize;
    let mut out = String::new();
    for c in text.chars() {
        match c {
            '(' => depth += 1,
            ')' => depth = depth.saturating_sub(1),
            _ if depth == 0 => out.push(c),
            _ => {}
        }
    }
    out
}

/// The workspace crates named in the `[dependencies]` table of a `Cargo.toml` (both
/// `name.workspace = true` / `name = { … }` lines and `[dependencies.name]` tables;
/// dev- and build-dependencies are not edges of the graph).
pub fn workspace_dependencies(cargo_toml: &str, workspace: &BTreeSet<String>) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut in_deps = false;
    for line in cargo_toml.lines() {
        let line = line.trim();
        if let Some(header) = line.strip_prefix('[') {
            let header = header.trim_end_matches(']').trim();
            in_deps = header == "dependencies";
            if let Some(name) = header.strip_prefix("dependencies.")
                && workspace.contains(name)
            {
                out.insert(name.to_string());
            }
            continue;
        }
        if !in_deps || line.starts_with('#') {
            continue;
        }
        let name = line
            .split(['.', '=', ' '])
            .next()
            .unwrap_or("")
            .trim_matches('"');
        if workspace.contains(name) {
            out.insert(name.to_string());
        }
    }
    out
}

/// Every difference between the documented and the actual graph, both directions: an edge
/// in `Cargo.toml` that the graph lacks, an edge in the graph that `Cargo.toml` lacks, a
/// crate with no line in the graph, a graph line for a crate that does not exist.
pub fn graph_mismatches(documented: &Graph, actual: &Graph) -> Vec<String> {
    let mut out = vec![];
    for (krate, deps) in actual {
        let Some(doc) = documented.get(krate) else {
            out.push(format!(
                "crate `{krate}` has no line in the dependency graph"
            ));
            continue;
        };
        for d in deps.difference(doc) {
            out.push(format!(
                "`{krate}` depends on `{d}` in its Cargo.toml, but the graph does not say so"
            ));
        }
        for d in doc.difference(deps) {
            out.push(format!(
                "the graph says `{krate}` → `{d}`, but its Cargo.toml has no such dependency"
            ));
        }
    }
    for krate in documented.keys() {
        if !actual.contains_key(krate) {
            out.push(format!(
                "the graph has a line for `{krate}`, which is not a workspace crate"
            ));
        }
    }
    out
}

/// Lines of a library source file that read the environment at run time (`std::env::var`,
/// `var_os`, `vars`, `args`, `set_var`, …, or `use std::env`), as `path:line: text`.
/// Comments are skipped, and so is everything from the first `#[cfg(test)]` on (tests may
/// read the environment); `env!` / `option_env!` are compile-time and allowed.
pub fn env_reads(path: &str, text: &str) -> Vec<String> {
    let patterns = [
        "std::env",
        "env::var",
        "env::args",
        "env::set_var",
        "env::remove_var",
        "env::current_dir",
    ];
    let mut out = vec![];
    for (i, line) in text.lines().enumerate() {
        let code = line.trim_start();
        if code.starts_with("#[cfg(test)]") {
            break;
        }
        if code.starts_with("//") {
            continue;
        }
        let code = code.split("//").next().unwrap_or("");
        if patterns.iter().any(|p| code.contains(p)) {
            out.push(format!("{path}:{}: {}", i + 1, line.trim()));
        }
    }
    out
}

/// Lines that refer to files outside the repository (a sibling `../shared` folder, an
/// absolute `/work/` path), as `path:line: text`.
pub fn outside_references(path: &str, text: &str) -> Vec<String> {
    let patterns = ["../shared", "/work/"];
    text.lines()
        .enumerate()
        .filter(|(_, l)| patterns.iter().any(|p| l.contains(p)))
        .map(|(i, l)| format!("{path}:{}: {}", i + 1, l.trim()))
        .collect()
}

/// The crates of `names` (plus `xtask`) that the code map (a heading `` ### `crates/NAME` ``,
/// `` ### `xtask` ``) or the dependency graph (a line `NAME →`) of `architecture` does not
/// list.
pub fn unlisted_crates(architecture: &str, names: &[String]) -> Vec<String> {
    let graph_names: BTreeSet<String> = graph_block(architecture)
        .map(|b| {
            b.lines()
                .filter_map(|l| l.split_once('→'))
                .map(|(from, _)| from.trim().to_string())
                .collect()
        })
        .unwrap_or_default();
    let mut out = vec![];
    let all = names
        .iter()
        .map(|n| (n.as_str(), format!("### `crates/{n}`")))
        .chain([("xtask", "### `xtask`".to_string())]);
    for (name, heading) in all {
        if !architecture.contains(&heading) {
            out.push(format!("the code map has no heading `{heading}`"));
        }
        if !graph_names.contains(name) {
            out.push(format!("the dependency graph has no line for `{name}`"));
        }
    }
    out
}

/// `include_str!` / `include_bytes!` paths in a crate's `src/` file at `depth` folders below
/// the crate root (1 for `src/lib.rs`) that leave the crate (more `..` than `depth`), as
/// `path:line: text`: a published package would not contain the file.
pub fn escaping_includes(path: &str, depth: usize, text: &str) -> Vec<String> {
    let mut out = vec![];
    for (i, line) in text.lines().enumerate() {
        for mac in ["include_str!(\"", "include_bytes!(\""] {
            let Some(start) = line.find(mac) else {
                continue;
            };
            let arg = &line[start + mac.len()..];
            let arg = arg.split('"').next().unwrap_or("");
            let ups = arg.split('/').take_while(|p| *p == "..").count();
            if ups > depth {
                out.push(format!("{path}:{}: {}", i + 1, line.trim()));
            }
        }
    }
    out
}

/// Images in a crate README that docs.rs and crates.io could not show: a Markdown image
/// `![alt](target)` whose target is not an absolute `https://` URL, as `path:line: text`.
pub fn relative_images(path: &str, text: &str) -> Vec<String> {
    let mut out = vec![];
    for (i, line) in text.lines().enumerate() {
        let mut rest = line;
        while let Some(start) = rest.find("![") {
            let after = &rest[start..];
            let Some(open) = after.find("](") else {
                break;
            };
            let target = &after[open + 2..];
            if !target.starts_with("https://") {
                out.push(format!("{path}:{}: {}", i + 1, line.trim()));
                break;
            }
            rest = target;
        }
    }
    out
}

/// Marker that excuses a long function: a comment line `// long-function: <why>` directly
/// above the `fn` item (attributes and doc comments may sit between them).
pub const LONG_FUNCTION_MARKER: &str = "// long-function:";

/// Functions of a Rust source text longer than `max_lines` lines (from the line of `fn` to
/// the line of its closing brace) without a `// long-function: <why>` comment above them, as
/// `path:line: fn NAME is N lines`. The body is found by brace matching that skips comments,
/// string, raw-string and char literals; `fn` declarations without a body are ignored.
pub fn long_functions(path: &str, text: &str, max_lines: usize) -> Vec<String> {
    let lines: Vec<&str> = text.lines().collect();
    let starts = line_starts(text);
    let mut out = vec![];
    for (i, line) in lines.iter().enumerate() {
        let Some(name) = fn_item_name(line) else {
            continue;
        };
        let Some(end) = body_end(text, starts[i]) else {
            continue;
        };
        let last = starts.partition_point(|&s| s <= end) - 1;
        let length = last - i + 1;
        if length > max_lines && !has_reason(&lines[..i]) {
            out.push(format!("{path}:{}: fn {name} is {length} lines", i + 1));
        }
    }
    out
}

/// Byte offset of the start of every line of `text`.
fn line_starts(text: &str) -> Vec<usize> {
    let mut starts = vec![0];
    starts.extend(text.match_indices('\n').map(|(i, _)| i + 1));
    starts
}

/// The name of the function whose item starts on `line` (`pub(crate) const unsafe fn name`,
/// …), or `None`.
fn fn_item_name(line: &str) -> Option<&str> {
    let mut rest = line.trim_start();
    loop {
        let before = rest;
        for prefix in [
            "pub(crate) ",
            "pub(super) ",
            "pub ",
            "const ",
            "async ",
            "unsafe ",
        ] {
            rest = rest.strip_prefix(prefix).unwrap_or(rest);
        }
        if let Some(after) = rest.strip_prefix("extern \"") {
            rest = after.split_once("\" ").map_or(rest, |(_, r)| r);
        }
        if rest == before {
            break;
        }
    }
    let rest = rest.strip_prefix("fn ")?;
    let end = rest
        .find(|c: char| !(c.is_alphanumeric() || c == '_'))
        .unwrap_or(rest.len());
    (end > 0).then(|| &rest[..end])
}

/// Whether the lines above a `fn` item (the last of `above` first, skipping attributes and
/// doc comments) carry a `// long-function: <why>` comment with a non-empty reason.
fn has_reason(above: &[&str]) -> bool {
    for line in above.iter().rev() {
        let line = line.trim();
        if let Some(why) = line.strip_prefix(LONG_FUNCTION_MARKER) {
            return !why.trim().is_empty();
        }
        if !(line.starts_with("#[") || line.starts_with("///")) {
            return false;
        }
    }
    false
}

/// Byte offset of the `}` that closes the body of the function item starting at `from`, or
/// `None` for a declaration without a body (`;` before any `{` outside brackets) or an
/// unbalanced text.
fn body_end(text: &str, from: usize) -> Option<usize> {
    let bytes = text.as_bytes();
    let mut i = from;
    let mut brackets = 0usize;
    let mut depth = 0usize;
    while i < bytes.len() {
        match bytes[i] {
            b'/' if bytes.get(i + 1) == Some(&b'/') => {
                i = text[i..].find('\n').map_or(bytes.len(), |n| i + n);
                continue;
            }
            b'/' if bytes.get(i + 1) == Some(&b'*') => {
                i = text[i + 2..]
                    .find("*/")
                    .map_or(bytes.len(), |n| i + 2 + n + 2);
                continue;
            }
            b'"' => {
                i = string_end(bytes, i + 1);
                continue;
            }
            b'r' if is_raw_string(bytes, i) => {
                let hashes = bytes[i + 1..].iter().take_while(|&&b| b == b'#').count();
                let close = format!("\"{}", "#".repeat(hashes));
                let open = i + 1 + hashes + 1;
                i = text[open..]
                    .find(&close)
                    .map_or(bytes.len(), |n| open + n + close.len());
                continue;
            }
            b'\'' => {
                i = char_end(text, i);
                continue;
            }
            b'(' | b'[' if depth == 0 => brackets += 1,
            b')' | b']' if depth == 0 => brackets = brackets.saturating_sub(1),
            b';' if depth == 0 && brackets == 0 => return None,
            b'{' => depth += 1,
            b'}' => {
                depth = depth.checked_sub(1)?;
                if depth == 0 {
                    return Some(i);
                }
            }
            _ => {}
        }
        i += 1;
    }
    None
}

/// Index after the closing quote of a string literal whose contents start at `i`.
fn string_end(bytes: &[u8], mut i: usize) -> usize {
    while i < bytes.len() {
        match bytes[i] {
            b'\\' => i += 2,
            b'"' => return i + 1,
            _ => i += 1,
        }
    }
    bytes.len()
}

/// Whether a raw string literal (`r"`, `r#"`, `br#"`) starts at the `r` at `i`.
fn is_raw_string(bytes: &[u8], i: usize) -> bool {
    let ident_before = i > 0 && {
        let b = bytes[i - 1];
        (b.is_ascii_alphanumeric() || b == b'_') && b != b'b'
    };
    let after = bytes[i + 1..].iter().find(|&&b| b != b'#');
    !ident_before && after == Some(&b'"')
}

/// Index after a char literal starting at the quote at `i`, or after the quote alone for a
/// lifetime (`'a`).
fn char_end(text: &str, i: usize) -> usize {
    let rest = &text[i + 1..];
    if rest.starts_with('\\') {
        return rest[2..]
            .find('\'')
            .map_or(text.len(), |n| i + 1 + 2 + n + 1);
    }
    let mut chars = rest.char_indices();
    match (chars.next(), chars.next()) {
        (Some(_), Some((n, '\''))) => i + 1 + n + 1,
        _ => i + 1,
    }
}

/// Every `[dependencies]` entry of `cargo_toml` (names as written, e.g. `candle-core`), with
/// `[dependencies.<name>]` tables; dev- and build-dependencies are not included.
pub fn normal_dependencies(cargo_toml: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut in_deps = false;
    for line in cargo_toml.lines() {
        let line = line.trim();
        if let Some(header) = line.strip_prefix('[') {
            let header = header.trim_end_matches(']').trim();
            in_deps = header == "dependencies";
            if let Some(name) = header.strip_prefix("dependencies.") {
                out.insert(name.trim_matches('"').to_string());
            }
            continue;
        }
        if !in_deps || line.is_empty() || line.starts_with('#') {
            continue;
        }
        let name = line
            .split(['.', '=', ' '])
            .next()
            .unwrap_or("")
            .trim_matches('"');
        if !name.is_empty() {
            out.insert(name.to_string());
        }
    }
    out
}

/// The dependencies of `deps` that no source text in `sources` names (as `name_with_underscores`
/// followed by `::` or in a `use`/`extern crate` line). A dependency enabled only for a feature
/// of another crate still has to be named, or it is unused.
pub fn unused_dependencies(deps: &BTreeSet<String>, sources: &[String]) -> Vec<String> {
    deps.iter()
        .filter(|dep| {
            let ident = dep.replace('-', "_");
            !sources.iter().any(|text| {
                text.contains(&format!("{ident}::"))
                    || text.contains(&format!("use {ident}"))
                    || text.contains(&format!("extern crate {ident}"))
                    || text.contains(&format!("{ident}!"))
            })
        })
        .cloned()
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ws(names: &[&str]) -> BTreeSet<String> {
        names.iter().map(|s| s.to_string()).collect()
    }

    fn graph(edges: &[(&str, &[&str])]) -> Graph {
        edges.iter().map(|(k, v)| (k.to_string(), ws(v))).collect()
    }

    const ARCH: &str = "# A\n\n### `crates/lie`\n\n### `crates/nfmp`\n\n### `xtask`\n\n## The dependency graph\n\n```text\nlie   → nalgebra (+ candle-core behind `tensor`)\nnfmp  → lie[tensor], nf-core (fields, encodings)\nxtask → everything\n```\n\nEdges point one way.\n";

    #[test]
    fn the_graph_is_parsed_with_features_notes_and_everything() {
        let w = ws(&["lie", "nf-core", "nfmp", "xtask"]);
        let g = parse_graph(graph_block(ARCH).unwrap(), &w).unwrap();
        assert_eq!(
            g,
            graph(&[
                ("lie", &[]),
                ("nfmp", &["lie", "nf-core"]),
                ("xtask", &["lie", "nf-core", "nfmp"]),
            ])
        );
        assert!(parse_graph("lie nalgebra\n", &w).unwrap_err().contains("→"));
        assert!(
            parse_graph("lie → a\nlie → b\n", &w)
                .unwrap_err()
                .contains("two lines")
        );
        assert!(graph_block("# no graph here").is_err());
    }

    #[test]
    fn cargo_toml_dependencies_on_workspace_crates() {
        let w = ws(&["lie", "nf-core", "sdf-data"]);
        let toml = "[package]\nname = \"x\"\n\n[dependencies]\nnf-core.workspace = true\nlie = { workspace = true, features = [\"tensor\"] }\nnalgebra.workspace = true\n# sdf-data.workspace = true\n\n[dev-dependencies]\nsdf-data.workspace = true\n\n[dependencies.sdf-data]\nworkspace = true\n";
        assert_eq!(
            workspace_dependencies(toml, &w),
            ws(&["lie", "nf-core", "sdf-data"])
        );
        let dev_only =
            "[dependencies]\nnalgebra = \"0.34\"\n[dev-dependencies]\nlie.workspace = true\n";
        assert!(workspace_dependencies(dev_only, &w).is_empty());
    }

    #[test]
    fn an_undocumented_edge_and_a_stale_edge_both_fail() {
        let documented = graph(&[("a", &["b"]), ("b", &[]), ("gone", &[])]);
        assert!(graph_mismatches(&documented, &documented.clone()).is_empty());
        let actual = graph(&[("a", &["c"]), ("b", &[]), ("c", &[])]);
        let v = graph_mismatches(&documented, &actual);
        assert!(
            v.iter()
                .any(|m| m.contains("`a` depends on `c`") && m.contains("does not say")),
            "{v:?}"
        );
        assert!(v.iter().any(|m| m.contains("`a` → `b`")), "{v:?}");
        assert!(v.iter().any(|m| m.contains("`c` has no line")), "{v:?}");
        assert!(v.iter().any(|m| m.contains("`gone`")), "{v:?}");
        assert_eq!(v.len(), 4, "{v:?}");
    }

    #[test]
    fn environment_reads_are_found_outside_comments_and_tests() {
        let src = "//! Docs: never call std::env::var here.\nuse std::env;\nfn f() {\n    let v = std::env::var(\"X\"); // read\n    let a = env::args();\n    let c = env!(\"CARGO_MANIFEST_DIR\");\n}\n#[cfg(test)]\nmod tests {\n    fn g() { std::env::var(\"Y\"); }\n}\n";
        let v = env_reads("src/lib.rs", src);
        assert_eq!(v.len(), 3, "{v:?}");
        assert!(v[0].starts_with("src/lib.rs:2:"), "{v:?}");
        assert!(v[1].starts_with("src/lib.rs:4:"), "{v:?}");
        assert!(v[2].starts_with("src/lib.rs:5:"), "{v:?}");
        assert!(env_reads("a.rs", "fn f() { let c = env!(\"X\"); }\n").is_empty());
    }

    #[test]
    fn references_outside_the_repository_are_found() {
        let text =
            "see `../shared/docs/performance.md`\nok: docs/performance.md\nrun /work/main/x\n";
        let v = outside_references("docs/a.md", text);
        assert_eq!(v.len(), 2, "{v:?}");
        assert!(v[0].starts_with("docs/a.md:1:") && v[1].starts_with("docs/a.md:3:"));
    }

    #[test]
    fn unlisted_crates_are_named() {
        let names = vec!["lie".to_string(), "nfmp".to_string()];
        assert!(unlisted_crates(ARCH, &names).is_empty());
        let more = vec!["lie".to_string(), "nf-io".to_string()];
        let v = unlisted_crates(ARCH, &more);
        assert_eq!(v.len(), 2, "{v:?}");
        assert!(v.iter().all(|m| m.contains("nf-io")), "{v:?}");
        let no_xtask = ARCH.replace("### `xtask`", "").replace("xtask →", "xt →");
        assert_eq!(unlisted_crates(&no_xtask, &names).len(), 2);
    }

    #[test]
    fn includes_that_leave_the_crate_are_found() {
        let src = "const A: &str = include_str!(\"../README.md\");\nconst B: &[u8] = include_bytes!(\"../../../assets/p.urdf\");\nconst C: &str = include_str!(\"../assets/p.urdf\");\n";
        let v = escaping_includes("src/lib.rs", 1, src);
        assert_eq!(v.len(), 1, "{v:?}");
        assert!(v[0].starts_with("src/lib.rs:2:"), "{v:?}");
        // One folder deeper, `../../` is still inside the crate.
        let deeper = "const A: &str = include_str!(\"../../assets/p.urdf\");\n";
        assert!(escaping_includes("src/a/b.rs", 2, deeper).is_empty());
        assert_eq!(escaping_includes("src/lib.rs", 1, deeper).len(), 1);
    }

    #[test]
    fn relative_readme_images_are_found() {
        let text = "| ![mug](../../docs/objects/mug.png) |\n![ok](https://example.org/a.png) and ![bad](a.png)\nno image [link](../x.md)\n";
        let v = relative_images("README.md", text);
        assert_eq!(v.len(), 2, "{v:?}");
        assert!(v[0].starts_with("README.md:1:") && v[1].starts_with("README.md:2:"));
    }

    #[test]
    fn long_functions_without_a_reason_are_found() {
        let body = "    let s = \"}\"; // }\n    let c = '{';\n".repeat(3);
        let long = format!("fn long<'a>(x: &'a [u8; 2]) {{\n{body}}}\n");
        let text = format!(
            "//! Docs.\n{long}\n// long-function: one table of cases\n#[inline]\npub(crate) {long}\nfn short() {{ let r = r#\"{{\"#; }}\nfn decl(x: u8);\n/* fn hidden() {{ */\n    pub fn after() {{\n{body}    }}\n"
        );
        let v = long_functions("src/a.rs", &text, 5);
        assert_eq!(
            v,
            [
                "src/a.rs:2: fn long is 8 lines",
                "src/a.rs:25: fn after is 8 lines"
            ]
        );
        assert!(long_functions("src/a.rs", &text, 8).is_empty());
        let empty_reason = format!("// long-function:\n{long}");
        assert_eq!(long_functions("b.rs", &empty_reason, 5).len(), 1);
    }
}
