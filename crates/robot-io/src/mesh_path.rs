//! Resolving URDF mesh references (`package://`, `file://`, relative and absolute paths)
//! against a root directory the caller chooses, refusing any reference that leaves it.

use std::path::{Component, Path, PathBuf};

use crate::error::{Error, Result};

/// Resolves a mesh reference of link `link` to a canonical path under `root`.
///
/// - `package://<package>/<rest>`: `<root>/<package>/<rest>` if that exists, else `<root>/<rest>`
///   (so `root` may be either a folder of packages or the package itself);
/// - `file://<path>` and absolute paths: taken as they are;
/// - relative paths: relative to `root`.
///
/// The candidate is canonicalised (following `..` and symlinks) and must lie inside the
/// canonical `root`: `../../etc/passwd`, absolute paths elsewhere and symlinks that point out of
/// the root are refused with [`Error::MeshEscapesRoot`]; a reference to a folder (or anything
/// but a regular file) is [`Error::MeshNotAFile`]; a missing file is
/// [`Error::MeshNotFound`]; other schemes (`http://`) are [`Error::BadMeshReference`].
pub fn resolve_mesh_reference(reference: &str, root: &Path, link: &str) -> Result<PathBuf> {
    let canonical_root = std::fs::canonicalize(root).map_err(|source| Error::Io {
        path: root.to_path_buf(),
        source,
    })?;
    let candidates: Vec<PathBuf> = if let Some(rest) = reference.strip_prefix("package://") {
        let rest_path = Path::new(rest);
        let mut components = rest_path.components();
        let first = components.next();
        let without_package: PathBuf = components.collect();
        match first {
            Some(Component::Normal(_)) => {
                vec![
                    canonical_root.join(rest_path),
                    canonical_root.join(without_package),
                ]
            }
            _ => vec![canonical_root.join(rest_path)],
        }
    } else if let Some(rest) = reference.strip_prefix("file://") {
        vec![PathBuf::from(rest)]
    } else if reference.contains("://") || reference.is_empty() {
        return Err(Error::BadMeshReference {
            link: link.to_string(),
            reference: reference.to_string(),
        });
    } else {
        // `join` keeps an absolute reference as it is.
        vec![canonical_root.join(reference)]
    };
    let mut first_missing = None;
    for candidate in &candidates {
        match std::fs::canonicalize(candidate) {
            Ok(resolved) => {
                if !resolved.starts_with(&canonical_root) {
                    return Err(Error::MeshEscapesRoot {
                        link: link.to_string(),
                        reference: reference.to_string(),
                        resolved,
                        root: canonical_root,
                    });
                }
                // The canonical path has no symlinks left: this is the target's own type.
                if !resolved.is_file() {
                    return Err(Error::MeshNotAFile {
                        link: link.to_string(),
                        reference: reference.to_string(),
                        resolved,
                    });
                }
                return Ok(resolved);
            }
            Err(_) => {
                // A missing file that would lie outside the root is still an escape.
                let lexical = lexical_normalize(candidate);
                if !lexical.starts_with(&canonical_root) {
                    return Err(Error::MeshEscapesRoot {
                        link: link.to_string(),
                        reference: reference.to_string(),
                        resolved: lexical,
                        root: canonical_root,
                    });
                }
                first_missing.get_or_insert_with(|| candidate.clone());
            }
        }
    }
    Err(Error::MeshNotFound {
        link: link.to_string(),
        reference: reference.to_string(),
        tried: first_missing.unwrap_or_else(|| root.to_path_buf()),
    })
}

/// Removes `.` and `..` components without touching the file system.
fn lexical_normalize(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::ParentDir => {
                out.pop();
            }
            Component::CurDir => {}
            other => out.push(other.as_os_str()),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_escape(reference: &str, root: &Path) {
        match resolve_mesh_reference(reference, root, "l") {
            Err(Error::MeshEscapesRoot { .. }) => {}
            other => panic!("`{reference}` should escape, got {other:?}"),
        }
    }

    #[test]
    fn resolves_inside_and_refuses_outside() {
        let outer = tempfile::tempdir().unwrap();
        let root = outer.path().join("root");
        std::fs::create_dir_all(root.join("pkg/meshes")).unwrap();
        std::fs::write(root.join("pkg/meshes/a.stl"), b"x").unwrap();
        std::fs::write(outer.path().join("secret.stl"), b"x").unwrap();
        let want = std::fs::canonicalize(root.join("pkg/meshes/a.stl")).unwrap();
        for r in [
            "package://pkg/meshes/a.stl",
            "pkg/meshes/a.stl",
            "./pkg/meshes/../meshes/a.stl",
        ] {
            assert_eq!(resolve_mesh_reference(r, &root, "l").unwrap(), want, "{r}");
        }
        // Package root itself given as root.
        let pkg_root = root.join("pkg");
        assert_eq!(
            resolve_mesh_reference("package://pkg/meshes/a.stl", &pkg_root, "l").unwrap(),
            want
        );
        let abs = want.display().to_string();
        assert_eq!(resolve_mesh_reference(&abs, &root, "l").unwrap(), want);
        assert_eq!(
            resolve_mesh_reference(&format!("file://{abs}"), &root, "l").unwrap(),
            want
        );
        check_escape("../secret.stl", &root);
        check_escape("../../../../../../../../etc/passwd", &root);
        check_escape("../../no/such/file.stl", &root);
        check_escape("package://pkg/../../secret.stl", &root);
        check_escape(
            &std::fs::canonicalize(outer.path().join("secret.stl"))
                .unwrap()
                .display()
                .to_string(),
            &root,
        );
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(outer.path().join("secret.stl"), root.join("link.stl"))
                .unwrap();
            check_escape("link.stl", &root);
        }
        assert!(matches!(
            resolve_mesh_reference("missing.stl", &root, "l"),
            Err(Error::MeshNotFound { .. })
        ));
        assert!(matches!(
            resolve_mesh_reference("http://x/a.stl", &root, "l"),
            Err(Error::BadMeshReference { .. })
        ));
    }
}
