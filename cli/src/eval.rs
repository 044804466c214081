//! `acrnav eval` (a policy on the test environments, repeated with distinct seeds) and
//! `acrnav report` (paper Tables 2 and 3 from several evaluations).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use acrnav_learner::PolicyNet;
use acrnav_learner::eval::{EpisodeRecord, EvalSummary, evaluate};
use acrnav_sim::Scenario;
use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use crate::render::{Trajectory, render_png};

/// Arguments of `acrnav eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Policy file (`policy.safetensors` of a run, or `results/policies/acr-td3.safetensors`).
    #[arg(long)]
    pub policy: PathBuf,
    /// Scenarios (built-in names or files).
    #[arg(long, value_delimiter = ',', default_value = "env1,env2,env3")]
    pub scenarios: Vec<String>,
    /// Episodes per repeat (paper: 100).
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Repeats with distinct seeds (paper: 3).
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// Base seed; repeat r uses seed + r.
    #[arg(long, default_value_t = 1000)]
    pub seed: u64,
    /// Simulator config TOML (must match the one used in training); defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder: eval.json, eval.md, trajectories-<scenario>.png.
    #[arg(long, default_value = "runs/eval")]
    pub out: PathBuf,
    /// Label for tables (default: the policy's algorithm).
    #[arg(long)]
    pub label: Option<String>,
}

/// Mean and standard deviation over repeats.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
}

fn mean_std(v: &[f64]) -> MeanStd {
    let v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return MeanStd {
            mean: f64::NAN,
            std: f64::NAN,
        };
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64;
    MeanStd {
        mean: m,
        std: var.sqrt(),
    }
}

/// One scenario's evaluation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ScenarioResult {
    /// Scenario name.
    pub scenario: String,
    /// Success rate over repeats.
    pub success: MeanStd,
    /// Collision rate.
    pub collision: MeanStd,
    /// Timeout rate.
    pub timeout: MeanStd,
    /// Spin-in-place rate.
    pub spin: MeanStd,
    /// Path length of successful episodes, m.
    pub path_length: MeanStd,
    /// Time to goal of successful episodes, s.
    pub time_to_goal: MeanStd,
    /// Per-repeat summaries.
    pub repeats: Vec<serde_json::Value>,
}

/// What `eval.json` holds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalFile {
    /// Label in tables.
    pub label: String,
    /// Algorithm of the policy.
    pub algo: String,
    /// Policy file evaluated.
    pub policy: String,
    /// Episodes per repeat.
    pub episodes: usize,
    /// Repeats.
    pub repeats: usize,
    /// Base seed.
    pub seed: u64,
    /// Per scenario.
    pub results: Vec<ScenarioResult>,
}

/// Runs the evaluation and writes its files.
pub fn run(args: &EvalArgs) -> Result<()> {
    let policy = PolicyNet::load(&args.policy)
        .with_context(|| format!("loading the policy {}", args.policy.display()))?;
    let config = Arc::new(crate::load_config(args.config.as_ref())?);
    if args.episodes == 0 || args.repeats == 0 {
        bail!("--episodes and --repeats must be positive");
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let label = args
        .label
        .clone()
        .unwrap_or_else(|| policy.algo().display().to_owned());
    let mut results = Vec::new();
    for name in &args.scenarios {
        let scenario =
            Arc::new(Scenario::load(name).with_context(|| format!("loading scenario {name}"))?);
        let mut summaries = Vec::new();
        let mut first: Vec<EpisodeRecord> = Vec::new();
        for r in 0..args.repeats {
            let records = evaluate(
                scenario.clone(),
                config.clone(),
                args.episodes,
                args.seed + r as u64,
                r == 0,
                &mut |o| policy.act(o),
            )
            .with_context(|| format!("evaluating on {name}"))?;
            let s = EvalSummary::of(&records);
            println!(
                "{label:8} {name:6} repeat {r}: success {:5.1}%  collision {:5.1}%  timeout {:5.1}%  spin {:4.1}%  path {:.3} m  time {:.1} s",
                100.0 * s.success_rate,
                100.0 * s.collision_rate,
                100.0 * s.timeout_rate,
                100.0 * s.spin_rate,
                s.mean_success_path,
                s.mean_time_to_goal
            );
            if r == 0 {
                first = records;
            }
            summaries.push(s);
        }
        let pick =
            |f: fn(&EvalSummary) -> f64| mean_std(&summaries.iter().map(f).collect::<Vec<_>>());
        let res = ScenarioResult {
            scenario: name.clone(),
            success: pick(|s| s.success_rate),
            collision: pick(|s| s.collision_rate),
            timeout: pick(|s| s.timeout_rate),
            spin: pick(|s| s.spin_rate),
            path_length: pick(|s| s.mean_success_path),
            time_to_goal: pick(|s| s.mean_time_to_goal),
            repeats: summaries
                .iter()
                .map(|s| serde_json::to_value(s).expect("summary serialises"))
                .collect(),
        };
        let trajectories: Vec<Trajectory> = first
            .iter()
            .map(|r| Trajectory {
                points: r.trajectory.clone().unwrap_or_default(),
                goal: (r.goal[0], r.goal[1]),
                outcome: r.outcome,
            })
            .collect();
        let png = args.out.join(format!("trajectories-{}.png", scenario.name));
        let movers = acrnav_sim::NavEnv::movers_at(&scenario, 0.0);
        let title = format!(
            "{label} on {}: {} episodes, success {:.0}%, collision {:.0}%, timeout {:.0}%",
            scenario.name,
            args.episodes,
            100.0 * summaries[0].success_rate,
            100.0 * summaries[0].collision_rate,
            100.0 * summaries[0].timeout_rate
        );
        render_png(&png, &scenario, &movers, &trajectories, None, &title)?;
        results.push(res);
    }
    let file = EvalFile {
        label,
        algo: policy.algo().name().into(),
        policy: args.policy.display().to_string(),
        episodes: args.episodes,
        repeats: args.repeats,
        seed: args.seed,
        results,
    };
    std::fs::write(
        args.out.join("eval.json"),
        serde_json::to_string_pretty(&file)?,
    )?;
    std::fs::write(
        args.out.join("eval.md"),
        tables(std::slice::from_ref(&file), &command_line()),
    )?;
    println!("wrote {}", args.out.join("eval.json").display());
    Ok(())
}

fn command_line() -> String {
    std::env::args().collect::<Vec<_>>().join(" ")
}

/// Paper Table 2 (success rates) and Table 3 (trajectory lengths), as (method, env1, env2, env3).
const PAPER_SUCCESS: [(&str, [f64; 3]); 4] = [
    ("DDPG", [96.00, 95.33, 89.67]),
    ("TD3", [96.00, 94.00, 90.33]),
    ("SAC", [96.67, 95.00, 88.00]),
    ("ACR-TD3", [99.00, 98.00, 96.67]),
];
const PAPER_LENGTH: [(&str, [f64; 3]); 4] = [
    ("DDPG", [4.476, 4.553, 4.785]),
    ("TD3", [4.531, 4.557, 4.768]),
    ("SAC", [4.508, 4.989, 5.014]),
    ("ACR-TD3", [4.307, 4.452, 4.547]),
];

fn cell(r: Option<&ScenarioResult>, f: fn(&ScenarioResult) -> MeanStd, pct: bool) -> String {
    match r {
        None => "-".into(),
        Some(r) => {
            let m = f(r);
            if !m.mean.is_finite() {
                "n/a".into()
            } else if pct {
                format!("{:.2}% ± {:.2}", 100.0 * m.mean, 100.0 * m.std)
            } else {
                format!("{:.3} ± {:.3}", m.mean, m.std)
            }
        }
    }
}

/// Markdown of both tables for a set of evaluations.
pub fn tables(files: &[EvalFile], command: &str) -> String {
    let envs = ["env1", "env2", "env3"];
    let mut md = String::new();
    let find = |f: &EvalFile, e: &str| f.results.iter().find(|r| r.scenario == e).cloned();
    for (title, paper, f, pct) in [
        (
            "Table 2. Navigation success rate (ours: mean ± std over repeats)",
            &PAPER_SUCCESS,
            (|r: &ScenarioResult| r.success) as fn(&ScenarioResult) -> MeanStd,
            true,
        ),
        (
            "Table 3. Trajectory length of successful episodes, m (ours: mean ± std over repeats)",
            &PAPER_LENGTH,
            |r: &ScenarioResult| r.path_length,
            false,
        ),
    ] {
        let _ = writeln!(md, "## {title}\n");
        let _ = writeln!(
            md,
            "| Method | Env1 (ours) | Env1 (paper) | Env2 (ours) | Env2 (paper) | Env3 (ours) | Env3 (paper) |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|---|---|");
        for (method, p) in paper.iter() {
            let ours: Vec<&EvalFile> = files.iter().filter(|x| x.label == *method).collect();
            let file = ours.first();
            let mut row = format!("| {method} |");
            for (k, e) in envs.iter().enumerate() {
                let r = file.and_then(|x| find(x, e));
                let paper_cell = if pct {
                    format!("{:.2}%", p[k])
                } else {
                    format!("{:.3}", p[k])
                };
                let _ = write!(row, " {} | {} |", cell(r.as_ref(), f, pct), paper_cell);
            }
            let _ = writeln!(md, "{row}");
        }
        for x in files
            .iter()
            .filter(|x| !paper.iter().any(|(m, _)| *m == x.label))
        {
            let mut row = format!("| {} |", x.label);
            for e in envs {
                let _ = write!(row, " {} | - |", cell(find(x, e).as_ref(), f, pct));
            }
            let _ = writeln!(md, "{row}");
        }
        let _ = writeln!(md);
    }
    let _ = writeln!(
        md,
        "Other rates (ours, mean over repeats): collision / timeout / spin-in-place\n"
    );
    let _ = writeln!(md, "| Method | Env1 | Env2 | Env3 |");
    let _ = writeln!(md, "|---|---|---|---|");
    for x in files {
        let mut row = format!("| {} |", x.label);
        for e in envs {
            match find(x, e) {
                Some(r) => {
                    let _ = write!(
                        row,
                        " {:.1}% / {:.1}% / {:.1}% |",
                        100.0 * r.collision.mean,
                        100.0 * r.timeout.mean,
                        100.0 * r.spin.mean
                    );
                }
                None => row.push_str(" - |"),
            }
        }
        let _ = writeln!(md, "{row}");
    }
    let _ = writeln!(
        md,
        "\nEach of ours: {} episodes x {} repeats per environment, deterministic policy.",
        files.first().map_or(0, |f| f.episodes),
        files.first().map_or(0, |f| f.repeats)
    );
    let _ = writeln!(md, "Made by: `{command}`");
    md
}

/// Arguments of `acrnav report`.
#[derive(Debug, clap::Args)]
pub struct ReportArgs {
    /// eval.json files (or folders holding one) of the algorithms to compare.
    #[arg(required = true)]
    pub evals: Vec<PathBuf>,
    /// Output folder for table2.md and table3.md.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
}

fn read_eval(p: &Path) -> Result<EvalFile> {
    let p = if p.is_dir() {
        p.join("eval.json")
    } else {
        p.to_owned()
    };
    let text = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))
}

/// Writes results/table2.md and results/table3.md.
pub fn report(args: &ReportArgs) -> Result<()> {
    let files = args
        .evals
        .iter()
        .map(|p| read_eval(p))
        .collect::<Result<Vec<_>>>()?;
    let all = tables(&files, &command_line());
    let (t2, rest) = all.split_once("## Table 3").unwrap_or((&all, ""));
    let t3 = format!("## Table 3{rest}");
    std::fs::create_dir_all(&args.out)?;
    let footer = all
        .split_once("Other rates")
        .map(|(_, f)| format!("Other rates{f}"))
        .unwrap_or_default();
    std::fs::write(
        args.out.join("table2.md"),
        format!("# Paper Table 2, reproduced\n\n{t2}{footer}"),
    )?;
    std::fs::write(
        args.out.join("table3.md"),
        format!("# Paper Table 3, reproduced\n\n{}", t3),
    )?;
    println!(
        "wrote {} and {}",
        args.out.join("table2.md").display(),
        args.out.join("table3.md").display()
    );
    Ok(())
}
