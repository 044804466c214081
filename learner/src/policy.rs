//! The inference policy file: the actor's weights in safetensors, with the algorithm, hidden
//! widths, observation layout and (since the observation became configurable) the simulator
//! settings it was trained with in the file's metadata, so one file is all `eval` or an actor
//! needs. Files without the `env` entry were trained with the default settings.

use std::collections::HashMap;
use std::path::Path;

use safetensors::tensor::{Dtype, TensorView};
use tch::Tensor;

use acrnav_sim::{ACT_DIM, EnvConfig};

use crate::acr::ObsLayout;
use crate::config::Algo;
use crate::error::LearnerError;
use crate::net::{Actor, GaussianActor};

const FORMAT: &str = "acrnav-policy-1";

/// Writes the actor parameters and metadata to `path` (through a temporary file and a rename).
pub fn write_policy(
    path: &Path,
    algo: Algo,
    hidden: &[i64],
    layout: &ObsLayout,
    env: Option<&EnvConfig>,
    params: &[(String, Tensor)],
) -> Result<(), LearnerError> {
    let bytes = encode_policy(algo, hidden, layout, env, params)
        .map_err(|message| ck_named(&path.display().to_string(), message))?;
    Ok(crate::fsio::write_atomic(path, &bytes)?)
}

/// The bytes of a policy file (what [`write_policy`] writes and what the learner service sends
/// to actors).
pub fn encode_policy(
    algo: Algo,
    hidden: &[i64],
    layout: &ObsLayout,
    env: Option<&EnvConfig>,
    params: &[(String, Tensor)],
) -> Result<Vec<u8>, String> {
    let mut buffers: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::with_capacity(params.len());
    for (name, t) in params {
        let t = t.detach().contiguous();
        let shape: Vec<usize> = t.size().iter().map(|&d| d as usize).collect();
        let values: Vec<f32> =
            Vec::try_from(t.flatten(0, -1)).map_err(|e: tch::TchError| e.to_string())?;
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        buffers.push((name.clone(), shape, bytes));
    }
    let views: Vec<(String, TensorView<'_>)> = buffers
        .iter()
        .map(|(n, s, b)| {
            TensorView::new(Dtype::F32, s.clone(), b)
                .map(|v| (n.clone(), v))
                .map_err(|e| e.to_string())
        })
        .collect::<Result<_, String>>()?;
    let mut meta: HashMap<String, String> = [
        ("format".to_owned(), FORMAT.to_owned()),
        ("algo".to_owned(), algo.name().to_owned()),
        (
            "hidden".to_owned(),
            serde_json::to_string(hidden).expect("ints serialise"),
        ),
        (
            "layout".to_owned(),
            serde_json::to_string(layout).expect("layout serialises"),
        ),
    ]
    .into_iter()
    .collect();
    if let Some(env) = env {
        meta.insert(
            "env".to_owned(),
            serde_json::to_string(env).expect("env config serialises"),
        );
    }
    safetensors::tensor::serialize(views, &Some(meta)).map_err(|e| e.to_string())
}

fn ck_named(source: &str, message: String) -> LearnerError {
    LearnerError::Checkpoint {
        path: source.to_owned(),
        message,
    }
}

#[derive(Debug)]
enum Net {
    Deterministic(Actor),
    Gaussian(GaussianActor),
}

/// A loaded policy for inference: deterministic actions, no gradients.
#[derive(Debug)]
pub struct PolicyNet {
    algo: Algo,
    layout: ObsLayout,
    env: Option<EnvConfig>,
    hidden: Vec<i64>,
    net: Net,
}

impl PolicyNet {
    /// Loads a policy file; errors name the file and what is wrong with it.
    pub fn load(path: &Path) -> Result<Self, LearnerError> {
        let bytes = std::fs::read(path).map_err(|source| LearnerError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_bytes(&bytes, &path.display().to_string())
    }

    /// Parses the bytes of a policy file; `source` (a path, or e.g. `policy v12 from learner`)
    /// names it in errors.
    pub fn from_bytes(bytes: &[u8], source: &str) -> Result<Self, LearnerError> {
        let err = |m: String| ck_named(source, m);
        let st = safetensors::SafeTensors::deserialize(bytes)
            .map_err(|e| err(format!("not a safetensors file: {e}")))?;
        let (_, meta) = safetensors::SafeTensors::read_metadata(bytes)
            .map_err(|e| err(format!("not a safetensors file: {e}")))?;
        let meta = meta
            .metadata()
            .clone()
            .ok_or_else(|| err("no metadata: not an acrnav policy file".into()))?;
        let field = |k: &str| {
            meta.get(k)
                .ok_or_else(|| err(format!("metadata lacks `{k}`")))
        };
        if field("format")? != FORMAT {
            return Err(err(format!(
                "format `{}`, expected `{FORMAT}`",
                field("format")?
            )));
        }
        let algo: Algo = field("algo")?.parse().map_err(err)?;
        let hidden: Vec<i64> =
            serde_json::from_str(field("hidden")?).map_err(|e| err(format!("hidden: {e}")))?;
        let layout: ObsLayout =
            serde_json::from_str(field("layout")?).map_err(|e| err(format!("layout: {e}")))?;
        let env: Option<EnvConfig> = match meta.get("env") {
            None => None,
            Some(text) => {
                let env: EnvConfig =
                    serde_json::from_str(text).map_err(|e| err(format!("env: {e}")))?;
                env.validate(source).map_err(|e| err(format!("env: {e}")))?;
                Some(env)
            }
        };
        let mut policy = Self::new(algo, &hidden, layout);
        policy.env = env;
        let mut tensors: Vec<(String, Tensor)> = Vec::new();
        for (name, view) in st.tensors() {
            if view.dtype() != Dtype::F32 {
                return Err(err(format!(
                    "tensor `{name}` is {:?}, expected F32",
                    view.dtype()
                )));
            }
            let values: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            let shape: Vec<i64> = view.shape().iter().map(|&d| d as i64).collect();
            tensors.push((name, Tensor::from_slice(&values).view(shape.as_slice())));
        }
        policy
            .set_parameters(&tensors)
            .map_err(|e| err(e.to_string()))?;
        Ok(policy)
    }

    /// An untrained policy of the given shape (weights to be filled by [`PolicyNet::set_parameters`]).
    pub fn new(algo: Algo, hidden: &[i64], layout: ObsLayout) -> Self {
        let (d, a) = (layout.obs_dim() as i64, ACT_DIM as i64);
        let net = if algo == Algo::Sac {
            Net::Gaussian(GaussianActor::new(d, hidden, a))
        } else {
            Net::Deterministic(Actor::new(d, hidden, a))
        };
        Self {
            algo,
            layout,
            env: None,
            hidden: hidden.to_vec(),
            net,
        }
    }

    /// Copies named parameters in (`pi.l0.weight`, ..., as produced by `Agent::actor_parameters`).
    pub fn set_parameters(&self, params: &[(String, Tensor)]) -> Result<(), LearnerError> {
        let src: HashMap<&str, &Tensor> = params.iter().map(|(n, t)| (n.as_str(), t)).collect();
        let mlp = match &self.net {
            Net::Deterministic(a) => &a.mlp,
            Net::Gaussian(a) => &a.mlp,
        };
        mlp.load_named(&|name| {
            src.get(format!("pi.{name}").as_str())
                .map(|t| t.shallow_clone())
        })
        .map_err(LearnerError::Input)
    }

    /// The algorithm that trained it.
    pub fn algo(&self) -> Algo {
        self.algo
    }

    /// Its observation layout.
    pub fn layout(&self) -> &ObsLayout {
        &self.layout
    }

    /// The simulator settings it was trained with, if the file carries them.
    pub fn env_config(&self) -> Option<&EnvConfig> {
        self.env.as_ref()
    }

    /// The simulator settings to run it with: those it carries, or the defaults for a file
    /// written before policies carried them.
    pub fn trained_env_config(&self) -> EnvConfig {
        self.env.clone().unwrap_or_default()
    }

    /// Checks that `env` produces the observation this policy reads; the error names what differs.
    pub fn check_env(&self, env: &EnvConfig) -> Result<(), LearnerError> {
        let own = self.trained_env_config();
        let mismatch = |what: &str, theirs: String, ours: String| {
            Err(LearnerError::Config {
                field: what.to_owned(),
                message: format!(
                    "the policy was trained with {ours}, the given simulator config has {theirs}: its observations would mean something else"
                ),
            })
        };
        if env.observation != own.observation {
            return mismatch(
                "env.observation",
                format!("{:?}", env.observation),
                format!("{:?}", own.observation),
            );
        }
        if env.lidar.sectors != own.lidar.sectors || env.lidar.range_max != own.lidar.range_max {
            return mismatch(
                "env.lidar",
                format!("{} sectors to {} m", env.lidar.sectors, env.lidar.range_max),
                format!("{} sectors to {} m", own.lidar.sectors, own.lidar.range_max),
            );
        }
        let limits = |r: &acrnav_sim::RobotConfig| {
            format!(
                "v_min {} v_max {} omega_max {}",
                r.v_min, r.v_max, r.omega_max
            )
        };
        if env.robot.v_max != own.robot.v_max
            || env.robot.v_min != own.robot.v_min
            || env.robot.omega_max != own.robot.omega_max
        {
            return mismatch("env.robot", limits(&env.robot), limits(&own.robot));
        }
        Ok(())
    }

    /// Hidden widths.
    pub fn hidden(&self) -> &[i64] {
        &self.hidden
    }

    /// Deterministic actions in [-1, 1] for `n` row-major observations.
    pub fn act(&self, obs: &[f32]) -> Result<Vec<f32>, LearnerError> {
        self.act_with(obs, None)
    }

    /// Exploring actions, as the in-process trainer takes them: the deterministic action plus
    /// Gaussian noise of `noise_std` (clamped to [-1, 1]) for DDPG/TD3/ACR-TD3, a sample of the
    /// squashed Gaussian policy for SAC. `eps` is standard normal noise, two values per row.
    pub fn act_exploring(
        &self,
        obs: &[f32],
        eps: &[f32],
        noise_std: f32,
    ) -> Result<Vec<f32>, LearnerError> {
        self.act_with(obs, Some((eps, noise_std)))
    }

    fn act_with(
        &self,
        obs: &[f32],
        noise: Option<(&[f32], f32)>,
    ) -> Result<Vec<f32>, LearnerError> {
        let actor = match &self.net {
            Net::Deterministic(a) => ActorRef::Deterministic(a),
            Net::Gaussian(a) => ActorRef::Gaussian(a),
        };
        act(actor, &self.layout, obs, noise)
    }
}

/// An actor network, borrowed: the agent's live actor or a loaded policy's. [`act`] is the one
/// place either of them acts.
#[derive(Debug, Clone, Copy)]
pub(crate) enum ActorRef<'a> {
    /// DDPG, TD3, ACR-TD3.
    Deterministic(&'a Actor),
    /// SAC.
    Gaussian(&'a GaussianActor),
}

/// Actions in [-1, 1] for row-major `obs` (checked: a whole number of rows, all finite). With
/// `noise = Some((eps, std))` (`eps` standard normal, [`ACT_DIM`] values per row) the exploring
/// action: the deterministic action plus `std * eps`, clamped, for the deterministic actors; the
/// reparameterised sample `tanh(mean + sigma * eps)` for SAC (`std` unused). Without noise, the
/// deterministic action or SAC's mode.
pub(crate) fn act(
    actor: ActorRef<'_>,
    layout: &ObsLayout,
    obs: &[f32],
    noise: Option<(&[f32], f32)>,
) -> Result<Vec<f32>, LearnerError> {
    let d = layout.obs_dim();
    if obs.is_empty() || !obs.len().is_multiple_of(d) {
        return Err(LearnerError::Input(format!(
            "observation length {} is not a multiple of {d}",
            obs.len()
        )));
    }
    if let Some(i) = obs.iter().position(|v| !v.is_finite()) {
        return Err(LearnerError::Input(format!(
            "observation value {i} is not finite"
        )));
    }
    let n = obs.len() / d;
    if let Some((eps, _)) = noise
        && eps.len() != n * ACT_DIM
    {
        return Err(LearnerError::Input(format!(
            "{} noise values for {n} observations ({ACT_DIM} per row)",
            eps.len()
        )));
    }
    // Acting computes in fp32 whatever the learner's `agent.matmul`, so the agent's live actor
    // and a loaded policy take the same action (views share the parameters, nothing is copied).
    let (det, gauss);
    let actor = match actor {
        ActorRef::Deterministic(a) => {
            det = a.fp32_view();
            ActorRef::Deterministic(&det)
        }
        ActorRef::Gaussian(a) => {
            gauss = a.fp32_view();
            ActorRef::Gaussian(&gauss)
        }
    };
    let x = Tensor::from_slice(obs).view([n as i64, d as i64]);
    let eps = noise.map(|(e, std)| (Tensor::from_slice(e).view([n as i64, ACT_DIM as i64]), std));
    let a = tch::no_grad(|| match (actor, eps) {
        (ActorRef::Deterministic(actor), None) => actor.forward(&x),
        (ActorRef::Deterministic(actor), Some((e, std))) => {
            (actor.forward(&x) + e * f64::from(std)).clamp(-1.0, 1.0)
        }
        (ActorRef::Gaussian(actor), None) => actor.mode(&x),
        (ActorRef::Gaussian(actor), Some((e, _))) => actor.sample(&x, &e).0,
    });
    Ok(Vec::<f32>::try_from(a.flatten(0, -1))?)
}
