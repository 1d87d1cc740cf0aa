//! The workspace's one file layer: atomic writes (and, in their own modules, output guards,
//! folder locks and the CSV tables of numbers, joint trajectories among them), so that every
//! crate's outputs behave the same on failure and every CSV is read and written one way.
//!
//! The principal function is [`write_atomic`].

mod atomic;
mod error;
mod guard;
pub mod table;

pub use guard::{Output, check_outputs, resolve};

pub use table::{
    JointCsv, MAX_CSV_BYTES, Table, parse_joint_csv, read_joint_csv, read_table, write_joint_csv,
    write_table,
};

pub use atomic::{write_atomic, write_atomic_with};
pub use error::{Error, Result};
mod lock;
pub use lock::{
    FolderLock, LockError, LockHolder, lock_folder, lock_folder_breaking_stale, lock_path,
    utc_stamp,
};
