//! Workspace-wide checks live in `tidy.rs`; this library only locates the workspace root.

use std::path::{Path, PathBuf};

/// Root of the workspace (the parent of `tests/`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .expect("invariant: tests/ sits inside the workspace root")
}
