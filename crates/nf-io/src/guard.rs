//! The output guard: no command writes over, or into, what it was given to read.
//!
//! Every path is first resolved the way the operating system will see it when the output is
//! written: the longest prefix that exists is canonicalised (symbolic links, `.` and `..`
//! resolved by the file system), and the remaining components, which name folders and files
//! that do not exist yet, are applied lexically (`..` removes the last component). So
//! `./missing/../points.csv` resolves to the same path as `points.csv`, which a plain
//! `canonicalize` of the whole path (it fails on the missing folder) does not see.
//!
//! [`check_outputs`] then refuses, before any work starts:
//!
//! - an output that is an input, or lies inside an input folder (a model or a data set);
//! - an input that lies inside an output folder (the output would be written around it);
//! - two outputs that are the same file;
//! - a file output that is an existing folder, a folder output that is an existing file, and a
//!   file output without a file name.
//!
//! Every message names both paths as the user gave them and the resolved path.

use std::path::{Component, Path, PathBuf};

use crate::error::{Error, Result, io};

/// One output of a command, as given on its command line.
#[derive(Clone, Copy, Debug)]
pub enum Output<'a> {
    /// A file the command writes (its folder is created if needed).
    File(&'a Path),
    /// A folder the command writes files into (created if needed).
    Folder(&'a Path),
}

impl<'a> Output<'a> {
    /// The path as given.
    pub fn path(&self) -> &'a Path {
        match self {
            Output::File(p) | Output::Folder(p) => p,
        }
    }
}

/// Resolves `path` through its existing ancestors: the longest existing prefix is
/// canonicalised, the rest (which does not exist) is applied lexically, `..` included.
///
/// The result is absolute. A relative path is taken relative to the current folder.
pub fn resolve(path: &Path) -> Result<PathBuf> {
    // `std::path::absolute` joins a relative path to the process's current folder, as the OS
    // does when the path is opened; it keeps `..` for the walk below.
    let absolute = std::path::absolute(path).map_err(io("making absolute", path))?;
    let components: Vec<Component<'_>> = absolute.components().collect();
    // The longest existing prefix (at worst the root, which always exists).
    for split in (1..=components.len()).rev() {
        let prefix: PathBuf = components[..split].iter().collect();
        let Ok(mut resolved) = std::fs::canonicalize(&prefix) else {
            continue;
        };
        for c in &components[split..] {
            match c {
                Component::ParentDir => {
                    resolved.pop();
                }
                Component::CurDir => {}
                Component::Normal(name) => resolved.push(name),
                // Only the first components of an absolute path are a root or a prefix.
                Component::RootDir | Component::Prefix(_) => resolved.push(c.as_os_str()),
            }
        }
        return Ok(resolved);
    }
    // Not even the root could be canonicalised: report the OS error of the whole path.
    Err(io("resolving", path)(
        std::fs::canonicalize(&absolute)
            .err()
            .unwrap_or_else(|| std::io::Error::other("no existing ancestor")),
    ))
}

/// Refuses outputs that would overwrite or write into an input, inputs inside an output folder,
/// two outputs that are one file, and outputs of the wrong kind (see the module docs).
///
/// Call it at the top of a command, before any work, with every file and folder the command
/// reads (`inputs`) and writes (`outputs`), including the files that travel with a given one
/// (a checkpoint's config beside its weights).
pub fn check_outputs(inputs: &[&Path], outputs: &[Output<'_>]) -> Result<()> {
    let inputs: Vec<(&Path, PathBuf)> = inputs
        .iter()
        .map(|p| Ok((*p, resolve(p)?)))
        .collect::<Result<_>>()?;
    let mut seen: Vec<(&Path, PathBuf)> = Vec::with_capacity(outputs.len());
    for out in outputs {
        let given = out.path();
        let resolved = resolve(given)?;
        match out {
            Output::File(_) => {
                if given.file_name().is_none() || resolved.file_name().is_none() {
                    return Err(Error::NoFileName {
                        path: given.to_path_buf(),
                    });
                }
                if resolved.is_dir() {
                    return Err(Error::OutputKind {
                        output: given.to_path_buf(),
                        resolved,
                        expected: "a file",
                        found: "an existing folder",
                    });
                }
            }
            Output::Folder(_) => {
                if resolved.exists() && !resolved.is_dir() {
                    return Err(Error::OutputKind {
                        output: given.to_path_buf(),
                        resolved,
                        expected: "a folder",
                        found: "an existing file",
                    });
                }
            }
        }
        for (input, input_resolved) in &inputs {
            let relation = if resolved == *input_resolved {
                Some("is the input")
            } else if resolved.starts_with(input_resolved) {
                Some("lies inside the input")
            } else if input_resolved.starts_with(&resolved) {
                Some("is a folder around the input")
            } else {
                None
            };
            if let Some(relation) = relation {
                return Err(Error::OutputIsInput {
                    output: given.to_path_buf(),
                    input: input.to_path_buf(),
                    relation,
                    output_resolved: resolved,
                    input_resolved: input_resolved.clone(),
                });
            }
        }
        if let Some((first, _)) = seen.iter().find(|(_, r)| *r == resolved) {
            return Err(Error::OutputTwice {
                first: first.to_path_buf(),
                second: given.to_path_buf(),
                resolved,
            });
        }
        seen.push((given, resolved));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A folder with `points.csv` and a model folder `m/` holding `model.json`.
    fn fixture() -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("points.csv"), b"0,0,0\n").unwrap();
        std::fs::create_dir(dir.path().join("m")).unwrap();
        std::fs::write(dir.path().join("m/model.json"), b"{}").unwrap();
        dir
    }

    fn refused(inputs: &[&Path], outputs: &[Output<'_>]) -> String {
        match check_outputs(inputs, outputs) {
            Err(e) => e.to_string(),
            Ok(()) => panic!("{outputs:?} was accepted with inputs {inputs:?}"),
        }
    }

    #[test]
    fn a_missing_folder_and_dot_dot_lead_back_to_the_input() {
        let dir = fixture();
        let input = dir.path().join("points.csv");
        let out = dir.path().join("missing/../points.csv");
        // The old guard canonicalised the whole path, which fails on `missing`.
        assert!(std::fs::canonicalize(&out).is_err());
        assert_eq!(resolve(&out).unwrap(), resolve(&input).unwrap());
        let msg = refused(&[&input], &[Output::File(&out)]);
        assert!(msg.contains("missing/../points.csv"), "{msg}");
        assert!(msg.contains("is the input"), "{msg}");
        // Several missing levels.
        let out = dir.path().join("a/b/../../m/../points.csv");
        refused(&[&input], &[Output::File(&out)]);
    }

    #[test]
    fn a_relative_spelling_is_the_same_file() {
        let dir = fixture();
        let input = dir.path().join("points.csv");
        // `m/./../points.csv` goes through an existing folder, `.` and `..`.
        let out = dir.path().join("m/./../points.csv");
        refused(&[&input], &[Output::File(&out)]);
        // A relative path resolves against the current folder.
        let cwd = std::env::current_dir().unwrap();
        assert_eq!(
            resolve(Path::new("x/../y.txt")).unwrap(),
            resolve(&cwd).unwrap().join("y.txt")
        );
    }

    #[cfg(unix)]
    #[test]
    fn symbolic_links_are_followed() {
        let dir = fixture();
        let input = dir.path().join("points.csv");
        // A link to the input file.
        let link = dir.path().join("link.csv");
        std::os::unix::fs::symlink(&input, &link).unwrap();
        refused(&[&input], &[Output::File(&link)]);
        // A link to the folder, then a missing folder and `..`.
        let dlink = dir.path().join("dlink");
        std::os::unix::fs::symlink(dir.path().join("m"), &dlink).unwrap();
        let out = dlink.join("new/../model.json");
        let msg = refused(&[&dir.path().join("m")], &[Output::File(&out)]);
        assert!(msg.contains("lies inside the input"), "{msg}");
        // `link/..` is the link target's parent (as the OS resolves it), not the link's.
        let deep = dir.path().join("m/deeper");
        std::fs::create_dir(&deep).unwrap();
        let l2 = dir.path().join("l2");
        std::os::unix::fs::symlink(&deep, &l2).unwrap();
        assert_eq!(
            resolve(&l2.join("../model.json")).unwrap(),
            resolve(&dir.path().join("m/model.json")).unwrap()
        );
    }

    #[test]
    fn an_output_inside_an_input_folder_is_refused() {
        let dir = fixture();
        let model = dir.path().join("m");
        let msg = refused(&[&model], &[Output::File(&model.join("model.json"))]);
        assert!(msg.contains("lies inside the input"), "{msg}");
        // A new file in the model folder too: the folder is the model.
        refused(&[&model], &[Output::File(&model.join("grasps.json"))]);
        // And through a missing sub-folder.
        refused(&[&model], &[Output::File(&model.join("x/y/z.json"))]);
    }

    #[test]
    fn an_input_inside_an_output_folder_is_refused() {
        let dir = fixture();
        let input = dir.path().join("m/model.json");
        let msg = refused(&[&input], &[Output::Folder(dir.path())]);
        assert!(msg.contains("folder around the input"), "{msg}");
    }

    #[test]
    fn separate_outputs_are_accepted() {
        let dir = fixture();
        let input = dir.path().join("points.csv");
        let model = dir.path().join("m");
        check_outputs(
            &[&input, &model],
            &[
                Output::File(&dir.path().join("out.csv")),
                Output::File(&dir.path().join("new/sub/../out.png")),
                Output::Folder(&dir.path().join("report")),
                // A sibling whose name starts like the input's is not inside it.
                Output::File(&dir.path().join("m2/model.json")),
                Output::File(&dir.path().join("points.csv.bak")),
            ],
        )
        .unwrap();
    }

    #[test]
    fn two_outputs_that_are_one_file_are_refused() {
        let dir = fixture();
        let a = dir.path().join("out.json");
        let b = dir.path().join("m/../out.json");
        let msg = refused(&[], &[Output::File(&a), Output::File(&b)]);
        assert!(msg.contains("given twice"), "{msg}");
    }

    #[test]
    fn outputs_of_the_wrong_kind_are_refused() {
        let dir = fixture();
        let msg = refused(&[], &[Output::File(&dir.path().join("m"))]);
        assert!(msg.contains("existing folder"), "{msg}");
        let msg = refused(&[], &[Output::Folder(&dir.path().join("points.csv"))]);
        assert!(msg.contains("existing file"), "{msg}");
        assert!(matches!(
            check_outputs(&[], &[Output::File(Path::new(".."))]),
            Err(Error::NoFileName { .. })
        ));
        // `x/..` has a file name as given but resolves to a folder.
        let up = dir.path().join("m/..");
        assert!(check_outputs(&[], &[Output::File(&up)]).is_err());
    }
}
