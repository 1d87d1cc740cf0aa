//! The workspace's one file layer: atomic writes (and, in their own modules, output guards and
//! folder locks), so that every crate's outputs behave the same on failure.
//!
//! The principal function is [`write_atomic`].

mod atomic;
mod error;
mod guard;

pub use guard::{Output, check_outputs, resolve};

pub use atomic::{write_atomic, write_atomic_with};
pub use error::{Error, Result};
mod lock;
pub use lock::{
    FolderLock, LockError, LockHolder, lock_folder, lock_folder_breaking_stale, lock_path,
    utc_stamp,
};
