//! `acrnav status`: a live terminal view of a running distributed run, from each component's
//! `acrnav.v1.Monitor/GetStats` (replay fill and rates, learner step and losses, actors and
//! their policy lag, recent success rate). `acrnav certs`: a private CA and server certificate.
//!
//! Addresses come from flags or from the run directory of `acrnav run` (`<run>/addr/`), which
//! also gives the launcher's restarts of its children (`<run>/restarts.jsonl`).
//! Unreachable components are shown as such; the view keeps refreshing.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Duration;

use acrnav_ops::connect::{ClientError, Connector};
use acrnav_ops::{ClientSecurityArgs, Security, SecurityArgs};
use acrnav_proto::v1::{Stats, StatsRequest};
use anyhow::{Context, Result};

/// `acrnav status` flags.
#[derive(Debug, clap::Args)]
pub struct StatusArgs {
    /// Run directory of `acrnav run` (reads the addresses in `<run>/addr/`).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// The replay-server's address.
    #[arg(long)]
    pub replay: Option<String>,
    /// The learner's address.
    #[arg(long)]
    pub learner: Option<String>,
    /// An actor-worker's monitoring address (repeatable).
    #[arg(long = "actor")]
    pub actors: Vec<String>,
    /// Seconds between refreshes.
    #[arg(long, default_value_t = 1.0)]
    pub interval_s: f64,
    /// Print one snapshot and exit (for scripts); exits non-zero when a component is unreachable.
    #[arg(long)]
    pub once: bool,
    /// TLS (`--tls-ca`) and the token, when the components require them.
    #[command(flatten)]
    pub security: ClientSecurityArgs,
}

struct Target {
    role: &'static str,
    addr: String,
}

fn targets(args: &StatusArgs) -> Result<Vec<Target>> {
    let mut t = Vec::new();
    let mut replay = args.replay.clone();
    let mut learner = args.learner.clone();
    let mut actors = args.actors.clone();
    if let Some(run) = &args.run_dir {
        let dir = run.join("addr");
        let read = |name: &str| {
            std::fs::read_to_string(dir.join(name))
                .ok()
                .map(|s| s.trim().to_owned())
        };
        replay = replay.or_else(|| read("replay"));
        learner = learner.or_else(|| read("learner"));
        let mut found: Vec<(u32, String)> = std::fs::read_dir(&dir)
            .with_context(|| format!("reading {} (is it a run of `acrnav run`?)", dir.display()))?
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                let i = name.strip_prefix("actor-")?.parse().ok()?;
                Some((i, read(&name)?))
            })
            .collect();
        found.sort();
        actors.extend(found.into_iter().map(|(_, a)| a));
    }
    if let Some(a) = replay {
        t.push(Target {
            role: "replay-server",
            addr: a,
        });
    }
    if let Some(a) = learner {
        t.push(Target {
            role: "learner",
            addr: a,
        });
    }
    t.extend(actors.into_iter().map(|addr| Target {
        role: "actor-worker",
        addr,
    }));
    anyhow::ensure!(
        !t.is_empty(),
        "nothing to watch: give --run-dir, --replay, --learner or --actor"
    );
    Ok(t)
}

/// One connection attempt (the view shows what is down now rather than waiting for it), then
/// `Monitor/GetStats` with a 3 s deadline.
async fn fetch(connector: &Connector, addr: &str) -> Result<Stats, String> {
    let mut client = connector.monitor(addr).await.map_err(|e| match e {
        ClientError::Settings(e) => e.to_string(),
        ClientError::Unreachable(e) => format!("unreachable ({e})"),
    })?;
    let mut req = tonic::Request::new(StatsRequest {});
    req.set_timeout(Duration::from_secs(3));
    client
        .get_stats(req)
        .await
        .map(tonic::Response::into_inner)
        .map_err(|s| format!("{:?}: {}", s.code(), s.message()))
}

/// Runs the view until Ctrl-C (or once).
pub fn run(args: &StatusArgs) -> Result<()> {
    let sec = Security::from_args(&SecurityArgs::from(args.security.clone()))
        .context("TLS and token settings")?;
    let connector = Connector::new(std::sync::Arc::new(sec)).max_wait(Duration::ZERO);
    let targets = targets(args)?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let tty = std::io::IsTerminal::is_terminal(&std::io::stdout());
    loop {
        let snaps: Vec<(&Target, Result<Stats, String>)> = rt.block_on(async {
            let mut v = Vec::new();
            for t in &targets {
                v.push((t, fetch(&connector, &t.addr).await));
            }
            v
        });
        let mut view = render(&snaps);
        if let Some(run) = &args.run_dir {
            view.push_str(&restarts(run));
        }
        if tty && !args.once {
            print!("\x1b[2J\x1b[H");
        }
        print!("{view}");
        if args.once {
            let down: Vec<_> = snaps
                .iter()
                .filter(|(_, s)| s.is_err())
                .map(|(t, _)| format!("{} {}", t.role, t.addr))
                .collect();
            anyhow::ensure!(down.is_empty(), "unreachable: {}", down.join(", "));
            return Ok(());
        }
        std::thread::sleep(Duration::from_secs_f64(args.interval_s.max(0.1)));
    }
}

/// The launcher's restarts in `run` (`restarts.jsonl` of `acrnav run`): how many, per component,
/// and the latest; empty when there were none.
fn restarts(run: &std::path::Path) -> String {
    let Ok(text) = std::fs::read_to_string(run.join(crate::run::RESTARTS_FILE)) else {
        return String::new();
    };
    let events: Vec<serde_json::Value> = text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let Some(last) = events.last() else {
        return String::new();
    };
    let mut per: Vec<(String, usize)> = Vec::new();
    for e in &events {
        let c = e["component"].as_str().unwrap_or("?").to_owned();
        match per.iter_mut().find(|(n, _)| *n == c) {
            Some((_, k)) => *k += 1,
            None => per.push((c, 1)),
        }
    }
    let per: Vec<String> = per.iter().map(|(c, k)| format!("{c} {k}")).collect();
    format!(
        "restarts by acrnav run: {} ({}); latest: {} ({}) at {:.0} s\n",
        events.len(),
        per.join(", "),
        last["component"].as_str().unwrap_or("?"),
        last["status"].as_str().unwrap_or("?"),
        last["wall_s"].as_f64().unwrap_or(f64::NAN)
    )
}

fn g(s: &Stats, k: &str) -> Option<f64> {
    s.gauges.get(k).or_else(|| s.counters.get(k)).copied()
}

fn num(v: Option<f64>) -> String {
    match v {
        None => "-".into(),
        Some(v) if v.abs() >= 1000.0 => {
            let n = v.round() as i64;
            let s = n.unsigned_abs().to_string();
            let mut out = String::new();
            for (i, c) in s.chars().enumerate() {
                if i > 0 && (s.len() - i).is_multiple_of(3) {
                    out.push(',');
                }
                out.push(c);
            }
            if n < 0 { format!("-{out}") } else { out }
        }
        Some(v) if v.fract() == 0.0 => format!("{v:.0}"),
        Some(v) if v.abs() >= 10.0 => format!("{v:.1}"),
        Some(v) => format!("{v:.3}"),
    }
}

fn pct(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{:.1} %", 100.0 * v))
}

fn hms(s: f64) -> String {
    let s = s as u64;
    format!("{:02}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}

/// The text of one refresh.
fn render(snaps: &[(&Target, Result<Stats, String>)]) -> String {
    let mut o = String::new();
    let _ = writeln!(o, "acrnav status  (Ctrl-C to quit)");
    let mut actor_rows: Vec<acrnav_proto::v1::ActorStatus> = Vec::new();
    for (t, s) in snaps {
        let s = match s {
            Ok(s) => s,
            Err(e) => {
                let _ = writeln!(o, "\n{} {}: {e}", t.role, t.addr);
                continue;
            }
        };
        let _ = writeln!(o, "\n{} {}  up {}", t.role, t.addr, hms(s.uptime_s));
        match t.role {
            "replay-server" => {
                let _ = writeln!(
                    o,
                    "  buffer    {} / {} ({})   insert {}/s   sample {}/s   limiter {}",
                    num(g(s, "buffer_size")),
                    num(g(s, "buffer_capacity")),
                    pct(g(s, "buffer_fill_ratio")),
                    num(g(s, "insert_rate_per_s")),
                    num(g(s, "sample_rate_per_s")),
                    s.labels
                        .get("rate_limiter_state")
                        .map_or("-", String::as_str),
                );
                let _ = writeln!(
                    o,
                    "  episodes  {}   success (last {}) {}   spinning {}   rejected batches {}",
                    num(g(s, "episodes_total")),
                    num(g(s, "episodes_recent")),
                    pct(g(s, "success_rate_recent")),
                    num(g(s, "spinning_total")),
                    num(g(s, "rejected_batches_total")),
                );
                let _ = writeln!(
                    o,
                    "  checkpoint {} s ago, {} transitions   (failures {})",
                    num(g(s, "last_checkpoint_age_s").map(f64::round)),
                    num(g(s, "last_checkpoint_transitions")),
                    num(g(s, "checkpoint_failures_total")),
                );
                if actor_rows.is_empty() {
                    actor_rows.clone_from(&s.actors);
                }
            }
            "learner" => {
                let _ = writeln!(
                    o,
                    "  step {}   updates/s {}   policy v{}   algo {}   checkpoints {}",
                    num(g(s, "learner_step")),
                    num(g(s, "updates_per_s")),
                    num(g(s, "policy_version")),
                    s.labels.get("algo").map_or("-", String::as_str),
                    num(g(s, "checkpoints_total")),
                );
                let mut losses = format!(
                    "  loss critic {}  q {}",
                    num(g(s, "loss_critic")),
                    num(g(s, "q_mean"))
                );
                for (k, label) in [
                    ("loss_actor", "actor"),
                    ("loss_acr_smooth", "smooth"),
                    ("loss_acr_obstacle", "obstacle"),
                    ("loss_acr_boundary", "boundary"),
                    ("sac_alpha", "alpha"),
                ] {
                    if let Some(v) = g(s, k) {
                        let _ = write!(losses, "  {label} {}", num(Some(v)));
                    }
                }
                let _ = writeln!(o, "{losses}");
                // The learner's view of the actors (from their reports) carries the policy lag.
                if !s.actors.is_empty() {
                    actor_rows.clone_from(&s.actors);
                }
            }
            _ => {
                let _ = writeln!(
                    o,
                    "  env steps {}   {}/s   episodes {}   success (recent) {}   policy v{}   dropped {}",
                    num(g(s, "env_steps_total")),
                    num(g(s, "env_steps_per_s")),
                    num(g(s, "episodes_total")),
                    pct(g(s, "success_rate_recent")),
                    num(g(s, "policy_version")),
                    num(g(s, "dropped_transitions_total")),
                );
            }
        }
    }
    if !actor_rows.is_empty() {
        actor_rows.sort_by(|a, b| a.actor_id.cmp(&b.actor_id));
        let _ = writeln!(
            o,
            "\n{:<14} {:>8} {:>5} {:>12} {:>9} {:>7}",
            format!("actors ({})", actor_rows.len()),
            "policy",
            "lag",
            "steps",
            "episodes",
            "seen"
        );
        for a in &actor_rows {
            let _ = writeln!(
                o,
                "  {:<12} {:>8} {:>5} {:>12} {:>9} {:>6.1}s",
                a.actor_id,
                format!("v{}", a.policy_version),
                a.policy_lag,
                num(Some(a.transitions as f64)),
                a.episodes,
                a.seconds_since_seen
            );
        }
    }
    o
}

/// `acrnav certs` flags.
#[derive(Debug, clap::Args)]
pub struct CertsArgs {
    /// Folder for ca.crt, tls.crt, tls.key (the names of a Kubernetes TLS Secret plus its CA);
    /// with `--component`, ca.crt and one sub-folder per component.
    #[arg(long)]
    pub out: PathBuf,
    /// DNS names or IP addresses of the one server certificate (repeatable).
    #[arg(
        long = "host",
        required_unless_present = "components",
        conflicts_with = "components"
    )]
    pub hosts: Vec<String>,
    /// A certificate per component, so no component holds another's key: `NAME=HOST,HOST`
    /// (a server certificate, also usable as a client one for mutual TLS) or `NAME` alone (a
    /// client-only certificate, e.g. an operator's for `acrnav status`). Repeatable;
    /// `deploy/make-tls-secrets.sh` names the Kubernetes set.
    #[arg(long = "component", value_name = "NAME[=HOSTS]")]
    pub components: Vec<acrnav_ops::certs::LeafSpec>,
}

/// Writes `files` (name, text) into `dir`, the keys readable by the owner only.
fn write_pem_files(dir: &std::path::Path, files: &[(&str, &str)]) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    for (name, text) in files {
        let p = dir.join(name);
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
        #[cfg(unix)]
        if name.ends_with(".key") {
            use std::os::unix::fs::PermissionsExt as _;
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600))
                .with_context(|| format!("restricting {}", p.display()))?;
        }
    }
    Ok(())
}

/// Writes a new private CA and the certificates signed by it.
pub fn certs(args: &CertsArgs) -> Result<()> {
    if args.components.is_empty() {
        let c = acrnav_ops::certs::generate(&args.hosts)?;
        write_pem_files(
            &args.out,
            &[
                ("ca.crt", &c.ca_pem),
                ("tls.crt", &c.cert_pem),
                ("tls.key", &c.key_pem),
            ],
        )?;
        println!(
            "wrote {0}/ca.crt, {0}/tls.crt, {0}/tls.key for {1}\n\
             servers: --tls-cert {0}/tls.crt --tls-key {0}/tls.key; clients: --tls-ca {0}/ca.crt",
            args.out.display(),
            args.hosts.join(", ")
        );
        return Ok(());
    }
    let set = acrnav_ops::certs::generate_set(&args.components)?;
    write_pem_files(&args.out, &[("ca.crt", &set.ca_pem)])?;
    for (leaf, spec) in set.leaves.iter().zip(&args.components) {
        let dir = args.out.join(&leaf.name);
        write_pem_files(
            &dir,
            &[
                ("ca.crt", &set.ca_pem),
                ("tls.crt", &leaf.cert_pem),
                ("tls.key", &leaf.key_pem),
            ],
        )?;
        let hosts = if spec.hosts.is_empty() {
            "client only".to_owned()
        } else {
            spec.hosts.join(", ")
        };
        println!(
            "wrote {}/{{ca.crt,tls.crt,tls.key}} ({hosts})",
            dir.display()
        );
    }
    Ok(())
}
