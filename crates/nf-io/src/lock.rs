//! Advisory folder locks: one long command at a time writes a given output folder.
//!
//! The lock of folder `D` is the file `D.lock` beside it (outside the folder, so that moving
//! the folder aside keeps the lock where it was). It is created with `create_new` (atomic: of
//! two commands racing for it, exactly one creates it) and holds the holder's pid, host, start
//! time (seconds since the Unix epoch) and a label of what it does, one `key=value` per line.
//! [`FolderLock`] removes it when dropped, so a command that returns (successfully or with an
//! error) or panics and unwinds releases it.
//!
//! A `kill -9` leaves the file behind. A lock whose holder is no longer alive (its pid is not
//! running on this host, checked through `/proc`) is **stale**: [`lock_folder`] reports it with
//! its holder ([`LockError::Stale`]) and does not break it, because a stale lock usually means a
//! run was killed half-way and its folder deserves a look. [`lock_folder_breaking_stale`] (the
//! commands' `--break-lock`, or `--restart`) removes a stale lock and takes it; a live one is
//! never broken. Where liveness cannot be told (another host, no `/proc`), the lock counts as
//! live and its file has to be removed by hand.
//!
//! The lock is advisory: only code that takes it is kept out.

use std::io::Write;
use std::path::{Path, PathBuf};

/// Who holds a lock: the content of the lock file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LockHolder {
    /// Process id.
    pub pid: u32,
    /// Host name (`/proc/sys/kernel/hostname`, or `unknown`).
    pub host: String,
    /// Start time, seconds since the Unix epoch.
    pub started_unix: u64,
    /// What it does (a command line, a label).
    pub label: String,
}

impl std::fmt::Display for LockHolder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "pid {} on `{}` since {} ({})",
            self.pid,
            self.host,
            format_utc(self.started_unix),
            self.label
        )
    }
}

/// Why a folder could not be locked.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another live process holds the lock.
    #[error("`{folder}` is locked by {holder}: another command is writing it (lock file `{lock}`)")]
    Held {
        /// The folder.
        folder: PathBuf,
        /// The lock file.
        lock: PathBuf,
        /// Its holder.
        holder: LockHolder,
    },
    /// The lock's holder is gone (killed, crashed): reported, not broken.
    #[error(
        "`{folder}` has a stale lock: {holder} is no longer running (killed or crashed while writing it); look at the folder, then break the lock (lock file `{lock}`)"
    )]
    Stale {
        /// The folder.
        folder: PathBuf,
        /// The lock file.
        lock: PathBuf,
        /// Its former holder.
        holder: LockHolder,
    },
    /// The lock file exists but cannot be read as a lock (being written right now, or damaged).
    #[error("`{folder}` is locked, but its lock file `{lock}` cannot be read as a lock: {reason}")]
    Unreadable {
        /// The folder.
        folder: PathBuf,
        /// The lock file.
        lock: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// An OS operation on the lock file failed.
    #[error("{action} the lock file `{lock}`: {source}")]
    Io {
        /// What was being done.
        action: &'static str,
        /// The lock file.
        lock: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
}

/// A held lock; dropping it removes the lock file (if it is still this holder's).
#[derive(Debug)]
pub struct FolderLock {
    lock: PathBuf,
    holder: LockHolder,
}

impl FolderLock {
    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.lock
    }

    /// This process's entry in it.
    pub fn holder(&self) -> &LockHolder {
        &self.holder
    }
}

impl Drop for FolderLock {
    fn drop(&mut self) {
        // Remove only our own lock: if it was broken and retaken meanwhile, it is someone else's.
        if read_holder(&self.lock).is_ok_and(|h| h == self.holder) {
            let _ = std::fs::remove_file(&self.lock);
        }
    }
}

/// The lock file of `folder`: `folder.lock` beside it.
pub fn lock_path(folder: &Path) -> PathBuf {
    let mut name = folder
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_else(|| "folder".into());
    name.push(".lock");
    match folder.parent() {
        Some(p) => p.join(name),
        None => PathBuf::from(name),
    }
}

/// Takes the lock of `folder` (creating its parent folder if needed), recording `label`.
///
/// Refuses a lock held by a live process ([`LockError::Held`]) and reports a stale one
/// ([`LockError::Stale`]) without breaking it.
pub fn lock_folder(folder: &Path, label: &str) -> Result<FolderLock, LockError> {
    acquire(folder, label, false)
}

/// Like [`lock_folder`], but a stale lock (holder not running) is removed and taken over.
pub fn lock_folder_breaking_stale(folder: &Path, label: &str) -> Result<FolderLock, LockError> {
    acquire(folder, label, true)
}

fn acquire(folder: &Path, label: &str, break_stale: bool) -> Result<FolderLock, LockError> {
    let lock = lock_path(folder);
    if let Some(parent) = lock.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|source| LockError::Io {
            action: "creating the folder of",
            lock: lock.clone(),
            source,
        })?;
    }
    let holder = LockHolder {
        pid: std::process::id(),
        host: host_name(),
        started_unix: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0),
        label: label.replace('\n', " "),
    };
    // Two tries: the second after a stale lock was broken.
    for _ in 0..2 {
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&lock)
        {
            Ok(mut f) => {
                let written = f
                    .write_all(encode(&holder).as_bytes())
                    .and_then(|()| f.sync_all());
                if let Err(source) = written {
                    let _ = std::fs::remove_file(&lock);
                    return Err(LockError::Io {
                        action: "writing",
                        lock,
                        source,
                    });
                }
                return Ok(FolderLock { lock, holder });
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                let other = read_holder(&lock).map_err(|reason| LockError::Unreadable {
                    folder: folder.to_path_buf(),
                    lock: lock.clone(),
                    reason,
                })?;
                if is_alive(&other) != Some(false) {
                    return Err(LockError::Held {
                        folder: folder.to_path_buf(),
                        lock,
                        holder: other,
                    });
                }
                if !break_stale {
                    return Err(LockError::Stale {
                        folder: folder.to_path_buf(),
                        lock,
                        holder: other,
                    });
                }
                // Break it: move it to a name of our own first, so that of two processes
                // breaking the same stale lock only one removes it.
                let aside = lock.with_extension(format!("lock.broken-{}", std::process::id()));
                if std::fs::rename(&lock, &aside).is_ok() {
                    let _ = std::fs::remove_file(&aside);
                }
            }
            Err(source) => {
                return Err(LockError::Io {
                    action: "creating",
                    lock,
                    source,
                });
            }
        }
    }
    // Someone else took it between our break and our retry.
    let other = read_holder(&lock).map_err(|reason| LockError::Unreadable {
        folder: folder.to_path_buf(),
        lock: lock.clone(),
        reason,
    })?;
    Err(LockError::Held {
        folder: folder.to_path_buf(),
        lock,
        holder: other,
    })
}

fn encode(h: &LockHolder) -> String {
    format!(
        "pid={}\nhost={}\nstarted_unix={}\nlabel={}\n",
        h.pid, h.host, h.started_unix, h.label
    )
}

/// Reads a lock file (at most 64 KiB).
fn read_holder(lock: &Path) -> Result<LockHolder, String> {
    use std::io::Read;
    let f = std::fs::File::open(lock).map_err(|e| e.to_string())?;
    let mut text = String::new();
    f.take(64 * 1024)
        .read_to_string(&mut text)
        .map_err(|e| e.to_string())?;
    let field = |key: &str| -> Result<&str, String> {
        text.lines()
            .find_map(|l| l.strip_prefix(key)?.strip_prefix('='))
            .ok_or_else(|| format!("no `{key}` line"))
    };
    Ok(LockHolder {
        pid: field("pid")?
            .parse()
            .map_err(|e| format!("pid is not a number ({e})"))?,
        host: field("host")?.to_string(),
        started_unix: field("started_unix")?
            .parse()
            .map_err(|e| format!("started_unix is not a number ({e})"))?,
        label: field("label").unwrap_or("").to_string(),
    })
}

/// Whether the holder runs: `Some(false)` only when it certainly does not (same host, `/proc`
/// mounted, no such pid).
fn is_alive(h: &LockHolder) -> Option<bool> {
    if h.host != host_name() || !Path::new("/proc/self").exists() {
        return None;
    }
    if h.pid == std::process::id() {
        // Our own pid: a lock of this very process (a second lock of the same folder).
        return Some(true);
    }
    Some(Path::new("/proc").join(h.pid.to_string()).exists())
}

fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::fs::read_to_string("/etc/hostname"))
        .map(|s| s.trim().to_string())
        .ok()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "unknown".into())
}

/// `YYYY-MM-DD HH:MM:SS UTC` of seconds since the Unix epoch.
fn format_utc(secs: u64) -> String {
    let (y, m, d, hh, mm, ss) = civil(secs);
    format!("{y:04}-{m:02}-{d:02} {hh:02}:{mm:02}:{ss:02} UTC")
}

/// `YYYYMMDDTHHMMSSZ` of seconds since the Unix epoch: a time stamp for file names (no
/// spaces, no colons), e.g. the name a folder is moved aside to.
pub fn utc_stamp(secs: u64) -> String {
    let (y, m, d, hh, mm, ss) = civil(secs);
    format!("{y:04}{m:02}{d:02}T{hh:02}{mm:02}{ss:02}Z")
}

/// (year, month, day, hour, minute, second) in UTC (civil-from-days, H. Hinnant).
fn civil(secs: u64) -> (i64, i64, i64, u64, u64, u64) {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d, rem / 3600, rem / 60 % 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn second_lock_is_refused_naming_the_holder_and_released_on_drop() {
        let dir = tempfile::tempdir().unwrap();
        let folder = dir.path().join("models").join("rim");
        let first = lock_folder(&folder, "train rim").unwrap();
        assert_eq!(first.path(), dir.path().join("models").join("rim.lock"));
        let err = lock_folder(&folder, "train rim again").unwrap_err();
        match &err {
            LockError::Held { holder, .. } => {
                assert_eq!(holder.pid, std::process::id());
                assert_eq!(holder.label, "train rim");
            }
            e => panic!("expected a held lock, got {e}"),
        }
        let msg = err.to_string();
        assert!(
            msg.contains("rim.lock") && msg.contains(&format!("pid {}", std::process::id())),
            "{msg}"
        );
        // Breaking refuses a live lock too.
        assert!(matches!(
            lock_folder_breaking_stale(&folder, "x"),
            Err(LockError::Held { .. })
        ));
        drop(first);
        assert!(!lock_path(&folder).exists());
        let again = lock_folder(&folder, "third").unwrap();
        assert_eq!(again.holder().label, "third");
    }

    #[test]
    fn stale_lock_is_reported_not_broken_unless_asked() {
        let dir = tempfile::tempdir().unwrap();
        let folder = dir.path().join("m");
        // A holder that cannot be running: a pid above the kernel's maximum (2^22).
        let dead = LockHolder {
            pid: 4_194_304 + 17,
            host: host_name(),
            started_unix: 1_700_000_000,
            label: "killed run".into(),
        };
        std::fs::write(lock_path(&folder), encode(&dead)).unwrap();
        let err = lock_folder(&folder, "new").unwrap_err();
        match &err {
            LockError::Stale { holder, .. } => assert_eq!(holder, &dead),
            e => panic!("expected a stale lock, got {e}"),
        }
        let msg = err.to_string();
        assert!(
            msg.contains("stale")
                && msg.contains("pid 4194321")
                && msg.contains("2023-11-14 22:13:20 UTC")
                && msg.contains("killed run"),
            "{msg}"
        );
        // Still there: reporting did not break it.
        assert_eq!(read_holder(&lock_path(&folder)).unwrap(), dead);
        let taken = lock_folder_breaking_stale(&folder, "new").unwrap();
        assert_eq!(taken.holder().pid, std::process::id());
        assert_eq!(
            read_holder(&lock_path(&folder)).unwrap().label,
            "new",
            "the lock file is ours now"
        );
        drop(taken);
        assert!(!lock_path(&folder).exists());
        let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert!(leftovers.is_empty(), "{leftovers:?}");
    }

    #[test]
    fn a_lock_of_another_live_process_is_held_and_stale_once_it_is_gone() {
        let dir = tempfile::tempdir().unwrap();
        let folder = dir.path().join("m");
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        let other = LockHolder {
            pid: child.id(),
            host: host_name(),
            started_unix: 1_700_000_000,
            label: "other".into(),
        };
        std::fs::write(lock_path(&folder), encode(&other)).unwrap();
        let held = lock_folder_breaking_stale(&folder, "x");
        child.kill().unwrap();
        child.wait().unwrap();
        match held {
            Err(LockError::Held { holder, .. }) => assert_eq!(holder, other),
            r => panic!("a live holder's lock must be held, got {r:?}"),
        }
        match lock_folder(&folder, "x") {
            Err(LockError::Stale { holder, .. }) => assert_eq!(holder, other),
            r => panic!("a gone holder's lock must be stale, got {r:?}"),
        }
    }

    #[test]
    fn unreadable_and_foreign_host_locks_are_not_broken() {
        let dir = tempfile::tempdir().unwrap();
        let folder = dir.path().join("m");
        std::fs::write(lock_path(&folder), b"").unwrap();
        let err = lock_folder_breaking_stale(&folder, "x").unwrap_err();
        assert!(matches!(err, LockError::Unreadable { .. }), "{err}");
        let far = LockHolder {
            pid: 4_194_304 + 17,
            host: "another-host-that-is-not-this-one".into(),
            started_unix: 0,
            label: "elsewhere".into(),
        };
        std::fs::write(lock_path(&folder), encode(&far)).unwrap();
        let err = lock_folder_breaking_stale(&folder, "x").unwrap_err();
        assert!(matches!(err, LockError::Held { .. }), "{err}");
        assert!(err.to_string().contains("1970-01-01 00:00:00 UTC"), "{err}");
    }

    #[test]
    fn a_lock_dropped_after_being_broken_and_retaken_leaves_the_new_one() {
        let dir = tempfile::tempdir().unwrap();
        let folder = dir.path().join("m");
        let mine = lock_folder(&folder, "mine").unwrap();
        // Someone replaced the file (broke our lock by hand and took it).
        let theirs = LockHolder {
            pid: 1,
            host: "h".into(),
            started_unix: 5,
            label: "theirs".into(),
        };
        std::fs::write(lock_path(&folder), encode(&theirs)).unwrap();
        drop(mine);
        assert_eq!(read_holder(&lock_path(&folder)).unwrap(), theirs);
    }

    #[test]
    fn utc_dates() {
        // Independent truth: `date -u -d @SECS`.
        assert_eq!(format_utc(0), "1970-01-01 00:00:00 UTC");
        assert_eq!(format_utc(951_782_400), "2000-02-29 00:00:00 UTC");
        assert_eq!(format_utc(1_700_000_000), "2023-11-14 22:13:20 UTC");
        assert_eq!(utc_stamp(1_700_000_000), "20231114T221320Z");
    }
}
