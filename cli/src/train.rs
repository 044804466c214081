//! `acrnav train`: the in-process training run with a progress bar, Ctrl-C handling and
//! learning-curve plots.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use acrnav_learner::Algo;
use acrnav_learner::train::{TrainConfig, Trainer};
use anyhow::{Context, Result, anyhow};
use indicatif::{ProgressBar, ProgressStyle};
use plotters::prelude::*;

/// Arguments of `acrnav train`.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Algorithm: acr-td3, td3, ddpg or sac (overrides the config file's `algo`).
    #[arg(long)]
    pub algo: Option<Algo>,
    /// Training config TOML (`algo`, `seed`, `scenario`, `[train]`, `[agent]`, `[env]`); defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Seed (overrides the config).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Environment-step budget (overrides `train.total_env_steps`).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Wall-clock budget in minutes (overrides `train.max_minutes`).
    #[arg(long)]
    pub minutes: Option<f64>,
    /// Run directory (default runs/<algo>-seed<seed>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// libtorch intra-op threads for this run (0 = libtorch's default, one per core). Two runs side
    /// by side on a 2-core machine do best with 1 each.
    #[arg(long, default_value_t = 0)]
    pub threads: i32,
    /// Continue the run in this directory from its checkpoint (other options are ignored,
    /// except --steps and --minutes, which extend the budget).
    #[arg(long)]
    pub resume: Option<PathBuf>,
}

/// The exit status of `acrnav train` stopped by Ctrl-C (SIGINT) before its budget: 128 + 2, the
/// shell's convention, so that a wrapper tells a resumable stop from a finished run without
/// reading the checkpoint.
pub const INTERRUPTED_EXIT: i32 = 130;

/// How a training run ended: both leave a final checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ended {
    /// The step or time budget was spent.
    Finished,
    /// Ctrl-C before the budget: `acrnav train --resume <dir>` continues the run.
    Interrupted,
}

/// Runs training.
pub fn run(args: &TrainArgs) -> Result<Ended> {
    if args.threads > 0 {
        tch::set_num_threads(args.threads);
    }
    let mut trainer = if let Some(dir) = &args.resume {
        let mut t = Trainer::resume(dir).with_context(|| format!("resuming {}", dir.display()))?;
        if args.steps.is_some() || args.minutes.is_some() {
            let mut cfg = t.config().clone();
            if let Some(s) = args.steps {
                cfg.train.total_env_steps = s;
            }
            if let Some(m) = args.minutes {
                cfg.train.max_minutes = m;
            }
            let text = toml::to_string_pretty(&cfg)?;
            std::fs::write(dir.join("config.toml"), text)?;
            t = Trainer::resume(dir)?;
        }
        eprintln!("resumed {} at {} env steps", dir.display(), t.env_steps());
        if t.env_steps() > 0 && t.replay().is_empty() {
            // `train.checkpoint_replay = false` keeps checkpoints small, at this price.
            eprintln!(
                "warning: the checkpoint holds no replay buffer (train.checkpoint_replay = false): \
                 training goes on from an empty buffer, so this is not an exact continuation"
            );
        }
        t
    } else {
        let mut cfg = match &args.config {
            Some(p) => TrainConfig::load(p)?,
            None => TrainConfig::new(args.algo.unwrap_or(Algo::AcrTd3)),
        };
        if let Some(a) = args.algo {
            cfg.algo = a;
        }
        if let Some(s) = args.seed {
            cfg.seed = s;
        }
        if let Some(s) = args.steps {
            cfg.train.total_env_steps = s;
        }
        if let Some(m) = args.minutes {
            cfg.train.max_minutes = m;
        }
        let out = args
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from(format!("runs/{}-seed{}", cfg.algo.name(), cfg.seed)));
        Trainer::create(cfg, &out)
            .with_context(|| format!("creating the run in {}", out.display()))?
    };
    let dir = args.resume.clone().unwrap_or_else(|| {
        args.out.clone().unwrap_or_else(|| {
            PathBuf::from(format!(
                "runs/{}-seed{}",
                trainer.config().algo.name(),
                trainer.config().seed
            ))
        })
    });

    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("installing the Ctrl-C handler")?;
    }
    let total = trainer.config().train.total_env_steps;
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} steps  {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_position(trainer.env_steps());
    eprintln!(
        "training {} on `{}` ({} envs, {} env steps, {} min budget, {} products{}) into {}",
        trainer.config().algo.display(),
        trainer.config().scenario,
        trainer.config().train.num_envs,
        total,
        trainer.config().train.max_minutes,
        trainer.config().agent.matmul.resolved().name(),
        if trainer.config().agent.flush_denormal {
            format!(", {}", acrnav_learner::fpenv::FLUSHED)
        } else {
            String::new()
        },
        dir.display()
    );
    let metrics = dir.join("metrics.jsonl");
    let curves = dir.join("curves.png");
    let title = format!(
        "{} seed {}",
        trainer.config().algo.display(),
        trainer.config().seed
    );
    let mut last_plot = std::time::Instant::now();
    trainer.run(&|| stop.load(Ordering::SeqCst), &mut |p| {
        bar.set_position(p.env_steps);
        let evals: Vec<String> = p
            .last_eval
            .iter()
            .map(|(n, s)| format!("{n} {:.0}%", 100.0 * s))
            .collect();
        bar.set_message(format!(
            "ep {} | success(100) {:.0}% | {:.0} steps/s | {} upd ({:.0}/s) | eval {}",
            p.episodes,
            100.0 * p.success_rate,
            p.env_steps_per_s,
            p.updates,
            p.updates_per_s,
            if evals.is_empty() {
                "-".into()
            } else {
                evals.join(", ")
            }
        ));
        if last_plot.elapsed().as_secs() > 60 {
            last_plot = std::time::Instant::now();
            if let Err(e) = plot_curves(&metrics, &curves, &title) {
                bar.println(format!("warning: plotting failed: {e:#}"));
            }
        }
    })?;
    bar.finish();
    // A run shorter than `log_every` has no metrics to plot: the run itself succeeded.
    if let Err(e) = plot_curves(&metrics, &curves, &title) {
        eprintln!("no learning curves: {e:#}");
    }
    eprintln!(
        "final checkpoint in {}; policy {}; curves {}",
        dir.join("checkpoint").display(),
        dir.join("policy.safetensors").display(),
        curves.display()
    );
    // A Ctrl-C in the same step as the budget's end is a finished run.
    if stop.load(Ordering::SeqCst) && !trainer.budget_spent() {
        eprintln!(
            "interrupted at {} of {total} env steps; `acrnav train --resume {}` continues the run",
            trainer.env_steps(),
            dir.display()
        );
        return Ok(Ended::Interrupted);
    }
    Ok(Ended::Finished)
}

/// A named line of (env steps, value) points.
type Series = (String, Vec<(f64, f64)>);

fn series(
    lines: &[serde_json::Value],
    kind: &str,
    scenario: Option<&str>,
    key: &str,
) -> Vec<(f64, f64)> {
    lines
        .iter()
        .filter(|l| l["kind"] == kind && scenario.is_none_or(|s| l["scenario"] == s))
        .filter_map(|l| Some((l["env_steps"].as_f64()?, l[key].as_f64()?)))
        .filter(|(_, y)| y.is_finite())
        .collect()
}

/// Renders the learning curves of a run's `metrics.jsonl` to a PNG with four panels.
pub fn plot_curves(metrics: &Path, out: &Path, title: &str) -> Result<()> {
    let text = std::fs::read_to_string(metrics)
        .with_context(|| format!("reading {}", metrics.display()))?;
    let lines: Vec<serde_json::Value> = text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let root = BitMapBackend::new(out, (1400, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let text_ok = crate::render::font_available();
    let root = if text_ok {
        root.titled(title, ("sans-serif", 24))
            .map_err(|e| anyhow!("{e}"))?
    } else {
        root
    };
    let panels = root.split_evenly((2, 2));
    let max_x = lines
        .iter()
        .filter_map(|l| l["env_steps"].as_f64())
        .fold(1.0, f64::max);
    let scenarios: Vec<String> = {
        let mut s: Vec<String> = lines
            .iter()
            .filter(|l| l["kind"] == "eval")
            .filter_map(|l| l["scenario"].as_str().map(String::from))
            .collect();
        s.sort();
        s.dedup();
        s
    };
    let mut success: Vec<(String, Vec<(f64, f64)>)> = vec![(
        "train (last 100)".into(),
        series(&lines, "train", None, "success_rate"),
    )];
    for s in &scenarios {
        success.push((
            format!("eval {s}"),
            series(&lines, "eval", Some(s), "success_rate"),
        ));
    }
    let specs: Vec<(&str, Vec<Series>)> = vec![
        ("success rate", success),
        (
            "episode return (train, last 100)",
            vec![(
                "return".into(),
                series(&lines, "train", None, "mean_return"),
            )],
        ),
        (
            "critic loss / mean Q",
            vec![
                (
                    "critic loss".into(),
                    series(&lines, "train", None, "critic_loss"),
                ),
                ("Q".into(), series(&lines, "train", None, "q_mean")),
            ],
        ),
        (
            "actor loss terms",
            [
                "actor_q_loss",
                "acr_smooth",
                "acr_obstacle",
                "acr_boundary",
                "alpha",
                "entropy",
            ]
            .iter()
            .map(|k| ((*k).to_owned(), series(&lines, "train", None, k)))
            .filter(|(_, s)| !s.is_empty())
            .collect(),
        ),
    ];
    let colors = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(255, 127, 14),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
    ];
    for (area, (name, all)) in panels.iter().zip(specs) {
        let ys: Vec<f64> = all
            .iter()
            .flat_map(|(_, s)| s.iter().map(|p| p.1))
            .collect();
        let (mut lo, mut hi) = ys
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &y| {
                (a.min(y), b.max(y))
            });
        if !lo.is_finite() {
            (lo, hi) = (0.0, 1.0);
        }
        if hi - lo < 1e-9 {
            hi = lo + 1.0;
        }
        let pad = 0.05 * (hi - lo);
        let mut b = ChartBuilder::on(area);
        b.margin(12)
            .x_label_area_size(if text_ok { 35 } else { 5 })
            .y_label_area_size(if text_ok { 60 } else { 5 });
        if text_ok {
            b.caption(name, ("sans-serif", 18));
        }
        let mut chart = b
            .build_cartesian_2d(0.0..max_x, (lo - pad)..(hi + pad))
            .map_err(|e| anyhow!("{e}"))?;
        if text_ok {
            chart
                .configure_mesh()
                .x_desc("env steps")
                .light_line_style(WHITE.mix(0.0))
                .draw()
                .map_err(|e| anyhow!("{e}"))?;
        }
        for (k, (label, s)) in all.iter().enumerate() {
            let c = colors[k % colors.len()];
            let drawn = chart
                .draw_series(LineSeries::new(s.iter().copied(), c.stroke_width(2)))
                .map_err(|e| anyhow!("{e}"))?;
            if text_ok {
                drawn.label(label.clone()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
            }
        }
        if text_ok {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK.mix(0.3))
                .position(SeriesLabelPosition::LowerRight)
                .draw()
                .map_err(|e| anyhow!("{e}"))?;
        }
    }
    root.present()
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}
