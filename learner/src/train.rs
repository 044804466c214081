//! The in-process training loop: vectorised environments, random warm-up, exploration, replay,
//! updates, periodic evaluation, metrics and checkpoints with exact resume.
//!
//! A run directory holds:
//! - `config.toml`: the effective configuration (all defaults written out);
//! - `metrics.jsonl`: one JSON object per line, `"kind": "train"` every `log_every` env steps
//!   (rolling episode outcomes, reward terms, losses, Q, speeds) and `"kind": "eval"`;
//! - `checkpoint/`: `agent.safetensors` + `agent.json` (networks, targets, Adam moments, counters,
//!   noise generator), `replay.bin`, `trainer.json` (written last: the set's marker), swapped in
//!   as one set through `checkpoint.new/` and `checkpoint.old/` ([`crate::fsio::CheckpointDir`]:
//!   a kill or power cut at any point leaves one complete set, which resume finds);
//! - `policy.safetensors`: the latest actor alone, for `eval`.
//!
//! Resuming restores agent, optimiser, replay contents, counters and generators exactly; the
//! episodes that were in flight are restarted (at most `num_envs` partial episodes are dropped).

use std::collections::VecDeque;
use std::fs::OpenOptions;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use acrnav_replay::{Batch, ReplayBuffer};
use acrnav_sim::{EnvConfig, Outcome, Scenario};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::acr::ObsLayout;
use crate::agent::{ACT_DIM, Agent, TensorBatch, UpdateStats};
use crate::config::{AgentConfig, Algo};
use crate::error::LearnerError;
use crate::eval::{EvalSummary, evaluate};
use crate::fsio;
use crate::rollout::{Acting, Rollout};

/// Loop settings (`[train]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoopConfig {
    /// Stop after this many environment steps (summed over environments).
    pub total_env_steps: u64,
    /// Stop after this much training wall-clock time in minutes (0 = no limit). Counted over
    /// resumed sittings too.
    pub max_minutes: f64,
    /// Environments stepped together.
    pub num_envs: usize,
    /// Uniformly random actions for the first steps, before any update (25k in TD3; 10k here, as
    /// episodes are short).
    pub warmup_steps: u64,
    /// Gradient updates per environment step. 0.5 with 8 environments: 4 updates per vector step.
    pub updates_per_step: f64,
    /// Replay capacity (Table 1: 2e6).
    pub replay_capacity: usize,
    /// Evaluate every this many env steps (0 = never during training).
    pub eval_every: u64,
    /// Episodes per evaluation.
    pub eval_episodes: usize,
    /// Scenarios evaluated during training.
    pub eval_scenarios: Vec<String>,
    /// Checkpoint every this many env steps (0 = only at the end).
    pub checkpoint_every: u64,
    /// Also save the replay buffer in checkpoints (needed for an exact resume).
    pub checkpoint_replay: bool,
    /// Write a metrics line every this many env steps.
    pub log_every: u64,
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            total_env_steps: 1_000_000,
            max_minutes: 0.0,
            num_envs: 8,
            warmup_steps: 10_000,
            updates_per_step: 0.5,
            replay_capacity: 2_000_000,
            eval_every: 50_000,
            eval_episodes: 50,
            eval_scenarios: vec!["train".into(), "env3".into()],
            checkpoint_every: 100_000,
            checkpoint_replay: true,
            log_every: 5_000,
        }
    }
}

/// A whole training configuration: what `config.toml` of a run holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Algorithm.
    pub algo: Algo,
    /// Seed of everything.
    #[serde(default)]
    pub seed: u64,
    /// Training scenario (built-in name or file).
    #[serde(default = "default_scenario")]
    pub scenario: String,
    /// Loop settings.
    #[serde(default)]
    pub train: LoopConfig,
    /// Agent hyperparameters.
    #[serde(default)]
    pub agent: AgentConfig,
    /// Simulator settings.
    #[serde(default)]
    pub env: EnvConfig,
    /// Settings of the distributed run (`acrnav run`: replay-server, learner and actor-worker
    /// processes); the in-process `train` ignores them.
    #[serde(default)]
    pub distributed: DistributedConfig,
}

/// How experience reaches the replay-server.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Transport {
    /// iceoryx2 shared memory (same host).
    Shm,
    /// gRPC (any host).
    Grpc,
    /// Shared memory when the replay-server's address is on this host, gRPC otherwise.
    Auto,
}

impl Transport {
    /// Every transport.
    pub const ALL: [Transport; 3] = [Transport::Shm, Transport::Grpc, Transport::Auto];

    /// Its name, the config's and the flags' spelling: `shm`, `grpc` or `auto`.
    pub fn name(self) -> &'static str {
        match self {
            Transport::Shm => "shm",
            Transport::Grpc => "grpc",
            Transport::Auto => "auto",
        }
    }
}

impl std::fmt::Display for Transport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Parses `shm`, `grpc` or `auto` (what `--transport` takes); the error names the choices.
impl std::str::FromStr for Transport {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|t| t.name() == s)
            .ok_or_else(|| format!("`{s}`: expected shm, grpc or auto"))
    }
}

/// The distributed run's settings (section `[distributed]`). The rate of updates per environment
/// step (`train.updates_per_step`), the warm-up (`train.warmup_steps`), the exploration noise and
/// every hyperparameter are the in-process run's, so both runs train the same algorithm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DistributedConfig {
    /// Actor-worker processes (`acrnav run` starts this many). Pacing divides the learner's
    /// budget by it until the learner reports how many actors are active (every second, in the
    /// `Report` reply), then by that count: scaling a Kubernetes Deployment needs no config edit.
    pub actors: usize,
    /// Environments per actor-worker (`actors * envs_per_actor` replaces `train.num_envs`).
    pub envs_per_actor: usize,
    /// Transport of the local actors.
    pub transport: Transport,
    /// Transitions per batch an actor sends.
    pub batch_transitions: usize,
    /// The learner publishes the policy every this many updates.
    pub publish_every: u64,
    /// Sampled batches the learner keeps in flight.
    pub prefetch: u32,
    /// The replay-server checkpoints every this many seconds (0 = only on demand and at exit).
    pub replay_checkpoint_every_s: f64,
    /// The learner checkpoints every this many seconds (0 = only at exit); a killed learner
    /// loses the updates since its last one.
    pub learner_checkpoint_every_s: f64,
    /// Environment steps an actor may run ahead of the update ratio before it waits for the
    /// learner (`train.updates_per_step` is enforced at the actors, with the learner's step as the
    /// clock: a stalled learner stalls collection instead of flooding the buffer with stale data).
    pub max_ahead_steps: u64,
    /// `acrnav run` restarts a child that dies (an actor-worker; the learner and the
    /// replay-server resume from their checkpoints) with backoff, up to this many times in a row;
    /// one more death ends the run, naming the component and its log. 0 = the first death ends
    /// the run.
    pub max_restarts: u32,
    /// A restarted child that stays up this many seconds counts as recovered: its count of
    /// restarts in a row starts again from 0.
    pub restart_stable_s: f64,
}

impl Default for DistributedConfig {
    fn default() -> Self {
        Self {
            actors: 2,
            envs_per_actor: 4,
            transport: Transport::Shm,
            batch_transitions: 64,
            publish_every: 50,
            prefetch: 4,
            replay_checkpoint_every_s: 300.0,
            learner_checkpoint_every_s: 60.0,
            max_ahead_steps: 2_000,
            max_restarts: 5,
            restart_stable_s: 60.0,
        }
    }
}

fn default_scenario() -> String {
    "train".into()
}

impl TrainConfig {
    /// Defaults for `algo`.
    pub fn new(algo: Algo) -> Self {
        Self {
            algo,
            seed: 0,
            scenario: default_scenario(),
            train: LoopConfig::default(),
            agent: AgentConfig::default(),
            env: EnvConfig::default(),
            distributed: DistributedConfig::default(),
        }
    }

    /// Parses TOML; `origin` names the document in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, LearnerError> {
        let cfg: Self = toml::from_str(text).map_err(|e| LearnerError::Parse {
            origin: origin.to_owned(),
            message: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads and parses the TOML file `path` (errors name it).
    pub fn load(path: &Path) -> Result<Self, LearnerError> {
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Range checks of every section.
    pub fn validate(&self) -> Result<(), LearnerError> {
        self.agent.validate()?;
        self.env.validate("env").map_err(|e| LearnerError::Config {
            field: "env".into(),
            message: e.to_string(),
        })?;
        let t = &self.train;
        let bad = |field: &str, message: &str| {
            Err(LearnerError::Config {
                field: format!("train.{field}"),
                message: message.into(),
            })
        };
        if t.num_envs == 0 || t.num_envs > 4096 {
            return bad("num_envs", "must be in 1..=4096");
        }
        if !(t.updates_per_step.is_finite() && t.updates_per_step >= 0.0) {
            return bad("updates_per_step", "must be >= 0");
        }
        if !(t.max_minutes.is_finite() && t.max_minutes >= 0.0) {
            return bad("max_minutes", "must be >= 0");
        }
        if t.replay_capacity < self.agent.batch_size {
            return bad("replay_capacity", "must be at least agent.batch_size");
        }
        if t.eval_every > 0 && t.eval_episodes == 0 {
            return bad("eval_episodes", "must be positive when eval_every > 0");
        }
        if t.log_every == 0 {
            return bad("log_every", "must be positive");
        }
        let d = &self.distributed;
        let bad = |field: &str, message: &str| {
            Err(LearnerError::Config {
                field: format!("distributed.{field}"),
                message: message.into(),
            })
        };
        if d.actors == 0 || d.actors > 256 {
            return bad("actors", "must be in 1..=256");
        }
        if d.envs_per_actor == 0 || d.envs_per_actor > 4096 {
            return bad("envs_per_actor", "must be in 1..=4096");
        }
        if d.batch_transitions == 0 || d.batch_transitions > 100_000 {
            return bad("batch_transitions", "must be in 1..=100000");
        }
        if d.publish_every == 0 {
            return bad("publish_every", "must be positive");
        }
        if d.prefetch == 0 || d.prefetch > 64 {
            return bad("prefetch", "must be in 1..=64");
        }
        if !(d.replay_checkpoint_every_s.is_finite() && d.replay_checkpoint_every_s >= 0.0) {
            return bad("replay_checkpoint_every_s", "must be >= 0");
        }
        if !(d.learner_checkpoint_every_s.is_finite() && d.learner_checkpoint_every_s >= 0.0) {
            return bad("learner_checkpoint_every_s", "must be >= 0");
        }
        if !(d.restart_stable_s.is_finite() && d.restart_stable_s >= 0.0) {
            return bad("restart_stable_s", "must be >= 0");
        }
        Ok(())
    }

    /// The observation layout this config produces.
    pub fn layout(&self) -> ObsLayout {
        ObsLayout {
            sectors: self.env.lidar.sectors,
            range_max: f64::from(self.env.lidar.range_max),
            v_max: f64::from(self.env.robot.v_max),
            v_min: f64::from(self.env.robot.v_min),
            omega_max: f64::from(self.env.robot.omega_max),
            dt: f64::from(self.env.episode.dt),
            history: self.env.observation.history,
        }
    }
}

/// Counters and generator positions saved in `trainer.json`.
#[derive(Debug, Clone, Serialize, Deserialize, Default)]
struct TrainerState {
    env_steps: u64,
    episodes: u64,
    update_budget: f64,
    wall_seconds: f64,
    sittings: u32,
    rng_seed: [u8; 32],
    rng_stream: u64,
    rng_word_pos: String,
    recent: Vec<EpisodeStat>,
    last_eval: Vec<(String, f64)>,
}

/// One finished training episode.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
struct EpisodeStat {
    outcome: Outcome,
    ret: f32,
    len: u32,
    terms: [f32; acrnav_sim::RewardTerms::COUNT],
}

pub use crate::rollout::TERM_NAMES;

/// What the loop reports to its caller for a progress display.
#[derive(Debug, Clone, Default)]
pub struct Progress {
    /// Env steps so far.
    pub env_steps: u64,
    /// Target env steps.
    pub total_env_steps: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Updates applied.
    pub updates: u64,
    /// Success rate over the last 100 training episodes.
    pub success_rate: f64,
    /// Env steps per second over the last log interval.
    pub env_steps_per_s: f64,
    /// Updates per second over the last log interval.
    pub updates_per_s: f64,
    /// Latest evaluation success rates by scenario.
    pub last_eval: Vec<(String, f64)>,
    /// Training wall-clock seconds (all sittings).
    pub wall_seconds: f64,
}

type StatFn = dyn Fn(&UpdateStats) -> Option<f64>;

/// A running training job.
pub struct Trainer {
    cfg: TrainConfig,
    dir: PathBuf,
    agent: Agent,
    replay: ReplayBuffer,
    rollout: Rollout,
    rng: ChaCha8Rng,
    state: TrainerState,
    recent: VecDeque<EpisodeStat>,
    batch: Batch,
    window_stats: Vec<UpdateStats>,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("dir", &self.dir)
            .field("env_steps", &self.state.env_steps)
            .finish_non_exhaustive()
    }
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> LearnerError + '_ {
    move |source| LearnerError::Io {
        path: path.display().to_string(),
        source,
    }
}

fn load_scenario(name: &str) -> Result<Arc<Scenario>, LearnerError> {
    Scenario::load(name)
        .map(Arc::new)
        .map_err(|e| LearnerError::Config {
            field: "scenario".into(),
            message: e.to_string(),
        })
}

fn rng_parts(rng: &ChaCha8Rng) -> ([u8; 32], u64, String) {
    (
        rng.get_seed(),
        rng.get_stream(),
        rng.get_word_pos().to_string(),
    )
}

impl Trainer {
    /// A new run in `dir` (created; must not already hold a run).
    pub fn create(cfg: TrainConfig, dir: &Path) -> Result<Self, LearnerError> {
        cfg.validate()?;
        if dir.join("config.toml").exists() {
            return Err(LearnerError::Config {
                field: "run directory".into(),
                message: format!(
                    "{} already holds a run; pass --resume to continue it or choose another --out",
                    dir.display()
                ),
            });
        }
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let text = toml::to_string_pretty(&cfg).expect("config serialises");
        std::fs::write(dir.join("config.toml"), text).map_err(io_err(dir))?;
        let agent = Agent::new(cfg.algo, cfg.agent.clone(), cfg.layout(), cfg.seed)?;
        let replay = ReplayBuffer::new(cfg.train.replay_capacity, cfg.layout().obs_dim(), ACT_DIM)?;
        Self::assemble(
            cfg,
            dir,
            agent,
            replay,
            TrainerState::default(),
            ChaCha8Rng::seed_from_u64(cfg_seed(0)),
        )
    }

    /// Continues the run in `dir` from its checkpoint.
    pub fn resume(dir: &Path) -> Result<Self, LearnerError> {
        let cfg = TrainConfig::load(&dir.join("config.toml"))?;
        let ck = checkpoint_dir(dir);
        let ck = ck.newest()?.ok_or_else(|| LearnerError::Checkpoint {
            path: ck.path().display().to_string(),
            message: "no checkpoint to resume from".into(),
        })?;
        let agent = Agent::load(&ck)?;
        let state_path = ck.join(TRAINER_STATE);
        let text = std::fs::read_to_string(&state_path).map_err(io_err(&state_path))?;
        let state: TrainerState =
            serde_json::from_str(&text).map_err(|e| LearnerError::Checkpoint {
                path: state_path.display().to_string(),
                message: e.to_string(),
            })?;
        let replay_path = ck.join("replay.bin");
        let replay = if replay_path.exists() {
            ReplayBuffer::load(&replay_path).map_err(|e| LearnerError::Checkpoint {
                path: replay_path.display().to_string(),
                message: e.to_string(),
            })?
        } else {
            ReplayBuffer::new(cfg.train.replay_capacity, cfg.layout().obs_dim(), ACT_DIM)?
        };
        let word_pos: u128 = state.rng_word_pos.parse().unwrap_or(0);
        let mut rng = ChaCha8Rng::from_seed(state.rng_seed);
        rng.set_stream(state.rng_stream);
        rng.set_word_pos(word_pos);
        Self::assemble(cfg, dir, agent, replay, state, rng)
    }

    fn assemble(
        cfg: TrainConfig,
        dir: &Path,
        agent: Agent,
        replay: ReplayBuffer,
        mut state: TrainerState,
        rng: ChaCha8Rng,
    ) -> Result<Self, LearnerError> {
        let rng = if state.sittings == 0 {
            ChaCha8Rng::seed_from_u64(cfg_seed(cfg.seed))
        } else {
            rng
        };
        state.sittings += 1;
        let scenario = load_scenario(&cfg.scenario)?;
        let rollout = Rollout::new(
            scenario,
            Arc::new(cfg.env.clone()),
            cfg.train.num_envs,
            sitting_seed(cfg.seed, state.sittings),
        )?
        .with_returns(cfg.agent.returns());
        let recent = state.recent.iter().copied().collect();
        let mut agent = agent;
        agent.set_env_config(cfg.env.clone());
        Ok(Self {
            batch: Batch::new(cfg.agent.batch_size, cfg.layout().obs_dim(), ACT_DIM),
            dir: dir.to_owned(),
            agent,
            replay,
            rollout,
            rng,
            state,
            recent,
            window_stats: Vec::new(),
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &TrainConfig {
        &self.cfg
    }

    /// The agent.
    pub fn agent(&self) -> &Agent {
        &self.agent
    }

    /// The replay buffer.
    pub fn replay(&self) -> &ReplayBuffer {
        &self.replay
    }

    /// Env steps so far.
    pub fn env_steps(&self) -> u64 {
        self.state.env_steps
    }

    fn write_metrics(&self, value: &serde_json::Value) -> Result<(), LearnerError> {
        let path = self.dir.join("metrics.jsonl");
        let mut f = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io_err(&path))?;
        writeln!(f, "{value}").map_err(io_err(&path))
    }

    /// Whether the step budget (`train.total_env_steps`) or the time budget (`train.max_minutes`,
    /// when positive) is spent: where [`run`](Self::run) stops by itself.
    pub fn budget_spent(&self) -> bool {
        let out_of_time = self.cfg.train.max_minutes > 0.0
            && self.state.wall_seconds >= self.cfg.train.max_minutes * 60.0;
        self.state.env_steps >= self.cfg.train.total_env_steps || out_of_time
    }

    /// Runs until the step or time budget is spent, or `stop()` returns true; checkpoints at the
    /// end. `progress` is called at every log interval.
    pub fn run(
        &mut self,
        stop: &dyn Fn() -> bool,
        progress: &mut dyn FnMut(&Progress),
    ) -> Result<(), LearnerError> {
        let n = self.cfg.train.num_envs;
        let started = Instant::now();
        let wall_before = self.state.wall_seconds;
        let mut next_log =
            (self.state.env_steps / self.cfg.train.log_every + 1) * self.cfg.train.log_every;
        let every = |k: u64, x: u64| k.checked_div(x).map_or(u64::MAX, |q| (q + 1) * x);
        let mut next_eval = every(self.state.env_steps, self.cfg.train.eval_every);
        let mut next_ck = every(self.state.env_steps, self.cfg.train.checkpoint_every);
        let (mut log_t, mut log_steps, mut log_updates) =
            (Instant::now(), self.state.env_steps, self.agent.updates());
        loop {
            self.state.wall_seconds = wall_before + started.elapsed().as_secs_f64();
            if self.budget_spent() || stop() {
                break;
            }
            let agent = &self.agent;
            let mut policy = |o: &[f32], eps: Option<&[f32]>| agent.act_with_noise(o, eps);
            let acting = if self.state.env_steps < self.cfg.train.warmup_steps {
                Acting::Random
            } else {
                Acting::Exploring(&mut policy)
            };
            for end in self.rollout.step(acting)? {
                self.state.episodes += 1;
                self.recent.push_back(EpisodeStat {
                    outcome: end.outcome,
                    ret: end.episode_return,
                    len: end.length,
                    terms: end.terms,
                });
                if self.recent.len() > 100 {
                    self.recent.pop_front();
                }
            }
            let completed = self.rollout.transitions();
            if !completed.is_empty() {
                self.replay.push_batch(completed)?;
            }
            self.state.env_steps += n as u64;

            if self.state.env_steps >= self.cfg.train.warmup_steps
                && self.replay.len() >= self.cfg.agent.batch_size
            {
                self.state.update_budget += n as f64 * self.cfg.train.updates_per_step;
                while self.state.update_budget >= 1.0 {
                    self.state.update_budget -= 1.0;
                    let stats = self.update_once()?;
                    self.window_stats.push(stats);
                }
            }

            if self.state.env_steps >= next_eval {
                next_eval = every(self.state.env_steps, self.cfg.train.eval_every);
                self.evaluate_now()?;
            }
            if self.state.env_steps >= next_log {
                next_log = every(self.state.env_steps, self.cfg.train.log_every);
                let dt = log_t.elapsed().as_secs_f64().max(1e-9);
                let sps = (self.state.env_steps - log_steps) as f64 / dt;
                let ups = (self.agent.updates() - log_updates) as f64 / dt;
                (log_t, log_steps, log_updates) =
                    (Instant::now(), self.state.env_steps, self.agent.updates());
                self.log_train(sps, ups)?;
                progress(&self.progress(sps, ups));
            }
            if self.state.env_steps >= next_ck {
                next_ck = every(self.state.env_steps, self.cfg.train.checkpoint_every);
                self.checkpoint()?;
            }
        }
        self.state.wall_seconds = wall_before + started.elapsed().as_secs_f64();
        self.checkpoint()?;
        progress(&self.progress(0.0, 0.0));
        Ok(())
    }

    /// One gradient update from a uniformly sampled batch.
    pub fn update_once(&mut self) -> Result<UpdateStats, LearnerError> {
        self.replay.sample_into(&mut self.batch, &mut self.rng)?;
        let b = &self.batch;
        let tb = TensorBatch::from_slices(
            &b.obs,
            &b.actions,
            &b.rewards,
            &b.next_obs,
            &b.terminated,
            b.obs_dim,
        )?;
        Ok(self.agent.update(&tb))
    }

    fn progress(&self, sps: f64, ups: f64) -> Progress {
        let n = self.recent.len().max(1) as f64;
        Progress {
            env_steps: self.state.env_steps,
            total_env_steps: self.cfg.train.total_env_steps,
            episodes: self.state.episodes,
            updates: self.agent.updates(),
            success_rate: self
                .recent
                .iter()
                .filter(|e| e.outcome == Outcome::Success)
                .count() as f64
                / n,
            env_steps_per_s: sps,
            updates_per_s: ups,
            last_eval: self.state.last_eval.clone(),
            wall_seconds: self.state.wall_seconds,
        }
    }

    fn log_train(&mut self, sps: f64, ups: f64) -> Result<(), LearnerError> {
        let n = self.recent.len().max(1) as f64;
        let rate = |o: Outcome| self.recent.iter().filter(|e| e.outcome == o).count() as f64 / n;
        let mut line = serde_json::json!({
            "kind": "train",
            "env_steps": self.state.env_steps,
            "episodes": self.state.episodes,
            "updates": self.agent.updates(),
            "wall_s": self.state.wall_seconds,
            "env_steps_per_s": sps,
            "updates_per_s": ups,
            "success_rate": rate(Outcome::Success),
            "collision_rate": rate(Outcome::Collision),
            "timeout_rate": rate(Outcome::Timeout),
            "mean_return": self.recent.iter().map(|e| f64::from(e.ret)).sum::<f64>() / n,
            "mean_length": self.recent.iter().map(|e| f64::from(e.len)).sum::<f64>() / n,
            "replay_len": self.replay.len(),
        });
        let obj = line.as_object_mut().expect("object");
        for (k, name) in TERM_NAMES.iter().enumerate() {
            let mean = self
                .recent
                .iter()
                .map(|e| f64::from(e.terms[k]))
                .sum::<f64>()
                / n;
            obj.insert((*name).to_owned(), serde_json::json!(mean));
        }
        let stats = std::mem::take(&mut self.window_stats);
        let mean_of = |f: &dyn Fn(&UpdateStats) -> Option<f64>| {
            let v: Vec<f64> = stats.iter().filter_map(f).collect();
            if v.is_empty() {
                None
            } else {
                Some(v.iter().sum::<f64>() / v.len() as f64)
            }
        };
        let fields: [(&str, &StatFn); 15] = [
            ("critic_loss", &|s| Some(s.critic_loss)),
            ("q_mean", &|s| Some(s.q_mean)),
            ("target_mean", &|s| Some(s.target_mean)),
            ("actor_loss", &|s| s.actor_loss),
            ("actor_q_loss", &|s| s.actor_q_loss),
            ("acr_smooth", &|s| s.acr_smooth),
            ("acr_obstacle", &|s| s.acr_obstacle),
            ("acr_boundary", &|s| s.acr_boundary),
            ("alpha", &|s| s.alpha),
            ("entropy", &|s| s.entropy),
            ("grad_q", &|s| s.grad_q),
            ("grad_acr", &|s| s.grad_acr),
            ("grad_smooth", &|s| s.grad_smooth),
            ("grad_obstacle", &|s| s.grad_obstacle),
            ("grad_boundary", &|s| s.grad_boundary),
        ];
        for (name, f) in fields {
            if let Some(v) = mean_of(f) {
                obj.insert(name.to_owned(), serde_json::json!(v));
            }
        }
        self.write_metrics(&line)
    }

    /// Evaluates the current deterministic policy on the configured scenarios and logs it.
    pub fn evaluate_now(&mut self) -> Result<Vec<(String, EvalSummary)>, LearnerError> {
        let mut out = Vec::new();
        let scenarios = self.cfg.train.eval_scenarios.clone();
        for (k, name) in scenarios.iter().enumerate() {
            let scenario = load_scenario(name)?;
            let seed = 0xE7A1_0000 + k as u64;
            let agent = &mut self.agent;
            let records = evaluate(
                scenario,
                Arc::new(self.cfg.env.clone()),
                self.cfg.train.eval_episodes,
                seed,
                false,
                &mut |o| agent.act(o, false),
            )?;
            let s = EvalSummary::of(&records);
            let mut line = serde_json::to_value(&s).expect("summary serialises");
            let obj = line.as_object_mut().expect("object");
            obj.insert("kind".into(), "eval".into());
            obj.insert("scenario".into(), name.clone().into());
            obj.insert("env_steps".into(), self.state.env_steps.into());
            obj.insert("wall_s".into(), self.state.wall_seconds.into());
            self.write_metrics(&line)?;
            out.push((name.clone(), s));
        }
        self.state.last_eval = out
            .iter()
            .map(|(n, s)| (n.clone(), s.success_rate))
            .collect();
        Ok(out)
    }

    /// Writes the checkpoint (one set, swapped in durably: [`fsio::CheckpointDir`]) and the
    /// policy file.
    pub fn checkpoint(&mut self) -> Result<(), LearnerError> {
        let (rng_seed, rng_stream, rng_word_pos) = rng_parts(&self.rng);
        self.state.rng_seed = rng_seed;
        self.state.rng_stream = rng_stream;
        self.state.rng_word_pos = rng_word_pos;
        self.state.recent = self.recent.iter().copied().collect();
        let json = serde_json::to_string_pretty(&self.state).expect("state serialises");
        let (agent, replay) = (&self.agent, &self.replay);
        let with_replay = self.cfg.train.checkpoint_replay;
        checkpoint_dir(&self.dir).write(
            |ck: &Path| -> Result<(), LearnerError> {
                agent.save(ck)?;
                if with_replay {
                    let path = ck.join("replay.bin");
                    replay.save(&path).map_err(|e| LearnerError::Checkpoint {
                        path: path.display().to_string(),
                        message: e.to_string(),
                    })?;
                }
                // The marker, last.
                Ok(fsio::write_atomic(
                    &ck.join(TRAINER_STATE),
                    json.as_bytes(),
                )?)
            },
            &mut fsio::no_failpoint,
        )?;
        self.agent
            .export_policy(&self.dir.join("policy.safetensors"))
    }
}

/// The file that completes a checkpoint set of `acrnav train` (written last).
const TRAINER_STATE: &str = "trainer.json";

/// `<run>/checkpoint/`, a set marked complete by [`TRAINER_STATE`].
/// The seed of sitting `sitting` (1 for a new run, +1 per resume) of a run seeded `seed`: its
/// environments and its rollout's action and noise generator ([`Rollout::new`]). Each sitting
/// gets its own, so a resumed run does not replay episodes.
pub fn sitting_seed(seed: u64, sitting: u32) -> u64 {
    seed.wrapping_mul(1_000_003)
        .wrapping_add(u64::from(sitting))
}

fn checkpoint_dir(run: &Path) -> fsio::CheckpointDir {
    fsio::CheckpointDir::new(run.join("checkpoint"), TRAINER_STATE)
}

fn cfg_seed(seed: u64) -> u64 {
    seed ^ 0x7EA1_2B3C_4D5E_6F70
}
