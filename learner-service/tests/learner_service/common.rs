//! Launching the real binaries (built next to this crate's `learner`) and talking to them.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use acrnav_ops::connect::Connector;
use acrnav_proto::v1::{Stats, StatsRequest};

/// A binary of the workspace, next to this crate's `learner`.
pub fn bin(name: &str) -> PathBuf {
    let learner = PathBuf::from(env!("CARGO_BIN_EXE_learner"));
    let p = learner.with_file_name(name);
    assert!(
        p.exists(),
        "{} is not built: run the tests with `cargo test --workspace` (it builds every binary)",
        p.display()
    );
    p
}

/// A unique iceoryx2 run name for one test.
pub fn run_name(test: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock")
        .subsec_nanos();
    format!("t{}{}{nanos:x}", std::process::id(), test)
}

/// A child that is killed when dropped (so a failing test leaves no process behind).
pub struct Proc {
    pub name: String,
    pub child: Option<Child>,
    pub log: PathBuf,
}

impl Proc {
    pub fn spawn(bin_name: &str, args: &[String], log_dir: &Path, name: &str) -> Self {
        Self::spawn_env(bin_name, args, &[], log_dir, name)
    }

    /// [`Proc::spawn`] with extra environment variables.
    pub fn spawn_env(
        bin_name: &str,
        args: &[String],
        envs: &[(&str, &str)],
        log_dir: &Path,
        name: &str,
    ) -> Self {
        let mut cmd = Command::new(bin(bin_name));
        cmd.args(args).envs(envs.iter().copied());
        Self::start(cmd, log_dir, name)
    }

    /// Runs `bin_name` inside the network namespace `netns` (`ip netns exec`, which execs it:
    /// the child is the binary itself).
    pub fn spawn_in_netns(
        netns: &str,
        bin_name: &str,
        args: &[String],
        log_dir: &Path,
        name: &str,
    ) -> Self {
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", netns])
            .arg(bin(bin_name))
            .args(args);
        Self::start(cmd, log_dir, name)
    }

    /// Starts `cmd` with its output in `<log_dir>/<name>.log`, one OpenMP thread, info logs.
    fn start(mut cmd: Command, log_dir: &Path, name: &str) -> Self {
        let log_path = log_dir.join(format!("{name}.log"));
        let log = std::fs::File::create(&log_path).expect("log file");
        let child = cmd
            .stdin(Stdio::null())
            .stdout(log.try_clone().expect("log"))
            .stderr(log)
            .env("OMP_NUM_THREADS", "1")
            .env("RUST_LOG", "info")
            .spawn()
            .unwrap_or_else(|e| panic!("starting {name} ({cmd:?}): {e}"));
        Self {
            name: name.to_owned(),
            child: Some(child),
            log: log_path,
        }
    }

    /// SIGTERM, then waits (up to 60 s) and returns whether it exited successfully.
    pub fn terminate(&mut self) -> bool {
        let Some(mut c) = self.child.take() else {
            return false;
        };
        nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(c.id() as i32),
            nix::sys::signal::Signal::SIGTERM,
        )
        .expect("kill");
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(60) {
            if let Some(s) = c.try_wait().expect("wait") {
                if !s.success() {
                    self.print_log(&format!("exited with {s}"));
                }
                return s.success();
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = c.kill();
        let _ = c.wait();
        self.print_log("did not exit within 60 s of SIGTERM");
        false
    }

    /// Waits for the child to exit by itself, up to `limit`; past it, kills it and fails the
    /// test with its log.
    pub fn wait_exit(&mut self, limit: Duration) -> std::process::ExitStatus {
        let c = self.child.as_mut().expect("a running child");
        let t = Instant::now();
        while t.elapsed() < limit {
            if let Some(s) = c.try_wait().expect("wait") {
                return s;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        self.print_log(&format!("did not exit within {limit:?}"));
        self.kill();
        panic!("{} did not exit within {limit:?}", self.name);
    }

    /// Prints the tail of the child's log (for the failure message).
    pub fn print_log(&self, why: &str) {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let tail: Vec<&str> = text.lines().rev().take(30).collect();
        eprintln!("--- {} {why}; last lines of its log:", self.name);
        for l in tail.iter().rev() {
            eprintln!("{l}");
        }
    }

    /// SIGKILL and reap.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    pub fn alive(&mut self) -> bool {
        self.child
            .as_mut()
            .is_some_and(|c| c.try_wait().expect("wait").is_none())
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill();
    }
}

/// Waits for an address file.
pub fn wait_addr(path: &Path, proc: &mut Proc) -> String {
    let t = Instant::now();
    loop {
        if let Ok(s) = std::fs::read_to_string(path)
            && !s.trim().is_empty()
        {
            return s.trim().to_owned();
        }
        assert!(proc.alive(), "{} died before it was ready", proc.name);
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "{} never wrote {}",
            proc.name,
            path.display()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A port that was free a moment ago (for side listeners whose address no file reports).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("free port")
        .port()
}

/// `args` with `flag` set to `value` (replaced when present).
pub fn with(mut args: Vec<String>, flag: &str, value: &str) -> Vec<String> {
    if let Some(i) = args.iter().position(|a| a == flag) {
        args[i + 1] = value.to_owned();
    } else {
        args.push(flag.to_owned());
        args.push(value.to_owned());
    }
    args
}

pub fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime")
}

pub async fn stats(addr: &str) -> Option<Stats> {
    let mut c = Connector::insecure()
        .max_wait(Duration::ZERO)
        .monitor(addr)
        .await
        .ok()?;
    c.get_stats(StatsRequest {})
        .await
        .ok()
        .map(tonic::Response::into_inner)
}

pub fn get(s: &Stats, key: &str) -> f64 {
    s.counters
        .get(key)
        .or_else(|| s.gauges.get(key))
        .copied()
        .unwrap_or_else(|| panic!("{} reports no `{key}`: {s:?}", s.component))
}

/// Polls `cond` every 200 ms until it holds; panics with `what` after `limit` (a liveness
/// deadline, not a speed assertion: the conditions need a few seconds on an idle machine).
pub fn eventually(what: &str, limit: Duration, mut cond: impl FnMut() -> bool) {
    let t = Instant::now();
    while !cond() {
        assert!(t.elapsed() < limit, "timed out waiting for: {what}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// One test's services on this host: a temporary folder for their logs, address files and run
/// folder (`run/`), a unique iceoryx2 run name, a training config for `actors` actors
/// ([`write_config_with`]) and a runtime to talk to them. Declare it before the test's
/// [`Proc`]s, so that they are killed before the folder goes; `ACRNAV_KEEP_TEST_DIRS=1` keeps
/// the folder (its path is printed).
pub struct Stage {
    dir: tempfile::TempDir,
    pub run: String,
    cfg: PathBuf,
    actors: usize,
    obs_dim: usize,
    pub rt: tokio::runtime::Runtime,
}

impl Stage {
    /// The default config and observation (44 floats).
    pub fn new(test: &str, actors: usize) -> Self {
        Self::with_config(test, actors, "", 44)
    }

    /// `extra` TOML appended to the config, whose observations have `obs_dim` floats.
    pub fn with_config(test: &str, actors: usize, extra: &str, obs_dim: usize) -> Self {
        let mut dir = tempfile::tempdir().expect("temp dir");
        if std::env::var_os("ACRNAV_KEEP_TEST_DIRS").is_some() {
            dir.disable_cleanup(true);
            eprintln!("keeping {}", dir.path().display());
        }
        let cfg = write_config_with(dir.path(), actors, extra);
        Self {
            run: run_name(test),
            cfg,
            actors,
            obs_dim,
            rt: rt(),
            dir,
        }
    }

    pub fn path(&self) -> &Path {
        self.dir.path()
    }

    pub fn replay_args(&self) -> Vec<String> {
        replay_args_dim(self.path(), &self.run, self.actors, self.obs_dim)
    }

    pub fn learner_args(&self, replay: &str) -> Vec<String> {
        learner_args(self.path(), &self.cfg, &self.run, replay, self.actors)
    }

    pub fn actor_args(
        &self,
        replay: &str,
        learner: &str,
        index: usize,
        transport: &str,
    ) -> Vec<String> {
        actor_args(
            self.path(),
            &self.cfg,
            &self.run,
            replay,
            learner,
            index,
            transport,
            self.actors,
        )
    }

    /// Starts `bin_name` with `args` (logging to `<log>.log`) and waits for the address it
    /// writes to its `--addr-file`, which is removed first: the address returned is this
    /// process's, not a killed predecessor's.
    pub fn start(&self, bin_name: &str, args: &[String], log: &str) -> (Proc, String) {
        let file = args
            .iter()
            .position(|a| a == "--addr-file")
            .and_then(|i| args.get(i + 1))
            .map(PathBuf::from)
            .unwrap_or_else(|| panic!("{bin_name} is started without --addr-file: {args:?}"));
        let _ = std::fs::remove_file(&file);
        let mut p = Proc::spawn(bin_name, args, self.path(), log);
        let addr = wait_addr(&file, &mut p);
        (p, addr)
    }

    pub fn stats(&self, addr: &str) -> Option<Stats> {
        self.rt.block_on(stats(addr))
    }
}

/// A small, fast training config for 3 actors.
pub fn write_config(dir: &Path, actors: usize) -> PathBuf {
    write_config_with(dir, actors, "")
}

/// [`write_config`] with `extra` TOML appended (e.g. an `[env.observation]` section).
pub fn write_config_with(dir: &Path, actors: usize, extra: &str) -> PathBuf {
    let text = format!(
        r#"
algo = "acr-td3"
seed = 3

[train]
warmup_steps = 300
updates_per_step = 0.25
replay_capacity = 50000

[agent]
hidden = [32, 32]
batch_size = 32

[distributed]
actors = {actors}
envs_per_actor = 2
batch_transitions = 16
publish_every = 5
prefetch = 2
max_ahead_steps = 200
{extra}
"#
    );
    let p = dir.join("config.toml");
    std::fs::write(&p, text).expect("config");
    p
}

/// Replay-server arguments for a test run.
pub fn replay_args(dir: &Path, run: &str, actors: usize) -> Vec<String> {
    replay_args_dim(dir, run, actors, 44)
}

/// [`replay_args`] for observations of `obs_dim` floats.
pub fn replay_args_dim(dir: &Path, run: &str, actors: usize, obs_dim: usize) -> Vec<String> {
    let obs_dim = obs_dim.to_string();
    [
        "--listen",
        "127.0.0.1:0",
        "--addr-file",
        &dir.join("replay.addr").display().to_string(),
        "--run",
        run,
        "--obs-dim",
        &obs_dim,
        "--act-dim",
        "2",
        "--capacity",
        "50000",
        "--checkpoint-dir",
        &dir.join("replay").display().to_string(),
        "--max-actors",
        &actors.to_string(),
        "--min-size-to-sample",
        "300",
    ]
    .iter()
    .map(|s| (*s).to_owned())
    .collect()
}

pub fn learner_args(dir: &Path, cfg: &Path, run: &str, replay: &str, actors: usize) -> Vec<String> {
    [
        "--config",
        &cfg.display().to_string(),
        "--replay",
        &format!("http://{replay}"),
        "--listen",
        "127.0.0.1:0",
        "--addr-file",
        &dir.join("learner.addr").display().to_string(),
        "--run",
        run,
        "--out",
        &dir.join("run").display().to_string(),
        "--max-actors",
        &actors.to_string(),
        "--checkpoint-every-s",
        "0",
    ]
    .iter()
    .map(|s| (*s).to_owned())
    .collect()
}

#[allow(clippy::too_many_arguments)]
pub fn actor_args(
    dir: &Path,
    cfg: &Path,
    run: &str,
    replay: &str,
    learner: &str,
    index: usize,
    transport: &str,
    actors: usize,
) -> Vec<String> {
    [
        "--config",
        &cfg.display().to_string(),
        "--actor-index",
        &index.to_string(),
        "--replay",
        &format!("http://{replay}"),
        "--learner",
        &format!("http://{learner}"),
        "--run",
        run,
        "--transport",
        transport,
        "--addr-file",
        &dir.join(format!("actor-{index}.addr"))
            .display()
            .to_string(),
        "--max-actors",
        &actors.to_string(),
    ]
    .iter()
    .map(|s| (*s).to_owned())
    .collect()
}
