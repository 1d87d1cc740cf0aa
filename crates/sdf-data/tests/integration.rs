//! The integration tests of `sdf-data`: one binary, one module per area.

mod integration {
    mod cloud_io;
    pub mod common;
    mod dataset;
    mod mesh_io;
    mod props;
    mod sdf;
    mod watertight;
}
