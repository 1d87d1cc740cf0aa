//! `nf-fuzz`: the fuzzing harness's process, run by `cargo xtask fuzz <reader|all> --execs N [--seed S]`.
//!
//! A supervisor runs each reader's executions in a worker process (this binary with `--worker`)
//! and restarts it after a finding that ends the process. The worker holds the bounds:
//! - a global allocator that refuses any single allocation over `--max-alloc-mib` (256 MiB by
//!   default) during an execution: it reports the execution and exits with [`EXIT_OVER_BOUND`];
//! - a watchdog thread that reports an execution running longer than `--timeout-ms` (2000 ms by
//!   default) as a hang and exits with [`EXIT_HANG`]; an execution that finishes over the bound
//!   is reported as a hang too;
//! - `catch_unwind` around every execution (a panic is a crash; the worker goes on).
//!
//! Before each execution the worker records its index in a progress file, so a death the worker
//! cannot report (a stack overflow, a signal) is still attributed to its input. Inputs are a pure
//! function of (reader, seed, index) ([`nf_fuzz::input`]): the supervisor regenerates each
//! finding's input and writes it to `<out>/<reader>/<kind>-<index>.bin` with a `.txt` beside it.

use std::alloc::{GlobalAlloc, Layout, System};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use nf_fuzz::{Execution, Reader, Target};

/// Exit status of a worker that refused an over-bound allocation.
const EXIT_OVER_BOUND: i32 = 86;
/// Exit status of a worker whose execution ran past the time bound.
const EXIT_HANG: i32 = 87;
/// Findings whose input is written to disk, per reader, kind and panic location.
const SAVED_PER_PLACE: usize = 5;

/// The largest single allocation allowed during an execution (bytes).
static LIMIT: AtomicUsize = AtomicUsize::new(usize::MAX);
/// `true` while an execution runs: only then is the bound enforced.
static ARMED: AtomicBool = AtomicBool::new(false);
/// Index of the running execution.
static CURRENT: AtomicU64 = AtomicU64::new(0);
/// Start of the running execution, nanoseconds after [`epoch`] (0 when idle).
static STARTED_NS: AtomicU64 = AtomicU64::new(0);

fn epoch() -> Instant {
    static EPOCH: OnceLock<Instant> = OnceLock::new();
    *EPOCH.get_or_init(Instant::now)
}

/// The system allocator with a bound on every single allocation.
struct Bounded;

fn over_bound(size: usize) -> ! {
    // Disarm first, so that reporting may allocate.
    ARMED.store(false, Ordering::SeqCst);
    let idx = CURRENT.load(Ordering::SeqCst);
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "overalloc {idx} {size}");
    let _ = out.flush();
    std::process::exit(EXIT_OVER_BOUND);
}

// SAFETY: every method forwards to `System` with the caller's layout; the bound check only
// decides whether to forward (it never hands out memory itself).
unsafe impl GlobalAlloc for Bounded {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() > LIMIT.load(Ordering::Relaxed) && ARMED.load(Ordering::Relaxed) {
            over_bound(layout.size());
        }
        // SAFETY: the caller upholds `GlobalAlloc::alloc`'s contract, forwarded unchanged.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if layout.size() > LIMIT.load(Ordering::Relaxed) && ARMED.load(Ordering::Relaxed) {
            over_bound(layout.size());
        }
        // SAFETY: as in `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by `System` with `layout` (every allocation goes there).
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > LIMIT.load(Ordering::Relaxed) && ARMED.load(Ordering::Relaxed) {
            over_bound(new_size);
        }
        // SAFETY: as in `dealloc`, and the caller upholds `realloc`'s contract.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Bounded = Bounded;

/// Options shared by the supervisor and its workers.
#[derive(Clone, Debug)]
struct Options {
    execs: u64,
    seed: u64,
    timeout_ms: u64,
    max_alloc_mib: f64,
    out: PathBuf,
}

fn usage() -> String {
    let names: Vec<&str> = Reader::ALL.iter().map(|r| r.name()).collect();
    format!(
        "usage: nf-fuzz <reader|all> --execs N [--seed S] [--out DIR] [--timeout-ms T] [--max-alloc-mib M]\n       nf-fuzz replay <reader> FILE...\nreaders: {}",
        names.join(", ")
    )
}

fn parse_u64(flag: &str, v: Option<&String>) -> Result<u64, String> {
    let v = v.ok_or_else(|| format!("{flag} needs a value"))?;
    v.replace('_', "")
        .parse()
        .map_err(|_| format!("{flag}: `{v}` is not a non-negative integer"))
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = if args.first().map(String::as_str) == Some("--worker") {
        worker(&args[1..])
    } else if args.first().map(String::as_str) == Some("replay") {
        replay(&args[1..])
    } else {
        supervisor(&args)
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("nf-fuzz: {e}");
            ExitCode::from(2)
        }
    }
}

/// Parses `--flag value` pairs after the positional argument(s).
fn options(args: &[String]) -> Result<(Options, Vec<(String, String)>), String> {
    let mut o = Options {
        execs: 0,
        seed: 0,
        timeout_ms: 2000,
        max_alloc_mib: 256.0,
        out: PathBuf::from("target/fuzz"),
    };
    let mut rest = Vec::new();
    let mut i = 0;
    while i < args.len() {
        let flag = args[i].as_str();
        let value = args.get(i + 1);
        match flag {
            "--execs" => o.execs = parse_u64(flag, value)?,
            "--seed" => o.seed = parse_u64(flag, value)?,
            "--timeout-ms" => o.timeout_ms = parse_u64(flag, value)?.max(1),
            "--max-alloc-mib" => {
                let v = value.ok_or_else(|| format!("{flag} needs a value"))?;
                o.max_alloc_mib = v
                    .parse::<f64>()
                    .ok()
                    .filter(|m| m.is_finite() && *m > 0.0)
                    .ok_or_else(|| format!("{flag}: `{v}` is not a positive number of MiB"))?;
            }
            "--out" => o.out = PathBuf::from(value.ok_or_else(|| format!("{flag} needs a value"))?),
            f if f.starts_with("--") => {
                rest.push((
                    f.to_string(),
                    value.cloned().ok_or_else(|| format!("{f} needs a value"))?,
                ));
            }
            other => return Err(format!("unexpected argument `{other}`\n{}", usage())),
        }
        i += 2;
    }
    Ok((o, rest))
}

/// Counts of one reader's run.
#[derive(Clone, Debug, Default)]
struct Stats {
    execs: u64,
    accepted: u64,
    crashes: u64,
    hangs: u64,
    over_bound: u64,
    /// Executions over the time bound once that ran within it when repeated alone (the machine
    /// stalled, not the reader): reported, not counted as hangs.
    stalls: u64,
    seconds: f64,
    /// Distinct places (panic locations, or the kind of finding) and how often each occurred.
    places: Vec<(String, u64)>,
}

impl Stats {
    /// Counts a finding at `place`; `true` when its input should be saved.
    fn note(&mut self, place: &str) -> bool {
        if let Some(p) = self.places.iter_mut().find(|(k, _)| k == place) {
            p.1 += 1;
            p.1 <= SAVED_PER_PLACE as u64
        } else {
            self.places.push((place.to_string(), 1));
            true
        }
    }
}

fn supervisor(args: &[String]) -> Result<ExitCode, String> {
    let which = args.first().ok_or_else(usage)?;
    let (o, rest) = options(&args[1..])?;
    if let Some((f, _)) = rest.first() {
        return Err(format!("unknown option `{f}`\n{}", usage()));
    }
    if o.execs == 0 {
        return Err(format!("--execs N (N > 0) is required\n{}", usage()));
    }
    let readers: Vec<Reader> = if which == "all" {
        Reader::ALL.to_vec()
    } else {
        vec![
            Reader::from_name(which)
                .ok_or_else(|| format!("unknown reader `{which}`\n{}", usage()))?,
        ]
    };
    let exe = std::env::current_exe().map_err(|e| format!("locating nf-fuzz: {e}"))?;
    std::fs::create_dir_all(&o.out).map_err(|e| format!("creating `{}`: {e}", o.out.display()))?;
    println!(
        "nf-fuzz: seed {}, {} executions per reader, single allocations over {} MiB and executions over {} ms are findings; inputs of findings under `{}`",
        o.seed,
        o.execs,
        o.max_alloc_mib,
        o.timeout_ms,
        o.out.display()
    );
    println!(
        "{:<12} {:>10} {:>9} {:>10} {:>9} {:>8} {:>6} {:>10}",
        "reader", "execs", "seconds", "execs/s", "accepted", "crashes", "hangs", "over-bound"
    );
    let mut all = Vec::new();
    for r in readers {
        let s = fuzz_reader(&exe, r, &o)?;
        println!(
            "{:<12} {:>10} {:>9.1} {:>10.0} {:>9} {:>8} {:>6} {:>10}",
            r.name(),
            s.execs,
            s.seconds,
            s.execs as f64 / s.seconds.max(1e-9),
            s.accepted,
            s.crashes,
            s.hangs,
            s.over_bound
        );
        for (place, n) in &s.places {
            println!("    {n} × {place}");
        }
        if s.stalls > 0 {
            println!(
                "    {} executions over the time bound ran within it when repeated alone (machine stalls, not hangs)",
                s.stalls
            );
        }
        all.push((r, s));
    }
    let summary = serde_json::json!({
        "seed": o.seed,
        "execs_per_reader": o.execs,
        "max_alloc_mib": o.max_alloc_mib,
        "timeout_ms": o.timeout_ms,
        "readers": all.iter().map(|(r, s)| serde_json::json!({
            "reader": r.name(),
            "execs": s.execs,
            "seconds": s.seconds,
            "accepted": s.accepted,
            "crashes": s.crashes,
            "hangs": s.hangs,
            "over_bound_allocations": s.over_bound,
            "unconfirmed_stalls": s.stalls,
            "places": s.places,
        })).collect::<Vec<_>>(),
    });
    let path = o.out.join("summary.json");
    let text = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?;
    std::fs::write(&path, text + "\n").map_err(|e| format!("writing `{}`: {e}", path.display()))?;
    let findings: u64 = all
        .iter()
        .map(|(_, s)| s.crashes + s.hangs + s.over_bound)
        .sum();
    if findings > 0 {
        println!(
            "nf-fuzz: {findings} findings; inputs under `{}`",
            o.out.display()
        );
        Ok(ExitCode::from(1))
    } else {
        println!("nf-fuzz: no findings");
        Ok(ExitCode::SUCCESS)
    }
}

/// Writes a finding's input and a note beside it.
fn save(dir: &Path, kind: &str, idx: u64, input: &[u8], note: &str) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("creating `{}`: {e}", dir.display()))?;
    let bin = dir.join(format!("{kind}-{idx}.bin"));
    std::fs::write(&bin, input).map_err(|e| format!("writing `{}`: {e}", bin.display()))?;
    let txt = bin.with_extension("txt");
    std::fs::write(&txt, format!("{note}\n"))
        .map_err(|e| format!("writing `{}`: {e}", txt.display()))
}

/// Runs execution `idx` alone in a fresh worker; `true` when it runs over the time bound again.
fn over_time_again(exe: &Path, reader: Reader, o: &Options, idx: u64) -> Result<bool, String> {
    let progress = tempfile::NamedTempFile::new().map_err(|e| format!("progress file: {e}"))?;
    let out = Command::new(exe)
        .arg("--worker")
        .arg(reader.name())
        .args(["--from", &idx.to_string(), "--to", &(idx + 1).to_string()])
        .args(["--seed", &o.seed.to_string()])
        .args(["--timeout-ms", &o.timeout_ms.to_string()])
        .args(["--max-alloc-mib", &o.max_alloc_mib.to_string()])
        .arg("--progress")
        .arg(progress.path())
        .stderr(Stdio::null())
        .output()
        .map_err(|e| format!("starting the worker: {e}"))?;
    let text = String::from_utf8_lossy(&out.stdout);
    Ok(text
        .lines()
        .any(|l| l.starts_with("slow ") || l.starts_with("hang ")))
}

fn fuzz_reader(exe: &Path, reader: Reader, o: &Options) -> Result<Stats, String> {
    let target = Target::with_scratch_in(reader, &scratch_parent())?;
    let dir = o.out.join(reader.name());
    let progress = tempfile::NamedTempFile::new().map_err(|e| format!("progress file: {e}"))?;
    let mut stats = Stats::default();
    let t0 = Instant::now();
    let mut next = 0u64;
    while next < o.execs {
        let mut child = Command::new(exe)
            .arg("--worker")
            .arg(reader.name())
            .args(["--from", &next.to_string(), "--to", &o.execs.to_string()])
            .args(["--seed", &o.seed.to_string()])
            .args(["--timeout-ms", &o.timeout_ms.to_string()])
            .args(["--max-alloc-mib", &o.max_alloc_mib.to_string()])
            .arg("--progress")
            .arg(progress.path())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| format!("starting the worker: {e}"))?;
        let stdout = child.stdout.take().ok_or("worker without stdout")?;
        let mut done = None;
        let mut ended_at = None;
        // Accepted inputs of this worker so far (a worker that dies reports no `done`).
        let mut segment_accepted = 0u64;
        for line in BufReader::new(stdout).lines() {
            let line = line.map_err(|e| format!("reading the worker: {e}"))?;
            let mut parts = line.splitn(3, ' ');
            let (kind, idx, rest) = (
                parts.next().unwrap_or(""),
                parts.next().and_then(|v| v.parse::<u64>().ok()),
                parts.next().unwrap_or(""),
            );
            let Some(idx) = idx else { continue };
            match kind {
                "done" => done = Some((idx, rest.parse::<u64>().unwrap_or(0))),
                "accepted" => segment_accepted = rest.parse::<u64>().unwrap_or(segment_accepted),
                "panic" => {
                    stats.crashes += 1;
                    let place = rest.split(": ").next().unwrap_or(rest).to_string();
                    if stats.note(&format!("panic at {place}")) {
                        save(&dir, "panic", idx, &target.input(o.seed, idx), rest)?;
                    }
                }
                "slow" | "hang" => {
                    if kind == "hang" {
                        ended_at = Some(idx);
                    }
                    // On a loaded machine the process may simply not be scheduled: a hang counts
                    // only when the input runs over the bound again, alone in a fresh worker.
                    if over_time_again(exe, reader, o, idx)? {
                        stats.hangs += 1;
                        if stats.note("execution over the time bound") {
                            let note = format!(
                                "execution {idx} ran {rest} ms, and over the bound again alone"
                            );
                            save(&dir, "hang", idx, &target.input(o.seed, idx), &note)?;
                        }
                    } else {
                        stats.stalls += 1;
                    }
                }
                "overalloc" => {
                    stats.over_bound += 1;
                    if stats.note("allocation over the bound") {
                        let note =
                            format!("execution {idx} asked for one allocation of {rest} bytes");
                        save(&dir, "overalloc", idx, &target.input(o.seed, idx), &note)?;
                    }
                    ended_at = Some(idx);
                }
                _ => {}
            }
        }
        let mut stderr = String::new();
        if let Some(mut e) = child.stderr.take() {
            let _ = std::io::Read::read_to_string(&mut e, &mut stderr);
        }
        let status = child
            .wait()
            .map_err(|e| format!("waiting for the worker: {e}"))?;
        if let Some((_, accepted)) = done.filter(|_| status.success()) {
            stats.accepted += accepted;
            break;
        }
        stats.accepted += segment_accepted;
        let idx = match ended_at {
            Some(i) => i,
            None => {
                // A death the worker could not report: the progress file names the execution.
                let mut b = [0u8; 8];
                progress.as_file().read_exact_at(&mut b, 0).map_err(|e| {
                    format!("worker died ({status}) before any execution: {e}; {stderr}")
                })?;
                let i = u64::from_le_bytes(b);
                stats.crashes += 1;
                let tail: String = stderr.lines().last().unwrap_or("").to_string();
                if stats.note(&format!("process death ({status})")) {
                    let note = format!("worker died ({status}) in execution {i}: {tail}");
                    save(&dir, "abort", i, &target.input(o.seed, i), &note)?;
                }
                i
            }
        };
        if idx < next {
            return Err(format!(
                "worker made no progress at execution {next} ({status}): {stderr}"
            ));
        }
        next = idx + 1;
    }
    stats.execs = o.execs;
    stats.seconds = t0.elapsed().as_secs_f64();
    Ok(stats)
}

/// `nf-fuzz replay <reader> <file>…`: executes saved inputs once each and prints the outcome and
/// the time (the allocation bound stays enforced, without a watchdog).
fn replay(args: &[String]) -> Result<ExitCode, String> {
    let name = args.first().ok_or("replay needs a reader and files")?;
    let reader = Reader::from_name(name).ok_or_else(|| format!("unknown reader `{name}`"))?;
    let target = Target::with_scratch_in(reader, &scratch_parent())?;
    LIMIT.store(256 << 20, Ordering::SeqCst);
    for f in &args[1..] {
        let input = std::fs::read(f).map_err(|e| format!("reading `{f}`: {e}"))?;
        let t = Instant::now();
        ARMED.store(true, Ordering::SeqCst);
        let r = target.execute(&input);
        ARMED.store(false, Ordering::SeqCst);
        println!("{f}: {r:?} in {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
    }
    Ok(ExitCode::SUCCESS)
}

/// Scratch files go to memory (`/dev/shm`) where the system has it, else to the temporary folder.
fn scratch_parent() -> PathBuf {
    let shm = Path::new("/dev/shm");
    if shm.is_dir() {
        shm.to_path_buf()
    } else {
        std::env::temp_dir()
    }
}

fn worker(args: &[String]) -> Result<ExitCode, String> {
    let name = args.first().ok_or("worker needs a reader")?;
    let reader = Reader::from_name(name).ok_or_else(|| format!("unknown reader `{name}`"))?;
    let (o, rest) = options(&args[1..])?;
    let get = |flag: &str| rest.iter().find(|(f, _)| f == flag).map(|(_, v)| v.clone());
    let from = parse_u64("--from", get("--from").as_ref())?;
    let to = parse_u64("--to", get("--to").as_ref())?;
    let progress = std::fs::OpenOptions::new()
        .write(true)
        .open(get("--progress").ok_or("--progress is required")?)
        .map_err(|e| format!("progress file: {e}"))?;
    let target = Target::with_scratch_in(reader, &scratch_parent())?;

    // The panic hook records the location with the message; the default hook's printing is silenced.
    static LAST_PANIC: std::sync::Mutex<String> = std::sync::Mutex::new(String::new());
    std::panic::set_hook(Box::new(|info| {
        let place = info
            .location()
            .map(|l| format!("{}:{}", l.file(), l.line()))
            .unwrap_or_else(|| "unknown place".into());
        if let Ok(mut s) = LAST_PANIC.lock() {
            *s = place;
        }
    }));

    let timeout = Duration::from_millis(o.timeout_ms);
    let _ = epoch();
    std::thread::spawn(move || {
        loop {
            std::thread::sleep(Duration::from_millis(20));
            let started = STARTED_NS.load(Ordering::SeqCst);
            let now = epoch().elapsed().as_nanos() as u64;
            if started != 0 && now.saturating_sub(started) > timeout.as_nanos() as u64 {
                ARMED.store(false, Ordering::SeqCst);
                let idx = CURRENT.load(Ordering::SeqCst);
                let mut out = std::io::stdout().lock();
                let _ = writeln!(out, "hang {idx} {}", (now - started) / 1_000_000);
                let _ = out.flush();
                std::process::exit(EXIT_HANG);
            }
        }
    });

    LIMIT.store((o.max_alloc_mib * 1_048_576.0) as usize, Ordering::SeqCst);
    let mut accepted = 0u64;
    let mut out = std::io::stdout();
    for idx in from..to {
        let input = target.input(o.seed, idx);
        progress
            .write_all_at(&idx.to_le_bytes(), 0)
            .map_err(|e| format!("progress file: {e}"))?;
        CURRENT.store(idx, Ordering::SeqCst);
        let t = Instant::now();
        STARTED_NS.store(
            (epoch().elapsed().as_nanos() as u64).max(1),
            Ordering::SeqCst,
        );
        ARMED.store(true, Ordering::SeqCst);
        let result = target.execute(&input);
        ARMED.store(false, Ordering::SeqCst);
        STARTED_NS.store(0, Ordering::SeqCst);
        let elapsed = t.elapsed();
        drop(input);
        match result {
            Execution::Accepted => accepted += 1,
            Execution::Refused => {}
            Execution::Panicked(message) => {
                let place = LAST_PANIC.lock().map(|s| s.clone()).unwrap_or_default();
                let message = message.replace('\n', " ");
                let _ = writeln!(out, "panic {idx} {place}: {message}");
            }
        }
        if elapsed > timeout {
            let _ = writeln!(out, "slow {idx} {}", elapsed.as_millis());
        }
        if (idx + 1) % 10_000 == 0 {
            let _ = writeln!(out, "accepted {idx} {accepted}");
        }
    }
    let _ = writeln!(out, "done {} {accepted}", to - from);
    let _ = out.flush();
    Ok(ExitCode::SUCCESS)
}
