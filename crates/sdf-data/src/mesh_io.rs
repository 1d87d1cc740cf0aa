//! Reading and writing triangle meshes: OBJ, STL (ASCII and binary) and PLY (ASCII and binary little-endian).
//!
//! Every reader checks what it returns ([`TriangleMesh::validate`]): at least one face, indices in
//! range, finite vertices. Headers that announce more data than the file holds are refused before
//! anything is allocated for them.

mod obj;
mod ply;
mod stl;

use std::path::Path;

use crate::error::{Error, Result};
use crate::mesh::TriangleMesh;

pub(crate) use self::ply::{read_ply_data, write_ply_bytes};

/// Mesh file formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshFormat {
    /// Wavefront OBJ (positions and faces; polygons are fan-triangulated).
    Obj,
    /// STL, ASCII or binary (detected from the content).
    Stl,
    /// PLY, ASCII or binary little-endian.
    Ply,
}

impl MeshFormat {
    /// The format named by the extension of `path` (case-insensitive).
    pub fn from_path(path: &Path) -> Result<Self> {
        let ext = extension(path);
        match ext.as_str() {
            "obj" => Ok(MeshFormat::Obj),
            "stl" => Ok(MeshFormat::Stl),
            "ply" => Ok(MeshFormat::Ply),
            _ => Err(Error::UnknownFormat {
                path: path.to_path_buf(),
                extension: ext,
                expected: "`.obj`, `.stl` or `.ply`",
            }),
        }
    }
}

/// Lower-case extension of `path`, empty when it has none.
/// Parses the three coordinates of a text vertex record (OBJ `v`, ASCII STL `vertex`),
/// naming the line of a missing or malformed number.
pub(crate) fn parse_xyz<'a>(
    tokens: &mut impl Iterator<Item = &'a str>,
    path: &Path,
    line_no: usize,
) -> Result<[f64; 3]> {
    let mut c = [0.0f64; 3];
    for (k, slot) in c.iter_mut().enumerate() {
        let tok = tokens.next().ok_or_else(|| {
            Error::parse(
                path,
                line_no,
                format!("vertex has {k} coordinates, expected 3"),
            )
        })?;
        *slot = tok
            .parse()
            .map_err(|_| Error::parse(path, line_no, format!("malformed number `{tok}`")))?;
    }
    Ok(c)
}

pub(crate) fn extension(path: &Path) -> String {
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default()
}

/// Reads the whole file, mapping "not found" to [`Error::NotFound`].
pub(crate) fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// Reads a triangle mesh, the format chosen by the extension (`.obj`, `.stl`, `.ply`).
///
/// STL files are welded (bit-identical corners become one vertex), so a closed STL solid is
/// watertight in the sense of [`crate::WatertightMesh`].
pub fn read_mesh(path: &Path) -> Result<TriangleMesh> {
    let format = MeshFormat::from_path(path)?;
    let bytes = read_bytes(path)?;
    read_mesh_bytes(&bytes, format, path)
}

/// Parses mesh `bytes` of the given format; `path` is only used in error messages.
pub fn read_mesh_bytes(bytes: &[u8], format: MeshFormat, path: &Path) -> Result<TriangleMesh> {
    let mesh = match format {
        MeshFormat::Obj => obj::read(bytes, path)?,
        MeshFormat::Stl => stl::read(bytes, path)?,
        MeshFormat::Ply => {
            let data = read_ply_data(bytes, path)?;
            data.into_mesh(path)?
        }
    };
    mesh.validate_named(path)?;
    Ok(mesh)
}

/// Writes a mesh atomically, the format chosen by the extension (`.obj` or `.ply`; PLY is binary little-endian).
pub fn write_mesh(path: &Path, mesh: &TriangleMesh) -> Result<()> {
    let bytes = match MeshFormat::from_path(path)? {
        MeshFormat::Obj => obj::write(mesh),
        MeshFormat::Ply => write_ply_bytes(&mesh.vertices, None, Some(&mesh.faces), true),
        MeshFormat::Stl => {
            return Err(Error::UnknownFormat {
                path: path.to_path_buf(),
                extension: "stl".into(),
                expected: "`.obj` or `.ply` for writing",
            });
        }
    };
    write_atomic(path, &bytes)
}

/// Writes `bytes` to `path` atomically ([`nf_io::write_atomic`]: a temporary file in the same
/// folder, persisted by one rename, removed on every failure).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    nf_io::write_atomic(path, bytes).map_err(|e| Error::io(path, e.into()))
}
