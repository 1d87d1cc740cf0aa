//! The integration tests of `sdf-data`: one binary, one module per area.

mod integration {
    pub mod common;
    mod mesh_io;
    mod sdf;
    mod watertight;
}
