//! Child processes of `acrnav run` and `acrnav bench-load`: the workspace binaries next to
//! `acrnav`, started with a log file, an OpenMP setting and a parent-death signal, waited for
//! through their address files, restarted with the same arguments (their log appended to), and
//! stopped with SIGTERM then SIGKILL.

use std::io::Write as _;
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};

/// One started child.
pub struct Proc {
    /// Name in messages and of the log file.
    pub name: String,
    /// The process.
    pub child: Child,
    /// Its log file.
    pub log: PathBuf,
    /// The binary, its arguments and its libtorch threads, for [`respawn`].
    pub bin: PathBuf,
    /// Arguments (see [`Proc::set_arg`]).
    pub args: Vec<String>,
    threads: usize,
    /// When it was (re)started.
    pub started: Instant,
}

impl Proc {
    /// Its pid.
    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    /// Sets the value after `flag` for later restarts (e.g. `--listen` pinned to the port the
    /// first start got, so clients reconnect to the same address). Returns whether `flag` was there.
    pub fn set_arg(&mut self, flag: &str, value: &str) -> bool {
        match self.args.iter().position(|a| a == flag) {
            Some(i) if i + 1 < self.args.len() => {
                self.args[i + 1] = value.to_owned();
                true
            }
            _ => false,
        }
    }
}

/// The workspace binary `name` next to the running `acrnav`.
pub fn sibling(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the acrnav executable")?;
    let p = exe.with_file_name(name);
    if !p.exists() {
        bail!(
            "{name} not found next to {}: build with `cargo build --release --workspace --bins`",
            exe.display()
        );
    }
    Ok(p)
}

/// Starts `bin` with its output in `<dir>/<name>.log`, one libtorch thread pool of `threads` and
/// a parent-death signal (SIGTERM), so it dies with the benchmark.
pub fn spawn(bin: &Path, args: &[String], name: &str, dir: &Path, threads: usize) -> Result<Proc> {
    let log = dir.join(format!("{name}.log"));
    let file =
        std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?;
    let child = start(bin, args, name, file, threads)?;
    Ok(Proc {
        name: name.to_owned(),
        child,
        log,
        bin: bin.to_owned(),
        args: args.to_vec(),
        threads,
        started: Instant::now(),
    })
}

/// Starts `proc` again with its binary and arguments, its output appended to its log after a
/// line that says so.
pub fn respawn(proc: &mut Proc, why: &str) -> Result<()> {
    let mut file = std::fs::OpenOptions::new()
        .append(true)
        .create(true)
        .open(&proc.log)
        .with_context(|| format!("opening {}", proc.log.display()))?;
    writeln!(
        file,
        "\n--- acrnav run: restarting {} ({why}) ---",
        proc.name
    )?;
    proc.child = start(&proc.bin, &proc.args, &proc.name, file, proc.threads)?;
    proc.started = Instant::now();
    Ok(())
}

fn start(
    bin: &Path,
    args: &[String],
    name: &str,
    file: std::fs::File,
    threads: usize,
) -> Result<Child> {
    let mut cmd = Command::new(bin);
    cmd.args(args)
        .stdin(Stdio::null())
        .stdout(file.try_clone()?)
        .stderr(file)
        .env("OMP_NUM_THREADS", threads.to_string())
        .env("OMP_WAIT_POLICY", "PASSIVE");
    if std::env::var_os("RUST_LOG").is_none() {
        cmd.env("RUST_LOG", "info");
    }
    // SAFETY: prctl is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    cmd.spawn()
        .with_context(|| format!("starting {name} ({})", bin.display()))
}

/// Waits for `proc` to write its address file; fails early if it dies.
pub fn wait_addr(path: &Path, proc: &mut Proc, timeout: Duration) -> Result<String> {
    let t = Instant::now();
    loop {
        if let Ok(s) = std::fs::read_to_string(path)
            && !s.trim().is_empty()
        {
            return Ok(s.trim().to_owned());
        }
        if let Some(status) = proc.child.try_wait()? {
            bail!(
                "{} exited ({status}) before it was ready; see {}",
                proc.name,
                proc.log.display()
            );
        }
        if t.elapsed() > timeout {
            bail!(
                "{} was not ready after {timeout:?}; see {}",
                proc.name,
                proc.log.display()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// SIGTERM, up to `grace` for it to exit, then SIGKILL.
pub fn stop(proc: &mut Proc, grace: Duration) -> Option<ExitStatus> {
    if let Ok(Some(s)) = proc.child.try_wait() {
        return Some(s);
    }
    // SAFETY: kill(2) on our own child's pid.
    unsafe {
        libc::kill(proc.pid(), libc::SIGTERM);
    }
    let t = Instant::now();
    while t.elapsed() < grace {
        if let Ok(Some(s)) = proc.child.try_wait() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = proc.child.kill();
    proc.child.wait().ok()
}
