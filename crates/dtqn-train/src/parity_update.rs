//! Update parity with the reference agents: a case of `../shared/golden-updates` (the reference's
//! own `train()` run three times on fixed batches) is replayed with the trainer's update
//! (the route it takes, [`UpdateRoute::gradients`], its optimizer and update settings from [`trainer::optimizer`] and
//! [`trainer::update_config`]) on both update paths, and every recorded output is compared.
//!
//! What is compared, and with which tolerance (the constants below; docs/REPRODUCTION.md,
//! "Update parity", says why):
//!
//! * each step's loss, gradient norm and Q/target statistics, relative to `max(1, |ref|)`
//!   ([`STAT_REL_STEP1`], [`STAT_REL_LATER`]);
//! * the step-1 gradients after the clip, per tensor: relative L2 error ([`GRAD_REL_L2`]) and
//!   largest difference relative to the tensor's largest gradient ([`GRAD_MAX_REL`]);
//! * the parameter changes `θ_N − θ_0` after steps 1 and 3, per tensor: relative L2 error over
//!   the elements whose step-1 gradient is above the noise floor ([`CHANGE_REL_L2_STEP1`],
//!   [`CHANGE_REL_L2_LATER`], [`NOISE_FLOOR`], [`SIGN_MARGIN`]) — Adam's first step moves every
//!   element with a non-negligible gradient by about `lr`, so an error in the update rule shows
//!   in the changes long before it shows in the parameters;
//! * the parameters after steps 1 and 3, per element: Adam's bound ([`ADAM_BOUND`]).
//!
//! A section's line reports its worst tensor (largest difference relative to its tolerance).

use crate::config::TrainConfig;
use crate::networks::CatalogueNetwork;
use crate::networks::{WithNetwork, with_network};
use crate::parity::{CaseNetwork, ParityLine};
use crate::trainer;
use crate::update_route::UpdateRoute;
use anyhow::{Context, bail};
use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor};
use dtqn_model::QNetworkConfig;
use dtqn_model::torch::{FromTorch, StateDict};
use dtqn_model::update::{UpdateConfig, apply_gradients, gradient_values};
use dtqn_replay::SequenceBatch;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// One batch as the reference agent turns its replay sample into tensors.
#[derive(Clone, Debug, Deserialize)]
pub struct CaseBatch {
    /// `[B, L, obs_dim]`.
    pub obs: Vec<Vec<Vec<f32>>>,
    /// `[B, L, obs_dim]`.
    pub next_obs: Vec<Vec<Vec<f32>>>,
    /// `[B, L, 1]`.
    pub actions: Vec<Vec<Vec<i64>>>,
    /// `[B, L, 1]`.
    pub rewards: Vec<Vec<Vec<f32>>>,
    /// `[B, L, 1]`, 1 where the episode ended or the slot is padding.
    pub dones: Vec<Vec<Vec<f32>>>,
    /// `[B]`: real steps per window.
    pub episode_lengths: Vec<usize>,
}

/// The statistics the reference logs for one step.
#[derive(Clone, Copy, Debug, Deserialize)]
pub struct CaseStats {
    /// The MSE loss.
    pub td_errors: f64,
    /// The total gradient norm before clipping.
    pub grad_norms: f64,
    /// Max of the gathered Q-values.
    pub qvalue_max: f64,
    /// Their mean.
    pub qvalue_mean: f64,
    /// Their min.
    pub qvalue_min: f64,
    /// Max of the targets.
    pub target_max: f64,
    /// Their mean.
    pub target_mean: f64,
    /// Their min.
    pub target_min: f64,
}

/// Adam's settings in the case.
#[derive(Clone, Debug, Deserialize)]
pub struct CaseAdam {
    /// `(β1, β2)`.
    pub betas: [f64; 2],
    /// ε.
    pub eps: f64,
}

/// The `.pt` files of a case.
#[derive(Clone, Debug, Deserialize)]
pub struct CaseFiles {
    /// The policy before the first step.
    pub policy: String,
    /// The (fixed) target network.
    pub target: String,
    /// The step-1 gradients after the clip.
    pub grads_step1: String,
    /// The policy after step 1.
    pub params_after_step1: String,
    /// The policy after step 3.
    pub params_after_step3: String,
}

/// One recorded update case (`../shared/golden-updates/README.md`).
#[derive(Clone, Debug, Deserialize)]
pub struct UpdateCase {
    /// The network.
    #[serde(flatten)]
    pub net: CaseNetwork,
    /// The reference's `history` flag: loss on every position (`true`) or the last only.
    pub intermediate_q: bool,
    /// Windows per batch.
    pub batch_size: usize,
    /// Adam's learning rate.
    pub lr: f64,
    /// Adam's other settings.
    pub adam: CaseAdam,
    /// Discount.
    pub gamma: f32,
    /// Global-norm clip.
    pub max_grad_norm: f32,
    /// Steps run.
    pub steps: usize,
    /// One batch per step.
    pub batches: Vec<CaseBatch>,
    /// One set of statistics per step.
    pub stats: Vec<CaseStats>,
    /// The weight files.
    pub files: CaseFiles,
}

/// Which update implementation computes the gradients.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum UpdatePath {
    /// The network's fused CPU passes (`train.fused_cpu_update = true`, the default on flex).
    Fused,
    /// burn's autodiff.
    Autodiff,
}

impl UpdatePath {
    fn name(self) -> &'static str {
        match self {
            Self::Fused => "fused",
            Self::Autodiff => "autodiff",
        }
    }
}

/// A deliberate error in the update, for tests that prove the comparison can fail.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Sabotage {
    /// The trainer's update, unchanged.
    #[default]
    None,
    /// The policy network used in place of the target network.
    PolicyAsTarget,
    /// No gradient clipping.
    NoClip,
    /// Adam's ε at burn's default 1e-5 instead of PyTorch's 1e-8.
    AdamEpsilon1e5,
}

/// Whether a case file is an update case (it records batches) rather than a forward-pass one.
pub fn is_update_case(path: &Path) -> anyhow::Result<bool> {
    let text = crate::read_maybe_gz(path)?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    Ok(v.get("batches").is_some())
}

impl UpdateCase {
    /// Reads `CASE.json` (or `.json.gz`).
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = crate::read_maybe_gz(path)?;
        let case: Self = serde_json::from_str(&text)
            .with_context(|| format!("{}: not an update parity case", path.display()))?;
        if case.batches.len() < case.steps || case.stats.len() < case.steps || case.steps < 3 {
            bail!("{}: a case needs three steps with a batch and statistics each", path.display());
        }
        Ok(case)
    }

    /// The trainer settings this case was recorded with.
    fn train_config(&self, path: UpdatePath) -> anyhow::Result<TrainConfig> {
        let t = TrainConfig {
            lr: self.lr,
            adam_epsilon: self.adam.eps as f32,
            gamma: self.gamma,
            max_grad_norm: self.max_grad_norm,
            intermediate_q: self.intermediate_q,
            mask_padding: false,
            fused_cpu_update: path == UpdatePath::Fused,
            batch_size: self.batch_size,
            ..TrainConfig::default()
        };
        let [b1, b2] = self.adam.betas;
        let (o1, o2) = trainer::ADAM_BETAS;
        if (b1 - f64::from(o1)).abs() > 1e-6 || (b2 - f64::from(o2)).abs() > 1e-6 {
            bail!("the case's Adam betas {:?} are not the trainer's ({o1}, {o2})", self.adam.betas);
        }
        Ok(t)
    }
}

fn cat3<T: Copy>(v: &[Vec<Vec<T>>]) -> Vec<T> {
    v.iter().flatten().flatten().copied().collect()
}

impl CaseBatch {
    /// Checks the batch against its network, then lays it out as the replay buffer does.
    fn to_batch(&self, net: &CaseNetwork) -> anyhow::Result<SequenceBatch> {
        let b = self.obs.len();
        let l = self.obs.first().map_or(0, Vec::len);
        let d = self.obs.first().and_then(|r| r.first()).map_or(0, Vec::len);
        let shaped = |v: &[Vec<Vec<f32>>], w: usize| {
            v.len() == b && v.iter().all(|r| r.len() == l && r.iter().all(|x| x.len() == w))
        };
        let ok = b > 0
            && l > 0
            && d == net.obs_dim
            && shaped(&self.next_obs, d)
            && shaped(&self.rewards, 1)
            && shaped(&self.dones, 1)
            && self.actions.len() == b
            && self.actions.iter().all(|r| r.len() == l && r.iter().all(|x| x.len() == 1))
            && self.episode_lengths.len() == b
            && self.episode_lengths.iter().all(|&n| (1..=l).contains(&n));
        if !ok {
            bail!(
                "a batch of the case is not [B, L, obs_dim] observations with [B, L, 1] actions, \
                 rewards and dones and B episode lengths in 1..=L"
            );
        }
        if self.actions.iter().flatten().flatten().any(|&a| a < 0 || a as usize >= net.n_actions) {
            bail!("a batch holds an action outside 0..n_actions");
        }
        let values = self.obs.iter().chain(&self.next_obs).flatten().flatten().copied();
        net.check_inputs(values).map_err(|e| anyhow::anyhow!("a batch: {e}"))?;
        let valid = (0..b * l).map(|i| i % l < self.episode_lengths[i / l]).collect();
        Ok(SequenceBatch {
            batch_size: b,
            context_len: l,
            obs_dim: d,
            obs: cat3(&self.obs),
            next_obs: cat3(&self.next_obs),
            actions: cat3(&self.actions),
            rewards: cat3(&self.rewards),
            dones: cat3(&self.dones),
            valid,
            episode_lengths: self.episode_lengths.iter().map(|&n| n as u32).collect(),
        })
    }

    fn context_len(&self) -> usize {
        self.obs.first().map_or(0, Vec::len)
    }
}

/// Every float parameter of a module: its path, id, shape and values, in visiting order.
#[derive(Default)]
struct Params {
    path: Vec<String>,
    out: Vec<Named>,
}

/// A parameter's path, id, rank and values.
type Named = (String, ParamId, usize, Vec<f32>);

impl ModuleVisitor for Params {
    fn enter_module(&mut self, name: &str, _container: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let values = crate::parity::host(param.val());
        self.out.push((self.path.join("."), param.id, D, values));
    }
}

pub(crate) fn params_of<M: Module>(m: &M) -> Vec<Named> {
    let mut p = Params::default();
    m.visit(&mut p);
    p.out
}

/// The clipped gradients as host vectors, in the order of `params` (zeros where a parameter
/// got no gradient).
fn grads_of(grads: &GradientsParams, params: &[Named]) -> Vec<Vec<f32>> {
    params
        .iter()
        .map(|(_, id, rank, v)| {
            gradient_values(grads, *id, *rank).unwrap_or_else(|| vec![0.0; v.len()])
        })
        .collect()
}

/// The worst tensor of a section: `(name, max |diff|, tolerance)` with the largest ratio.
fn section(
    field: String,
    tensors: impl Iterator<Item = (String, f64, f64)>,
    extra: &str,
) -> ParityLine {
    let mut worst = (String::new(), 0.0f64, f64::INFINITY, 0usize);
    for (name, diff, tol) in tensors {
        worst.3 += 1;
        let ratio = if diff.is_nan() { f64::INFINITY } else { diff / tol };
        if worst.0.is_empty() || ratio > worst.1 / worst.2 || diff.is_nan() {
            worst = (name, diff, tol, worst.3);
        }
    }
    let (name, diff, tol, n) = worst;
    ParityLine {
        field: format!("{field} (worst of {n} tensors: {name}{extra})"),
        max_abs_diff: if n == 0 { f64::INFINITY } else { diff },
        tolerance: tol,
    }
}

/// Step 1's statistics: `|ours − ref| ≤ STAT_REL_STEP1 · max(1, |ref|)`.
pub const STAT_REL_STEP1: f64 = 1e-4;
/// Steps 2 and 3 start from parameters that may differ by up to `2·lr` in elements whose step-1
/// gradient is rounding noise (Adam's first step is about `lr·g/|g|`), so their statistics get
/// `STAT_REL_LATER · max(1, |ref|)`.
pub const STAT_REL_LATER: f64 = 1e-3;
/// Per tensor: `‖ours − ref‖₂ ≤ GRAD_REL_L2 · ‖ref‖₂` for the step-1 gradients.
pub const GRAD_REL_L2: f64 = 2e-3;
/// Per tensor: `max |ours − ref| ≤ GRAD_MAX_REL · max |ref|` for the step-1 gradients.
pub const GRAD_MAX_REL: f64 = 0.05;
/// Step-1 reference gradients below this fraction of their tensor's largest are rounding noise.
pub const NOISE_FLOOR: f64 = 1e-5;
/// An element's step-1 gradient is also "noise" when it is within this many times the largest
/// gradient difference of its tensor: its sign, and so its first Adam step, is not pinned down.
pub const SIGN_MARGIN: f64 = 4.0;
/// Per tensor, over the elements with a gradient above the noise floor: `‖Δ_ours − Δ_ref‖₂ ≤
/// tol · ‖Δ_ref‖₂` for the parameter change `Δ = θ_1 − θ_0` after step 1 …
pub const CHANGE_REL_L2_STEP1: f64 = 5e-3;
/// … and after step 3, whose gradients were taken at parameters that already differ in the
/// noise-level elements (so the differences compound).
pub const CHANGE_REL_L2_LATER: f64 = 3e-2;
/// Per element: `|θ_ours − θ_ref| ≤ ADAM_BOUND · lr · N` after step N (Adam moves an element by
/// at most about `lr` per step, so two correct updates cannot differ by more than twice that).
pub const ADAM_BOUND: f64 = 2.0;

/// `‖a − b‖₂ / ‖b‖₂` over the elements `keep` selects (0 when `b` is 0 there and `a` equals it).
fn rel_l2(a: &[f32], b: &[f32], keep: impl Fn(usize) -> bool) -> f64 {
    if a.len() != b.len() {
        return f64::INFINITY;
    }
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for i in (0..a.len()).filter(|&i| keep(i)) {
        num += (f64::from(a[i]) - f64::from(b[i])).powi(2);
        den += f64::from(b[i]).powi(2);
    }
    if num.is_nan() {
        f64::NAN
    } else if num == 0.0 {
        0.0
    } else {
        (num / den).sqrt()
    }
}

fn max_abs(v: &[f32]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(f64::from(x.abs())))
}

fn max_diff_masked(a: &[f32], b: &[f32], keep: impl Fn(usize) -> bool) -> f64 {
    if a.len() != b.len() {
        return f64::INFINITY;
    }
    (0..a.len()).filter(|&i| keep(i)).fold(0.0f64, |m, i| {
        let d = f64::from((a[i] - b[i]).abs());
        if d.is_nan() { f64::NAN } else { m.max(d) }
    })
}

struct UpdateJob<'a> {
    case: &'a UpdateCase,
    dir: &'a Path,
    path: UpdatePath,
    sabotage: Sabotage,
    device: Device,
}

impl UpdateJob<'_> {
    fn state(&self, file: &str) -> anyhow::Result<StateDict> {
        let plain = self.dir.join(file);
        let gz = self.dir.join(format!("{file}.gz"));
        crate::load_state_dict(if !plain.exists() && gz.exists() { &gz } else { &plain })
    }
}

impl WithNetwork for UpdateJob<'_> {
    /// The compared lines, or `None` for the fused path of a network that has none.
    type Output = anyhow::Result<Option<Vec<ParityLine>>>;

    fn run<C>(self, net_cfg: C) -> Self::Output
    where
        C: QNetworkConfig,
        C::Network: CatalogueNetwork,
    {
        let case = self.case;
        let dev = &self.device;
        let ad = dev.clone().autodiff();
        let spec = case.net.spec_with_context(case.batches[0].context_len())?;
        let policy_sd = self.state(&case.files.policy)?;
        let load =
            |sd: &StateDict, device: &Device| net_cfg.init(&spec, 0, device).load_torch(sd, device);
        let mut policy = load(&policy_sd, &ad)?;
        let target = match self.sabotage {
            Sabotage::PolicyAsTarget => policy.valid(),
            _ => load(&self.state(&case.files.target)?, dev)?,
        };
        let mut train = case.train_config(self.path)?;
        if self.sabotage == Sabotage::AdamEpsilon1e5 {
            train.adam_epsilon = 1e-5;
        }
        let mut optimizer = trainer::optimizer(&train);
        let mut ucfg: UpdateConfig = trainer::update_config(&train);
        if self.sabotage == Sabotage::NoClip {
            ucfg.max_grad_norm = None;
        }
        let p = self.path.name();
        let theta0 = params_of(&policy);
        let mut lines = Vec::new();
        let mut ours_grads = Vec::new();
        let mut after = Vec::new();
        // The route the trainer would take; asked for the fused one, a network without it is
        // told apart from one that has it.
        let route = match self.path {
            UpdatePath::Fused => match UpdateRoute::choose(&policy, dev, true) {
                UpdateRoute::Fused => UpdateRoute::Fused,
                UpdateRoute::Autodiff { .. } => return Ok(None),
            },
            UpdatePath::Autodiff => UpdateRoute::Autodiff { why: "asked for".into() },
        };
        // Held as the trainer holds it (the fused route's policy on the plain device).
        policy = route.hold(policy);
        for (i, (b, st)) in case.batches.iter().zip(&case.stats).take(case.steps).enumerate() {
            let batch = b.to_batch(&case.net)?;
            // The trainer's update split in two, to read the gradients Adam receives at step 1.
            let (grads, stats) = route.gradients(&policy, &target, &batch, &ucfg, dev)?;
            if i == 0 {
                ours_grads = grads_of(&grads, &theta0);
            }
            policy = apply_gradients(policy, &mut optimizer, grads, &stats, ucfg.lr);
            for (name, ours, reference) in [
                ("td_error", stats.td_error, st.td_errors),
                ("grad_norm", stats.grad_norm, st.grad_norms),
                ("q_max", stats.q_max, st.qvalue_max),
                ("q_mean", stats.q_mean, st.qvalue_mean),
                ("q_min", stats.q_min, st.qvalue_min),
                ("target_max", stats.target_max, st.target_max),
                ("target_mean", stats.target_mean, st.target_mean),
                ("target_min", stats.target_min, st.target_min),
            ] {
                lines.push(ParityLine {
                    field: format!("{p}/step{}.{name}", i + 1),
                    max_abs_diff: (ours - reference).abs(),
                    tolerance: if i == 0 { STAT_REL_STEP1 } else { STAT_REL_LATER }
                        * reference.abs().max(1.0),
                });
            }
            if i == 0 || i + 1 == case.steps {
                after.push((i + 1, params_of(&policy)));
            }
        }

        // The reference's step-1 gradients, loaded through the same name mapping as weights:
        // every tensor the file lacks (buffers, frozen tables) becomes NaN and is skipped.
        let grads_sd = policy_sd.overlaid(&self.state(&case.files.grads_step1)?, f32::NAN);
        let ref_grads = params_of(&load(&grads_sd, dev)?);
        let compared: Vec<usize> =
            (0..ref_grads.len()).filter(|&j| !ref_grads[j].3.iter().any(|x| x.is_nan())).collect();
        let name = |j: usize| ref_grads[j].0.clone();
        lines.push(section(
            format!("{p}/grads_step1.rel_l2"),
            compared.iter().map(|&j| {
                (name(j), rel_l2(&ours_grads[j], &ref_grads[j].3, |_| true), GRAD_REL_L2)
            }),
            "",
        ));
        lines.push(section(
            format!("{p}/grads_step1.max_abs"),
            compared.iter().map(|&j| {
                let r = &ref_grads[j].3;
                (
                    name(j),
                    max_diff_masked(&ours_grads[j], r, |_| true),
                    GRAD_MAX_REL * max_abs(r) + 1e-9,
                )
            }),
            "",
        ));
        // Elements whose reference gradient is rounding noise (see the module docs).
        let noise: Vec<Vec<bool>> = compared
            .iter()
            .map(|&j| {
                let r = &ref_grads[j].3;
                let seen = max_diff_masked(&ours_grads[j], r, |_| true);
                let floor = (NOISE_FLOOR * max_abs(r)).max(SIGN_MARGIN * seen);
                r.iter().map(|g| f64::from(g.abs()) < floor && *g != 0.0).collect()
            })
            .collect();
        let exempt: usize = noise.iter().map(|n| n.iter().filter(|&&x| x).count()).sum();
        for (n, ours) in after {
            let file = if n == 1 {
                &case.files.params_after_step1
            } else {
                &case.files.params_after_step3
            };
            let reference = params_of(&load(&self.state(file)?, dev)?);
            if reference.len() != ours.len() {
                bail!("the networks differ in their parameter lists");
            }
            let bound = ADAM_BOUND * case.lr * n as f64;
            lines.push(section(
                format!("{p}/params_after_step{n}.max_abs"),
                (0..ours.len()).map(|j| {
                    (
                        reference[j].0.clone(),
                        max_diff_masked(&ours[j].3, &reference[j].3, |_| true),
                        bound,
                    )
                }),
                "",
            ));
            lines.push(section(
                format!("{p}/param_change_step{n}.rel_l2"),
                compared.iter().zip(&noise).map(|(&j, noise)| {
                    let t0 = &theta0[j].3;
                    let d_ours: Vec<f32> = ours[j].3.iter().zip(t0).map(|(a, b)| a - b).collect();
                    let d_ref: Vec<f32> =
                        reference[j].3.iter().zip(t0).map(|(a, b)| a - b).collect();
                    let tol = if n == 1 { CHANGE_REL_L2_STEP1 } else { CHANGE_REL_L2_LATER };
                    (name(j), rel_l2(&d_ours, &d_ref, |e| !noise[e]), tol)
                }),
                &format!("; {exempt} noise-level elements exempt"),
            ));
        }
        Ok(Some(lines))
    }
}

/// Runs one update case on `device` with the update `paths` (a path the network does not have,
/// such as the fused one for a GRU-gated DTQN, is reported in a note and skipped), with an
/// optional deliberate error. Returns the compared lines and the notes.
pub fn run_update_case(
    case_path: &Path,
    device: &Device,
    paths: &[UpdatePath],
    sabotage: Sabotage,
) -> anyhow::Result<(Vec<ParityLine>, Vec<String>)> {
    let case = UpdateCase::load(case_path)?;
    let dir: PathBuf = case_path.parent().map(Path::to_path_buf).unwrap_or_default();
    let choice = case.net.choice(case.batch_size)?;
    let mut lines = Vec::new();
    let mut notes = Vec::new();
    for &path in paths {
        let job = UpdateJob { case: &case, dir: &dir, path, sabotage, device: device.clone() };
        match with_network(&choice, job)? {
            Some(l) => lines.extend(l),
            None => notes.push(
                "fused: no fused CPU update for this network on this device (training uses \
                 autodiff)"
                    .to_string(),
            ),
        }
    }
    Ok((lines, notes))
}
