//! Child processes of `acrnav run` (the supervisor) and `acrnav-bench load`: the workspace
//! binaries next to the running executable, started with a log file, an OpenMP setting and a
//! parent-death signal, waited for through their address files, restarted with the same
//! arguments (their log appended to), and stopped with SIGTERM then SIGKILL.

use std::io::Write as _;
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// Why a child could not be found, started or awaited.
#[derive(Debug, thiserror::Error)]
pub enum ChildError {
    /// The binary is not next to the running executable.
    #[error("{name} not found next to {}: build with `cargo build --release --workspace --bins`", exe.display())]
    NotFound {
        /// The binary's name.
        name: String,
        /// The running executable.
        exe: PathBuf,
    },
    /// An OS call failed: locating the executable, a log file, starting the child.
    #[error("{what}: {source}")]
    Io {
        /// What was being done, with the file or the child.
        what: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The child exited before it wrote its address file.
    #[error("{name} exited ({status}) before it was ready; see {}", log.display())]
    Exited {
        /// The child.
        name: String,
        /// How it ended.
        status: ExitStatus,
        /// Its log.
        log: PathBuf,
    },
    /// The child wrote no address file within the wait.
    #[error("{name} was not ready after {waited:?}; see {}", log.display())]
    NotReady {
        /// The child.
        name: String,
        /// The wait.
        waited: Duration,
        /// Its log.
        log: PathBuf,
    },
}

/// `io::Error` with what was being done.
fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> ChildError {
    let what = what.into();
    move |source| ChildError::Io { what, source }
}

/// What a child's idle OpenMP (libtorch intra-op) threads do between parallel regions
/// (`OMP_WAIT_POLICY`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OmpWait {
    /// They sleep: no CPU taken from the processes beside it, a wake-up per parallel region.
    Passive,
    /// They spin (libgomp's default): faster hand-offs between a pool's threads, a core kept busy.
    Active,
}

impl OmpWait {
    /// The `OMP_WAIT_POLICY` value.
    pub fn as_env(self) -> &'static str {
        match self {
            OmpWait::Passive => "PASSIVE",
            OmpWait::Active => "ACTIVE",
        }
    }
}

/// A child's libtorch thread pool: its size (`OMP_NUM_THREADS`) and wait policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Threads {
    /// Intra-op threads.
    pub count: usize,
    /// What the idle ones do.
    pub wait: OmpWait,
}

impl Threads {
    /// `count` threads that sleep when idle (what every child got before the learner's pool
    /// became its own setting).
    pub fn passive(count: usize) -> Self {
        Threads {
            count,
            wait: OmpWait::Passive,
        }
    }
}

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
    threads: Threads,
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

/// The workspace binary `name` next to the running executable.
pub fn sibling(name: &str) -> Result<PathBuf, ChildError> {
    let exe = std::env::current_exe().map_err(io("locating the running executable"))?;
    let p = exe.with_file_name(name);
    if !p.exists() {
        return Err(ChildError::NotFound {
            name: name.to_owned(),
            exe,
        });
    }
    Ok(p)
}

/// Starts `bin` with its output in `<dir>/<name>.log`, its libtorch thread pool set by `threads`
/// and a parent-death signal (SIGTERM), so it dies with its parent.
pub fn spawn(
    bin: &Path,
    args: &[String],
    name: &str,
    dir: &Path,
    threads: Threads,
) -> Result<Proc, ChildError> {
    let log = dir.join(format!("{name}.log"));
    let file = std::fs::File::create(&log).map_err(io(format!("creating {}", log.display())))?;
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
pub fn respawn(proc: &mut Proc, why: &str) -> Result<(), ChildError> {
    let mut file = std::fs::OpenOptions::new()
        .append(true)
        .create(true)
        .open(&proc.log)
        .map_err(io(format!("opening {}", proc.log.display())))?;
    writeln!(
        file,
        "\n--- acrnav run: restarting {} ({why}) ---",
        proc.name
    )
    .map_err(io(format!("writing {}", proc.log.display())))?;
    proc.child = start(&proc.bin, &proc.args, &proc.name, file, proc.threads)?;
    proc.started = Instant::now();
    Ok(())
}

fn start(
    bin: &Path,
    args: &[String],
    name: &str,
    file: std::fs::File,
    threads: Threads,
) -> Result<Child, ChildError> {
    let mut cmd = Command::new(bin);
    cmd.args(args)
        .stdin(Stdio::null())
        .stdout(
            file.try_clone()
                .map_err(io(format!("the log file of {name}")))?,
        )
        .stderr(file)
        .env("OMP_NUM_THREADS", threads.count.to_string())
        .env("OMP_WAIT_POLICY", threads.wait.as_env());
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
        .map_err(io(format!("starting {name} ({})", bin.display())))
}

/// Waits for `proc` to write its address file; fails early if it dies.
pub fn wait_addr(path: &Path, proc: &mut Proc, timeout: Duration) -> Result<String, ChildError> {
    let t = Instant::now();
    loop {
        if let Ok(s) = std::fs::read_to_string(path)
            && !s.trim().is_empty()
        {
            return Ok(s.trim().to_owned());
        }
        let exited = proc
            .child
            .try_wait()
            .map_err(io(format!("waiting for {}", proc.name)))?;
        if let Some(status) = exited {
            return Err(ChildError::Exited {
                name: proc.name.clone(),
                status,
                log: proc.log.clone(),
            });
        }
        if t.elapsed() > timeout {
            return Err(ChildError::NotReady {
                name: proc.name.clone(),
                waited: timeout,
                log: proc.log.clone(),
            });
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

#[cfg(test)]
mod tests {
    use super::*;

    fn sh(script: &str) -> Vec<String> {
        vec!["-c".to_owned(), script.to_owned()]
    }

    #[test]
    fn a_child_and_its_restart_get_their_thread_pool_settings() {
        let dir = tempfile::tempdir().expect("temp dir");
        let out = dir.path().join("omp");
        let script = format!(
            "echo \"$OMP_NUM_THREADS $OMP_WAIT_POLICY\" >> {}",
            out.display()
        );
        let threads = Threads {
            count: 2,
            wait: OmpWait::Active,
        };
        let mut p = spawn(
            Path::new("/bin/sh"),
            &sh(&script),
            "omp",
            dir.path(),
            threads,
        )
        .expect("sh starts");
        let _ = p.child.wait();
        respawn(&mut p, "test").expect("restarts");
        let _ = p.child.wait();
        let mut q = spawn(
            Path::new("/bin/sh"),
            &sh(&script),
            "omp-default",
            dir.path(),
            Threads::passive(1),
        )
        .expect("sh starts");
        let _ = q.child.wait();
        let seen = std::fs::read_to_string(&out).expect("the children wrote");
        assert_eq!(seen, "2 ACTIVE\n2 ACTIVE\n1 PASSIVE\n");
    }

    #[test]
    fn a_child_is_ready_when_it_writes_its_address_and_stops_on_sigterm() {
        let dir = tempfile::tempdir().expect("temp dir");
        let addr = dir.path().join("addr");
        let script = format!("echo 127.0.0.1:7 > {}; exec sleep 30", addr.display());
        let mut p = spawn(
            Path::new("/bin/sh"),
            &sh(&script),
            "child",
            dir.path(),
            Threads::passive(1),
        )
        .expect("sh starts");
        let got = wait_addr(&addr, &mut p, Duration::from_secs(20)).expect("ready");
        assert_eq!(got, "127.0.0.1:7");
        let status = stop(&mut p, Duration::from_secs(10)).expect("waited");
        assert!(!status.success(), "ended by the signal, not by itself");
        assert!(p.log.ends_with("child.log") && p.log.exists());
    }

    #[test]
    fn a_child_that_exits_early_or_never_gets_ready_is_named_with_its_log() {
        let dir = tempfile::tempdir().expect("temp dir");
        let addr = dir.path().join("addr");
        let mut p = spawn(
            Path::new("/bin/sh"),
            &sh("echo boom >&2; exit 3"),
            "early",
            dir.path(),
            Threads::passive(1),
        )
        .expect("sh starts");
        let err = wait_addr(&addr, &mut p, Duration::from_secs(20)).expect_err("it exits");
        assert!(matches!(err, ChildError::Exited { .. }), "{err}");
        assert!(err.to_string().contains("early.log"), "{err}");
        assert!(
            std::fs::read_to_string(&p.log)
                .expect("log")
                .contains("boom")
        );
        // Restarted with the same arguments, its log appended to.
        respawn(&mut p, "test").expect("restarts");
        let _ = p.child.wait();
        let log = std::fs::read_to_string(&p.log).expect("log");
        assert_eq!(log.matches("boom").count(), 2, "{log}");
        assert!(log.contains("restarting early (test)"), "{log}");

        let mut slow = spawn(
            Path::new("/bin/sh"),
            &sh("exec sleep 30"),
            "slow",
            dir.path(),
            Threads::passive(1),
        )
        .expect("sh starts");
        let err = wait_addr(&addr, &mut slow, Duration::from_millis(200)).expect_err("not ready");
        assert!(matches!(err, ChildError::NotReady { .. }), "{err}");
        stop(&mut slow, Duration::from_secs(10));
        let err = sibling("no-such-binary-here").expect_err("absent");
        assert!(matches!(err, ChildError::NotFound { .. }), "{err}");
    }
}
