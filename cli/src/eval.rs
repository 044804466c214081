//! `acrnav eval` (a policy on a fixed evaluation set per scenario) and `acrnav report` (paper
//! Tables 2 and 3, the validation table and the ablation table, aggregated over training seeds).
//!
//! The evaluation set of a scenario is fixed by `(scenario, episodes, seed, protocol)`: every
//! policy evaluated with the same arguments meets the same starts, goals and mover phases
//! ([`acrnav_learner::eval::evaluate`]). 500 episodes put the standard error of a success rate
//! at or below 2.2 points (2 points or less from 80 % on).
//!
//! A report groups eval files by label: each file is one training seed, a cell is the mean over
//! seeds with a 95 % confidence interval over seeds (Student t), never over episodes or repeats.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use acrnav_learner::PolicyNet;
use acrnav_learner::eval::{EpisodeRecord, EvalSummary, MoverImpacts, evaluate};
use acrnav_sim::{MoverClearance, Scenario};
use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use crate::render::{Trajectory, render_png};

/// The test worlds of the paper, in table order.
pub const TEST_SCENARIOS: [&str; 3] = ["env1", "env2", "env3"];

/// Trajectories drawn per scenario picture.
const DRAWN: usize = 100;

/// Arguments of `acrnav eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Policy file (`policy.safetensors` of a run, or one under `results/runs/`).
    #[arg(long)]
    pub policy: PathBuf,
    /// Scenarios (built-in names or files).
    #[arg(long, value_delimiter = ',', default_value = "env1,env2,env3")]
    pub scenarios: Vec<String>,
    /// Episodes of the fixed evaluation set per scenario (500: standard error <= 2.2 points).
    #[arg(long, default_value_t = 500)]
    pub episodes: usize,
    /// Seed of the evaluation set (the same for every policy compared).
    #[arg(long, default_value_t = 1000)]
    pub seed: u64,
    /// Simulator config TOML. By default the one the policy carries (its training settings),
    /// or the defaults for a policy file that carries none; a config whose observation differs
    /// from the policy's is refused.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Accept a `--config` whose observation differs from the policy's: only to measure what an
    /// observation change does to a trained policy (e.g. reading test goals at the training
    /// arena's scale with `goal_norm = "constant"`).
    #[arg(long)]
    pub allow_observation_change: bool,
    /// Goal rule of the test protocol for every scenario: `start` (goals clear of the movers
    /// where they are at t = 0, the original rule) or `path` (clear of their whole path or
    /// region). Default: each scenario's own `goals.mover_clearance` (env1-3: start).
    #[arg(long, value_enum)]
    pub mover_clearance: Option<ClearanceArg>,
    /// Output folder: eval.json, eval.md, trajectories-<scenario>.png.
    #[arg(long, default_value = "runs/eval")]
    pub out: PathBuf,
    /// Label for tables (default: the policy's algorithm). Files with one label are seeds of one recipe.
    #[arg(long)]
    pub label: Option<String>,
}

/// `--mover-clearance` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClearanceArg {
    /// Clear of the movers at t = 0.
    Start,
    /// Clear of the movers' whole paths or regions.
    Path,
}

impl From<ClearanceArg> for MoverClearance {
    fn from(c: ClearanceArg) -> Self {
        match c {
            ClearanceArg::Start => MoverClearance::Start,
            ClearanceArg::Path => MoverClearance::Path,
        }
    }
}

/// One scenario's evaluation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ScenarioResult {
    /// Scenario name (its `name`, not the path it was given as).
    pub scenario: String,
    /// What it was given as (a built-in name or a file).
    pub source: String,
    /// The summary of the fixed set.
    pub summary: EvalSummary,
}

/// What `eval.json` holds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalFile {
    /// Format of this file.
    pub format: String,
    /// Label in tables.
    pub label: String,
    /// Algorithm of the policy.
    pub algo: String,
    /// Policy file evaluated.
    pub policy: String,
    /// Training seed, read from the run's `config.toml` beside the policy when there is one.
    pub train_seed: Option<u64>,
    /// Episodes per scenario.
    pub episodes: usize,
    /// Seed of the evaluation set.
    pub seed: u64,
    /// The `--mover-clearance` override, if any.
    pub mover_clearance: Option<ClearanceArg>,
    /// Where the simulator settings came from.
    pub env_source: String,
    /// Per scenario.
    pub results: Vec<ScenarioResult>,
}

const FORMAT: &str = "acrnav-eval-2";

fn train_seed_beside(policy: &Path) -> Option<u64> {
    let cfg = policy.parent()?.join("config.toml");
    let text = std::fs::read_to_string(cfg).ok()?;
    let value: toml::Table = toml::from_str(&text).ok()?;
    value.get("seed")?.as_integer().map(|s| s as u64)
}

/// Runs the evaluation and writes its files.
pub fn run(args: &EvalArgs) -> Result<()> {
    let policy = PolicyNet::load(&args.policy)
        .with_context(|| format!("loading the policy {}", args.policy.display()))?;
    if args.episodes == 0 {
        bail!("--episodes must be positive");
    }
    let (mut env, env_source) = match &args.config {
        Some(path) => {
            let env = crate::load_config(Some(path))?;
            if !args.allow_observation_change {
                policy
                    .check_env(&env)
                    .with_context(|| format!("checking {} against the policy", path.display()))?;
            }
            (env, path.display().to_string())
        }
        None => match policy.env_config() {
            Some(env) => (env.clone(), "the policy file".to_owned()),
            None => (
                policy.trained_env_config(),
                "defaults (the policy file carries no settings)".to_owned(),
            ),
        },
    };
    if let Some(rule) = args.mover_clearance {
        env.goals.mover_clearance = Some(rule.into());
    }
    let env = Arc::new(env);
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
        let records = evaluate(
            scenario.clone(),
            env.clone(),
            args.episodes,
            args.seed,
            true,
            &mut |o| policy.act(o),
        )
        .with_context(|| format!("evaluating on {name}"))?;
        let s = EvalSummary::of(&records);
        let impacts = s.mover_impacts.unwrap_or_default();
        let reverse = match s.reverse_step_share {
            Some(r) if r > 0.0 => format!("  reversing {:.1}% of steps", 100.0 * r),
            _ => String::new(),
        };
        println!(
            "{label:8} {:14} success {:5.1}% (se {:.1})  collision {:5.1}% (wall {:.1}, static {:.1}, mover {:.1}: drove into {:.1}, run into {:.1}, standing {:.1})  timeout {:4.1}%  spin {:4.1}%  path {:.3} m  efficiency {:.3}  time {:.1} s{reverse}",
            scenario.name,
            100.0 * s.success_rate,
            100.0 * s.success_stderr,
            100.0 * s.collision_rate,
            100.0 * s.collision_wall_rate,
            100.0 * s.collision_static_rate,
            100.0 * s.collision_mover_rate,
            100.0 * impacts.drove_into_rate,
            100.0 * impacts.struck_rate,
            100.0 * impacts.standing_rate,
            100.0 * s.timeout_rate,
            100.0 * s.spin_rate,
            s.mean_success_path,
            s.mean_path_efficiency,
            s.mean_time_to_goal
        );
        draw(&args.out, &label, &scenario, &records, &s)?;
        results.push(ScenarioResult {
            scenario: scenario.name.clone(),
            source: name.clone(),
            summary: s,
        });
    }
    let file = EvalFile {
        format: FORMAT.into(),
        label,
        algo: policy.algo().name().into(),
        policy: args.policy.display().to_string(),
        train_seed: train_seed_beside(&args.policy),
        episodes: args.episodes,
        seed: args.seed,
        mover_clearance: args.mover_clearance,
        env_source,
        results,
    };
    std::fs::write(
        args.out.join("eval.json"),
        serde_json::to_string_pretty(&file)?,
    )?;
    let groups = group(std::slice::from_ref(&file));
    let mut md = test_tables(&groups);
    md.push_str(&scenario_table(&groups, "All scenarios evaluated", None));
    let _ = writeln!(md, "\nMade by: `{}`", command_line());
    std::fs::write(args.out.join("eval.md"), md)?;
    println!("wrote {}", args.out.join("eval.json").display());
    Ok(())
}

fn draw(
    out: &Path,
    label: &str,
    scenario: &Scenario,
    records: &[EpisodeRecord],
    s: &EvalSummary,
) -> Result<()> {
    let trajectories: Vec<Trajectory> = records
        .iter()
        .take(DRAWN)
        .map(|r| Trajectory {
            points: r.trajectory.clone().unwrap_or_default(),
            goal: (r.goal[0], r.goal[1]),
            outcome: r.outcome,
        })
        .collect();
    let png = out.join(format!("trajectories-{}.png", scenario.name));
    let movers = acrnav_sim::NavEnv::movers_at(scenario, 0.0);
    let generated = if scenario.generator.is_some() {
        " (worlds differ per episode; one drawn)"
    } else {
        ""
    };
    let title = format!(
        "{label} on {}{generated}: first {} of {} episodes; all: success {:.0}%, collision {:.0}%, timeout {:.0}%",
        scenario.name,
        trajectories.len(),
        s.episodes,
        100.0 * s.success_rate,
        100.0 * s.collision_rate,
        100.0 * s.timeout_rate
    );
    render_png(&png, scenario, &movers, &trajectories, None, &title)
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

/// Mean over seeds and the half-width of its 95 % confidence interval (Student t over seeds;
/// NaN with fewer than two seeds).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SeedStat {
    /// Mean over seeds.
    pub mean: f64,
    /// Half-width of the 95 % confidence interval.
    pub ci95: f64,
    /// Seeds with a finite value.
    pub n: usize,
}

/// Two-sided 97.5 % quantiles of Student's t for 1..=30 degrees of freedom.
const T975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
    2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
    2.052, 2.048, 2.045, 2.042,
];

/// [`SeedStat`] of per-seed values (non-finite ones, e.g. path length with no success, skipped).
pub fn seed_stat(values: &[f64]) -> SeedStat {
    let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    let n = v.len();
    if n == 0 {
        return SeedStat {
            mean: f64::NAN,
            ci95: f64::NAN,
            n,
        };
    }
    let mean = v.iter().sum::<f64>() / n as f64;
    if n < 2 {
        return SeedStat {
            mean,
            ci95: f64::NAN,
            n,
        };
    }
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let t = T975[(n - 2).min(T975.len() - 1)];
    SeedStat {
        mean,
        ci95: t * (var / n as f64).sqrt(),
        n,
    }
}

/// Eval files of one label: the seeds of one recipe.
#[derive(Debug)]
pub struct Group<'a> {
    /// The label.
    pub label: String,
    /// One file per seed.
    pub files: Vec<&'a EvalFile>,
}

impl Group<'_> {
    /// Per-seed values of one scenario's field.
    fn values(&self, scenario: &str, f: fn(&EvalSummary) -> f64) -> Vec<f64> {
        self.files
            .iter()
            .filter_map(|x| x.results.iter().find(|r| r.scenario == scenario))
            .map(|r| f(&r.summary))
            .collect()
    }

    fn stat(&self, scenario: &str, f: fn(&EvalSummary) -> f64) -> Option<SeedStat> {
        let v = self.values(scenario, f);
        (!v.is_empty()).then(|| seed_stat(&v))
    }

    fn scenarios(&self) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for f in &self.files {
            for r in &f.results {
                if !out.contains(&r.scenario) {
                    out.push(r.scenario.clone());
                }
            }
        }
        out
    }
}

/// Groups files by label, in first-seen order.
pub fn group(files: &[EvalFile]) -> Vec<Group<'_>> {
    let mut groups: Vec<Group<'_>> = Vec::new();
    for f in files {
        match groups.iter_mut().find(|g| g.label == f.label) {
            Some(g) => g.files.push(f),
            None => groups.push(Group {
                label: f.label.clone(),
                files: vec![f],
            }),
        }
    }
    groups
}

fn fmt_stat(s: Option<SeedStat>, pct: bool) -> String {
    let Some(s) = s else { return "-".into() };
    if !s.mean.is_finite() {
        return "n/a".into();
    }
    let k = if pct { 100.0 } else { 1.0 };
    let (m, c) = (k * s.mean, k * s.ci95);
    let unit = if pct { "%" } else { "" };
    let digits = if pct { 1 } else { 3 };
    if s.n < 2 {
        format!("{m:.digits$}{unit} (1 seed)")
    } else {
        format!("{m:.digits$}{unit} ± {c:.digits$} ({} seeds)", s.n)
    }
}

/// Paper Tables 2 and 3 plus the outcome split, for env1-3.
pub fn test_tables(groups: &[Group<'_>]) -> String {
    let mut md = String::new();
    let header = |md: &mut String, title: &str| {
        let _ = writeln!(md, "## {title}\n");
        let _ = writeln!(
            md,
            "| Method | Env1 (ours) | Env1 (paper) | Env2 (ours) | Env2 (paper) | Env3 (ours) | Env3 (paper) |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|---|---|");
    };
    for (title, paper, f, pct) in [
        (
            "Table 2. Navigation success rate (mean over training seeds ± 95 % CI over seeds)",
            &PAPER_SUCCESS,
            (|s: &EvalSummary| s.success_rate) as fn(&EvalSummary) -> f64,
            true,
        ),
        (
            "Table 3. Trajectory length of successful episodes, m (mean over seeds ± 95 % CI)",
            &PAPER_LENGTH,
            |s: &EvalSummary| s.mean_success_path,
            false,
        ),
    ] {
        header(&mut md, title);
        for g in groups {
            let p = paper.iter().find(|(m, _)| *m == g.label).map(|(_, p)| p);
            let mut row = format!("| {} |", g.label);
            for (k, e) in TEST_SCENARIOS.iter().enumerate() {
                let paper_cell = match p {
                    Some(p) if pct => format!("{:.2}%", p[k]),
                    Some(p) => format!("{:.3}", p[k]),
                    None => "-".into(),
                };
                let _ = write!(row, " {} | {} |", fmt_stat(g.stat(e, f), pct), paper_cell);
            }
            let _ = writeln!(md, "{row}");
        }
        let _ = writeln!(md);
    }
    md.push_str(&path_table(groups, &TEST_SCENARIOS));
    md.push('\n');
    md.push_str(&outcome_table(groups, &TEST_SCENARIOS));
    md.push_str(&impact_table(groups, &TEST_SCENARIOS));
    md
}

/// How the mover collisions came about ([`MoverImpacts`]), mean over
/// the seeds whose files record it; empty when none does (files written before it was).
fn impact_table(groups: &[Group<'_>], scenarios: &[&str]) -> String {
    let per_seed = |g: &Group<'_>, e: &str, f: fn(&MoverImpacts) -> f64| -> Vec<f64> {
        g.files
            .iter()
            .filter_map(|x| x.results.iter().find(|r| r.scenario == e))
            .filter_map(|r| r.summary.mover_impacts.as_ref().map(f))
            .collect()
    };
    let recorded = groups.iter().any(|g| {
        scenarios
            .iter()
            .any(|e| !per_seed(g, e, |m| m.struck_rate).is_empty())
    });
    if !recorded {
        return String::new();
    }
    let mut md = String::from("\n");
    table_head(
        &mut md,
        "Mover collisions by how they came about (% of episodes, mean over seeds): the robot drove into the mover / was run into by it (standing)",
        scenarios,
    );
    for g in groups {
        let mut row = format!("| {} |", g.label);
        for e in scenarios {
            let m = |f: fn(&MoverImpacts) -> f64| {
                let v = per_seed(g, e, f);
                (!v.is_empty()).then(|| 100.0 * v.iter().sum::<f64>() / v.len() as f64)
            };
            match (
                m(|x| x.drove_into_rate),
                m(|x| x.struck_rate),
                m(|x| x.standing_rate),
            ) {
                (Some(d), Some(s), Some(st)) => {
                    let _ = write!(row, " {d:.1} / {s:.1} ({st:.1}) |");
                }
                _ => row.push_str(" - |"),
            }
        }
        let _ = writeln!(md, "{row}");
    }
    md
}

/// A `## title` and the head of a table with one column per scenario.
fn table_head(md: &mut String, title: &str, scenarios: &[&str]) {
    let _ = writeln!(md, "## {title}\n");
    let mut head = "| Method |".to_owned();
    let mut rule = "|---|".to_owned();
    for s in scenarios {
        let _ = write!(head, " {s} |");
        rule.push_str("---|");
    }
    let _ = writeln!(md, "{head}\n{rule}");
}

/// Path efficiency of the successful episodes per scenario, mean over seeds ± 95 % CI.
fn path_table(groups: &[Group<'_>], scenarios: &[&str]) -> String {
    let mut md = String::new();
    table_head(
        &mut md,
        "Path efficiency of successful episodes: path length / start-goal distance (1 = straight line)",
        scenarios,
    );
    for g in groups {
        let mut row = format!("| {} |", g.label);
        for e in scenarios {
            let _ = write!(
                row,
                " {} |",
                fmt_stat(g.stat(e, |s| s.mean_path_efficiency), false)
            );
        }
        let _ = writeln!(md, "{row}");
    }
    md
}

/// Collision split, timeouts and spinning, mean over seeds.
fn outcome_table(groups: &[Group<'_>], scenarios: &[&str]) -> String {
    let mut md = String::new();
    table_head(
        &mut md,
        "Outcomes by cause (mean over seeds): collision with wall / static obstacle / moving cylinder, timeout, spinning",
        scenarios,
    );
    for g in groups {
        let mut row = format!("| {} |", g.label);
        for e in scenarios {
            let m = |f: fn(&EvalSummary) -> f64| 100.0 * seed_stat(&g.values(e, f)).mean;
            if g.values(e, |s| s.success_rate).is_empty() {
                row.push_str(" - |");
                continue;
            }
            let _ = write!(
                row,
                " {:.1} / {:.1} / {:.1}, {:.1}, {:.1} |",
                m(|s| s.collision_wall_rate),
                m(|s| s.collision_static_rate),
                m(|s| s.collision_mover_rate),
                m(|s| s.timeout_rate),
                m(|s| s.spin_rate),
            );
        }
        let _ = writeln!(md, "{row}");
    }
    md
}

/// Success per scenario (all scenarios the groups hold, or `only`), plus the mean over them.
pub fn scenario_table(groups: &[Group<'_>], title: &str, only: Option<&[String]>) -> String {
    let mut scenarios: Vec<String> = Vec::new();
    for g in groups {
        for s in g.scenarios() {
            if !scenarios.contains(&s) && only.is_none_or(|o| o.contains(&s)) {
                scenarios.push(s);
            }
        }
    }
    let mut md = String::new();
    let _ = writeln!(
        md,
        "\n## {title}: success rate (mean over training seeds ± 95 % CI over seeds)\n"
    );
    let mut head = "| Recipe |".to_owned();
    let mut rule = "|---|".to_owned();
    for s in &scenarios {
        let _ = write!(head, " {s} |");
        rule.push_str("---|");
    }
    let _ = writeln!(md, "{head} mean of worlds |\n{rule}---|");
    for g in groups {
        let mut row = format!("| {} |", g.label);
        for s in &scenarios {
            let _ = write!(row, " {} |", fmt_stat(g.stat(s, |x| x.success_rate), true));
        }
        // Per seed, the mean over worlds; then the statistic over seeds.
        let per_seed: Vec<f64> = g
            .files
            .iter()
            .filter_map(|f| {
                let v: Vec<f64> = f
                    .results
                    .iter()
                    .filter(|r| scenarios.contains(&r.scenario))
                    .map(|r| r.summary.success_rate)
                    .collect();
                (v.len() == scenarios.len()).then(|| v.iter().sum::<f64>() / v.len() as f64)
            })
            .collect();
        let _ = writeln!(row, " {} |", fmt_stat(Some(seed_stat(&per_seed)), true));
        md.push_str(&row);
    }
    let refs: Vec<&str> = scenarios.iter().map(String::as_str).collect();
    md.push('\n');
    md.push_str(&outcome_table(groups, &refs));
    md.push_str(&impact_table(groups, &refs));
    md.push('\n');
    md.push_str(&path_table(groups, &refs));
    md
}

/// What `acrnav report` writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ReportKind {
    /// Paper Tables 2 and 3 on env1-3 (`table2.md`, `table3.md`).
    Test,
    /// Every non-test scenario of the files (`validation.md`).
    Validation,
    /// Recipes side by side on the validation worlds (`ablations.md`).
    Ablations,
}

/// Arguments of `acrnav report`.
#[derive(Debug, clap::Args)]
pub struct ReportArgs {
    /// eval.json files (or folders holding one); files with the same label are seeds of one recipe.
    #[arg(required = true)]
    pub evals: Vec<PathBuf>,
    /// Output folder.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// Which table.
    #[arg(long, value_enum, default_value = "test")]
    pub kind: ReportKind,
    /// Free text put under the title (what the runs are, their budget).
    #[arg(long, default_value = "")]
    pub note: String,
}

fn read_eval(p: &Path) -> Result<EvalFile> {
    let p = if p.is_dir() {
        p.join("eval.json")
    } else {
        p.to_owned()
    };
    let text = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
    let file: EvalFile = serde_json::from_str(&text).with_context(|| {
        format!(
            "parsing {} (an eval.json of format {FORMAT}; re-run `acrnav eval` for older files)",
            p.display()
        )
    })?;
    Ok(file)
}

fn provenance(files: &[EvalFile], paths: &[PathBuf]) -> String {
    let mut md = String::from(
        "\n## Evaluations behind this table\n\n| label | train seed | eval file | policy evaluated | episodes | eval seed | goal rule |\n|---|---|---|---|---|---|---|\n",
    );
    for (f, p) in files.iter().zip(paths) {
        let _ = writeln!(
            md,
            "| {} | {} | `{}` | `{}` | {} | {} | {} |",
            f.label,
            f.train_seed.map_or("-".into(), |s| s.to_string()),
            p.display(),
            f.policy,
            f.episodes,
            f.seed,
            f.mover_clearance
                .map_or("scenario's own".into(), |c| format!("{c:?}").to_lowercase())
        );
    }
    md
}

/// Writes the report of `--kind`.
pub fn report(args: &ReportArgs) -> Result<()> {
    let files = args
        .evals
        .iter()
        .map(|p| read_eval(p))
        .collect::<Result<Vec<_>>>()?;
    let groups = group(&files);
    std::fs::create_dir_all(&args.out)?;
    let made_by = format!("\nMade by: `{}`\n", command_line());
    let note = if args.note.is_empty() {
        String::new()
    } else {
        format!("{}\n\n", args.note)
    };
    let mut per_seed = BTreeMap::new();
    for g in &groups {
        per_seed.insert(g.label.clone(), g.files.len());
    }
    let written: Vec<PathBuf> = match args.kind {
        ReportKind::Test => {
            let all = test_tables(&groups);
            let (t2, rest) = all.split_once("## Table 3").unwrap_or((&all, ""));
            let t3 = format!("## Table 3{rest}");
            let p2 = args.out.join("table2.md");
            let p3 = args.out.join("table3.md");
            std::fs::write(
                &p2,
                format!(
                    "# Paper Table 2, reproduced\n\n{note}{t2}{}{made_by}",
                    provenance(&files, &args.evals)
                ),
            )?;
            std::fs::write(
                &p3,
                format!(
                    "# Paper Table 3, reproduced\n\n{note}{t3}{}{made_by}",
                    provenance(&files, &args.evals)
                ),
            )?;
            vec![p2, p3]
        }
        ReportKind::Validation | ReportKind::Ablations => {
            let val: Vec<String> = groups
                .iter()
                .flat_map(Group::scenarios)
                .filter(|s| !TEST_SCENARIOS.contains(&s.as_str()))
                .collect();
            let (name, title) = match args.kind {
                ReportKind::Validation => ("validation.md", "Validation worlds"),
                _ => ("ablations.md", "Ablations on the validation worlds"),
            };
            let p = args.out.join(name);
            std::fs::write(
                &p,
                format!(
                    "# {title}\n\n{note}{}{}{made_by}",
                    scenario_table(&groups, title, Some(&val)),
                    provenance(&files, &args.evals)
                ),
            )?;
            vec![p]
        }
    };
    for p in written {
        println!("wrote {}", p.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(label: &str, seed: u64, success: [f64; 2]) -> EvalFile {
        let result = |scenario: &str, p: f64| ScenarioResult {
            scenario: scenario.into(),
            source: scenario.into(),
            summary: EvalSummary {
                episodes: 500,
                success_rate: p,
                collision_rate: 1.0 - p,
                collision_mover_rate: 1.0 - p,
                mean_success_path: 4.0 + p,
                mean_path_efficiency: 1.1,
                ..EvalSummary::default()
            },
        };
        EvalFile {
            format: FORMAT.into(),
            label: label.into(),
            algo: "acr-td3".into(),
            policy: format!("runs/{label}-{seed}/policy.safetensors"),
            train_seed: Some(seed),
            episodes: 500,
            seed: 1000,
            mover_clearance: None,
            env_source: "the policy file".into(),
            results: vec![result("env3", success[0]), result("val-a", success[1])],
        }
    }

    #[test]
    fn seed_statistics_use_student_t_over_seeds() {
        let s = seed_stat(&[0.9, 0.95, 1.0]);
        assert!((s.mean - 0.95).abs() < 1e-12);
        // sd 0.05, n 3: 4.303 * 0.05 / sqrt(3).
        assert!((s.ci95 - 4.303 * 0.05 / 3f64.sqrt()).abs() < 1e-9, "{s:?}");
        assert_eq!(s.n, 3);
        let one = seed_stat(&[0.7]);
        assert!(one.ci95.is_nan() && one.n == 1);
        let skip = seed_stat(&[f64::NAN, 0.5, 0.7]);
        assert_eq!(skip.n, 2);
    }

    #[test]
    fn tables_group_seeds_by_label_and_show_the_new_columns() {
        let files = vec![
            file("ACR-TD3", 0, [0.96, 0.90]),
            file("TD3", 0, [0.80, 0.70]),
            file("ACR-TD3", 1, [0.98, 0.94]),
            file("ACR-TD3", 2, [1.0, 0.98]),
        ];
        let groups = group(&files);
        assert_eq!(groups.len(), 2);
        assert_eq!(groups[0].files.len(), 3);
        let md = test_tables(&groups);
        // env3 success: mean 98.0, CI 4.303 * 0.02 / sqrt(3) = 4.97 points.
        assert!(md.contains("98.0% ± 5.0 (3 seeds)"), "{md}");
        assert!(md.contains("80.0% (1 seed)"), "{md}");
        assert!(
            md.contains("| 96.67% |"),
            "the paper's Env3 figure alongside: {md}"
        );
        assert!(md.contains("Path efficiency"), "{md}");
        assert!(
            md.contains("wall / static obstacle / moving cylinder"),
            "{md}"
        );
        let val = scenario_table(&groups, "Validation", Some(&["val-a".to_owned()]));
        assert!(
            val.contains("| ACR-TD3 | 94.0% ± 9.9 (3 seeds) | 94.0% ± 9.9 (3 seeds) |"),
            "{val}"
        );
        assert!(
            !val.contains("env3 |"),
            "test worlds stay out of the validation table: {val}"
        );
        assert!(
            val.contains("## Path efficiency")
                && val.contains("| ACR-TD3 | 1.100 ± 0.000 (3 seeds) |"),
            "the validation worlds' path efficiency: {val}"
        );
    }

    #[test]
    fn the_impact_table_appears_only_with_recorded_impacts() {
        let old = vec![file("ACR-TD3", 0, [0.9, 0.9])];
        assert!(impact_table(&group(&old), &["env3"]).is_empty());
        let mut files = vec![
            file("ACR-TD3", 0, [0.9, 0.9]),
            file("ACR-TD3", 1, [0.9, 0.9]),
        ];
        for (f, struck) in files.iter_mut().zip([0.06, 0.04]) {
            f.results[0].summary.mover_impacts = Some(MoverImpacts {
                struck_rate: struck,
                standing_rate: 0.01,
                drove_into_rate: 0.1 - struck,
            });
        }
        // One seed of a second label without the record: "-" there, not a zero.
        files.push(file("TD3", 0, [0.8, 0.8]));
        let md = impact_table(&group(&files), &["env3", "val-a"]);
        assert!(md.contains("| ACR-TD3 | 5.0 / 5.0 (1.0) | - |"), "{md}");
        assert!(md.contains("| TD3 | - | - |"), "{md}");
    }
}
