//! Process-level test of the output-folder lock: two `train` commands into one folder, the
//! second refused naming the first; after the first is killed, its lock is reported as stale,
//! not silently broken.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn xtask() -> Command {
    Command::new(env!("CARGO_BIN_EXE_xtask"))
}

#[test]
fn a_second_training_into_a_locked_folder_is_refused() {
    let root =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("train-lock-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let out = root.join("rim");
    let lock = root.join("rim.lock");
    let args = |epochs: &str| {
        vec![
            "train".to_string(),
            "grasp-transfer".into(),
            "--part".into(),
            "rim".into(),
            "--preset".into(),
            "smoke".into(),
            "--epochs".into(),
            epochs.into(),
            "--out".into(),
            out.display().to_string(),
        ]
    };
    // The first: a long run, killed below.
    let mut first = xtask()
        .args(args("100000"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !lock.exists() {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the first training did not take the lock"
        );
        assert!(
            first.try_wait().unwrap().is_none(),
            "the first training ended early"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let second = xtask().args(args("100000")).output().unwrap();
    let stderr = String::from_utf8_lossy(&second.stderr);
    first.kill().unwrap();
    first.wait().unwrap();
    assert!(
        !second.status.success(),
        "the second training ran: {stderr}"
    );
    assert!(
        stderr.contains("is locked by") && stderr.contains(&format!("pid {}", first.id())),
        "{stderr}"
    );
    // Killed: its lock stays and is reported as stale, with its holder; not broken.
    assert!(lock.exists());
    let third = xtask().args(args("100000")).output().unwrap();
    let stderr = String::from_utf8_lossy(&third.stderr);
    assert!(!third.status.success(), "{stderr}");
    assert!(
        stderr.contains("stale lock")
            && stderr.contains(&format!("pid {}", first.id()))
            && stderr.contains("--break-lock"),
        "{stderr}"
    );
    assert!(lock.exists());
    // Broken on request: the run goes ahead and releases the lock when it ends.
    let mut broken = args("1");
    broken.push("--break-lock".into());
    let fourth = xtask().args(broken).output().unwrap();
    let stderr = String::from_utf8_lossy(&fourth.stderr);
    assert!(fourth.status.success(), "{stderr}");
    assert!(!lock.exists(), "the lock was not released");
    assert!(out.join("manifest.json").is_file(), "{stderr}");
    let _ = std::fs::remove_dir_all(&root);
}
