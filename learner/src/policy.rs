//! The inference policy file: the actor's weights in safetensors, with the algorithm, hidden
//! widths and observation layout in the file's metadata, so one file is all `eval` or an actor needs.

use std::collections::HashMap;
use std::path::Path;

use safetensors::tensor::{Dtype, TensorView};
use tch::Tensor;

use crate::acr::ObsLayout;
use crate::agent::ACT_DIM;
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
    params: &[(String, Tensor)],
) -> Result<(), LearnerError> {
    let mut buffers: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::with_capacity(params.len());
    for (name, t) in params {
        let t = t.detach().contiguous();
        let shape: Vec<usize> = t.size().iter().map(|&d| d as usize).collect();
        let values: Vec<f32> = Vec::try_from(t.flatten(0, -1))?;
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        buffers.push((name.clone(), shape, bytes));
    }
    let views: Vec<(String, TensorView<'_>)> = buffers
        .iter()
        .map(|(n, s, b)| {
            Ok((
                n.clone(),
                TensorView::new(Dtype::F32, s.clone(), b).map_err(|e| ck(path, e.to_string()))?,
            ))
        })
        .collect::<Result<_, LearnerError>>()?;
    let meta: HashMap<String, String> = [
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
    let bytes =
        safetensors::tensor::serialize(views, &Some(meta)).map_err(|e| ck(path, e.to_string()))?;
    crate::agent::write_atomic(path, &bytes)
}

fn ck(path: &Path, message: String) -> LearnerError {
    LearnerError::Checkpoint {
        path: path.display().to_string(),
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
        let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes)
            .map_err(|e| ck(path, format!("not a safetensors file: {e}")))?;
        let meta = meta
            .metadata()
            .clone()
            .ok_or_else(|| ck(path, "no metadata: not an acrnav policy file".into()))?;
        let field = |k: &str| {
            meta.get(k)
                .ok_or_else(|| ck(path, format!("metadata lacks `{k}`")))
        };
        if field("format")? != FORMAT {
            return Err(ck(
                path,
                format!("format `{}`, expected `{FORMAT}`", field("format")?),
            ));
        }
        let algo: Algo = field("algo")?.parse().map_err(|e: String| ck(path, e))?;
        let hidden: Vec<i64> =
            serde_json::from_str(field("hidden")?).map_err(|e| ck(path, format!("hidden: {e}")))?;
        let layout: ObsLayout =
            serde_json::from_str(field("layout")?).map_err(|e| ck(path, format!("layout: {e}")))?;
        let policy = Self::new(algo, &hidden, layout);
        let tensors: Vec<(String, Tensor)> =
            Tensor::read_safetensors(path).map_err(|e| ck(path, e.to_string()))?;
        policy
            .set_parameters(&tensors)
            .map_err(|e| ck(path, e.to_string()))?;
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

    /// Hidden widths.
    pub fn hidden(&self) -> &[i64] {
        &self.hidden
    }

    /// Deterministic actions in [-1, 1] for `n` row-major observations.
    pub fn act(&self, obs: &[f32]) -> Result<Vec<f32>, LearnerError> {
        let d = self.layout.obs_dim();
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
        let x = Tensor::from_slice(obs).view([(obs.len() / d) as i64, d as i64]);
        let a = tch::no_grad(|| match &self.net {
            Net::Deterministic(actor) => actor.forward(&x),
            Net::Gaussian(actor) => actor.mode(&x),
        });
        Ok(Vec::<f32>::try_from(a.flatten(0, -1))?)
    }
}
