//! The serde types of `scenario.toml` (`PublicSpec` and its tables) and of the private files
//! (`PrivateSpec`, and the form of a data family's private file as written), with their
//! defaults.

use crate::data_spec::{DataFamily, DataObjectiveSpec, FeatureScaling};
use crate::privacy_spec::PrivacySpec;
use dptco_engine::clock::Spacing;
use dptco_engine::controller::Controller;
use dptco_engine::engine::StepTolerance;
use dptco_engine::gains::GainFn;
use dptco_engine::generator::Scheme;
use dptco_engine::objective::Objective;
use dptco_engine::plant::Plant;
use dptco_engine::step_control::StepControl;
use dptco_engine::tracking::LoopGains;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The public gain functions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    /// Generator gain `alpha(mu)` (class K-infinity).
    pub alpha: GainFn,
    /// Section V `alpha_x`.
    #[serde(default)]
    pub alpha_x: Option<GainFn>,
    /// Section V `alpha_s`.
    #[serde(default)]
    pub alpha_s: Option<GainFn>,
    /// Section VI `alpha_xi`.
    #[serde(default)]
    pub alpha_xi: Option<GainFn>,
}

impl Gains {
    /// The tracking loops' gains.
    pub fn loop_gains(&self) -> LoopGains {
        LoopGains {
            alpha_x: self.alpha_x,
            alpha_s: self.alpha_s,
            alpha_xi: self.alpha_xi,
        }
    }
}

/// `[schedule]`: the generator's integrator and the tick spacing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleSpec {
    /// Runge-Kutta scheme (`euler`, `heun`, `rk4`).
    #[serde(default)]
    pub scheme: Scheme,
    /// Largest step: in `s` for `uniform-s`, in `t` for `uniform-t`.
    #[serde(default = "default_max_step")]
    pub max_step: f64,
    /// `uniform-s` (default), `uniform-t` or `adaptive` (error-controlled steps in `s`, at
    /// most `max_step`; needs a scheme with an embedded pair, `bs32` or `dp54`).
    #[serde(default)]
    pub spacing: Spacing,
    /// `adaptive`: the relative tolerance of each step's local error (default
    /// [`DEFAULT_STEP_RTOL`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rtol: Option<f64>,
    /// `adaptive`: the absolute tolerance (default: `rtol`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub atol: Option<f64>,
    /// `adaptive`: the first step to try, in `s` (default `min(max_step, rtol^(1/(q+1)))`,
    /// `q` the order of the scheme's error estimate).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_step: Option<f64>,
}

/// The default `schedule.rtol` of an adaptive schedule.
pub const DEFAULT_STEP_RTOL: f64 = 1e-6;

/// The smallest `schedule.rtol` accepted: below it the error estimate is rounding.
pub const MIN_STEP_RTOL: f64 = 1e-13;

impl ScheduleSpec {
    /// The tolerance of an adaptive schedule (`None` for a fixed one).
    pub fn step_tolerance(&self) -> Option<StepTolerance> {
        (self.spacing == Spacing::Adaptive).then(|| {
            let rtol = self.rtol.unwrap_or(DEFAULT_STEP_RTOL);
            StepTolerance {
                rtol,
                atol: self.atol.unwrap_or(rtol),
            }
        })
    }

    /// The step controller of an adaptive schedule (`None` for a fixed one).
    pub fn step_control(&self) -> Option<StepControl> {
        let tol = self.step_tolerance()?;
        let order = self.scheme.error_order();
        let first = self
            .first_step
            .unwrap_or_else(|| tol.rtol.powf(1.0 / (order as f64 + 1.0)));
        Some(StepControl {
            order,
            max_step: self.max_step,
            first_step: first.min(self.max_step),
        })
    }
}

fn default_max_step() -> f64 {
    0.1
}

impl Default for ScheduleSpec {
    fn default() -> Self {
        ScheduleSpec {
            scheme: Scheme::default(),
            max_step: default_max_step(),
            spacing: Spacing::default(),
            rtol: None,
            atol: None,
            first_step: None,
        }
    }
}

/// What happens after the schedule ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum EndPolicy {
    /// Stop at `t_end` (the paper stops at `T`).
    #[default]
    Stop,
    /// Hold after `t_end` until `end.hold_until` (a time past `t0 + T`): the generator stops,
    /// each output's reference stays at its last estimate, and each tracking controller keeps
    /// its plant there with its gains frozen at `mu(t_end)`.
    Hold,
}

impl EndPolicy {
    /// The policy's name as written in `end.policy`.
    pub fn name(self) -> &'static str {
        match self {
            EndPolicy::Stop => "stop",
            EndPolicy::Hold => "hold",
        }
    }
}

/// `[end]`: where the run ends.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EndSpec {
    /// End at `t0 + T (1 - eps)`, `0 < eps < 1`.
    #[serde(default = "default_eps")]
    pub eps: f64,
    /// Or where `mu` reaches `mu_max`, whichever comes first.
    #[serde(default)]
    pub mu_max: Option<f64>,
    /// After the end.
    #[serde(default)]
    pub policy: EndPolicy,
    /// `hold`: the time the run holds until (past `t0 + T`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold_until: Option<f64>,
    /// `hold`: the tick spacing in `t` of the hold phase, at least that of the last tick
    /// before `t_end` (the default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold_step: Option<f64>,
}

fn default_eps() -> f64 {
    1e-3
}

impl Default for EndSpec {
    fn default() -> Self {
        EndSpec {
            eps: default_eps(),
            mu_max: None,
            policy: EndPolicy::Stop,
            hold_until: None,
            hold_step: None,
        }
    }
}

/// `[tracking]`: tolerances of each agent's local stiff integrator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackingSpec {
    /// Relative tolerance.
    #[serde(default = "default_rtol")]
    pub rtol: f64,
    /// Absolute tolerance.
    #[serde(default = "default_atol")]
    pub atol: f64,
}

fn default_rtol() -> f64 {
    1e-10
}

fn default_atol() -> f64 {
    1e-14
}

impl Default for TrackingSpec {
    fn default() -> Self {
        TrackingSpec {
            rtol: default_rtol(),
            atol: default_atol(),
        }
    }
}

/// `[runtime]`: deadlines of the multi-process runtime (milliseconds).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RuntimeSpec {
    /// How long the coordinator waits for all agents to connect.
    #[serde(default = "default_connect_ms")]
    pub connect_timeout_ms: u64,
    /// How long the coordinator waits for all agents to finish one stage.
    #[serde(default = "default_stage_ms")]
    pub stage_timeout_ms: u64,
    /// Over zenoh: the lease of every session's links. A peer that sends nothing for this
    /// long (a hung process, a host cut off) is declared gone; a closed connection is seen at
    /// once.
    #[serde(default = "default_lease_ms")]
    pub zenoh_lease_ms: u64,
    /// A run paced in real time (`--pace realtime`): what a tick that completes after its
    /// deadline does (`report`, the default: carry on late and report it; `deadline`: stop).
    #[serde(default)]
    pub on_late: dptco_wire::pace::LatePolicy,
    /// The round protocol (`per-tick` or `per-stage`); the coordinator's `--protocol` flag
    /// overrides it. Absent: the default, [`dptco_wire::protocol::Protocol::default`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub protocol: Option<dptco_wire::protocol::Protocol>,
    /// Coordinated checkpoints: every process saves its state after every this many ticks
    /// (and before the first), so that a run can resume after a fault; `0` writes none.
    /// `--checkpoint-every` overrides it. Absent: [`DEFAULT_CHECKPOINT_EVERY`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checkpoint_every: Option<u64>,
}

/// The default spacing of checkpoints, in ticks (its cost is in BENCHMARKS.md).
pub const DEFAULT_CHECKPOINT_EVERY: u64 = 500;

impl RuntimeSpec {
    /// The spacing of checkpoints: `flag` if given, else the scenario's, else the default;
    /// `None` for no checkpoints (0).
    pub fn checkpoint_every(&self, flag: Option<u64>) -> Option<u64> {
        let every = flag
            .or(self.checkpoint_every)
            .unwrap_or(DEFAULT_CHECKPOINT_EVERY);
        (every > 0).then_some(every)
    }
}

fn default_lease_ms() -> u64 {
    2_000
}

fn default_connect_ms() -> u64 {
    30_000
}

fn default_stage_ms() -> u64 {
    5_000
}

impl Default for RuntimeSpec {
    fn default() -> Self {
        RuntimeSpec {
            connect_timeout_ms: default_connect_ms(),
            stage_timeout_ms: default_stage_ms(),
            zenoh_lease_ms: default_lease_ms(),
            on_late: dptco_wire::pace::LatePolicy::default(),
            protocol: None,
            checkpoint_every: None,
        }
    }
}

/// The public scenario file, as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PublicSpec {
    /// Scenario name.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Topology file, relative to the scenario directory.
    pub topology: PathBuf,
    /// Number of agents the scenario has private files for; a topology with another count
    /// is refused.
    #[serde(default)]
    pub agents: Option<usize>,
    /// Problem dimension `m`.
    pub dimension: usize,
    /// Prescribed time `T > 0`.
    #[serde(rename = "T")]
    pub big_t: f64,
    /// Initial time.
    #[serde(default)]
    pub t0: f64,
    /// Gain functions.
    pub gains: Gains,
    /// Generator integrator and tick spacing.
    #[serde(default)]
    pub schedule: ScheduleSpec,
    /// End of the run.
    #[serde(default)]
    pub end: EndSpec,
    /// Local integrator tolerances.
    #[serde(default)]
    pub tracking: TrackingSpec,
    /// Runtime deadlines.
    #[serde(default)]
    pub runtime: RuntimeSpec,
    /// Privacy mode (`plain` by default, or `masked`) and the public mask scale.
    #[serde(default)]
    pub privacy: PrivacySpec,
    /// Folder of the private agent files, relative to the scenario directory.
    #[serde(default = "default_private_dir")]
    pub private_dir: PathBuf,
    /// The feature columns of the data objectives' files and their public standardisation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub features: Option<FeatureScaling>,
}

fn default_private_dir() -> PathBuf {
    PathBuf::from("private")
}

/// `[generator]` of a private file: the agent's initial generator state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeneratorInit {
    /// `varpi_i(t0)`.
    pub varpi0: Vec<f64>,
    /// `p_i(t0)`; the sum over all agents must be zero.
    pub p0: Vec<f64>,
}

/// A private agent file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PrivateSpec {
    /// The agent's id in the topology.
    pub id: u32,
    /// Local objective `f_i`.
    pub objective: Objective,
    /// Initial generator state.
    pub generator: GeneratorInit,
    /// Plant (default: none).
    #[serde(default = "no_plant")]
    pub plant: Plant,
    /// Controller (default: none).
    #[serde(default = "no_controller")]
    pub controller: Controller,
}

/// A private file of a data family, as written: the `[objective]` names a data file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct DataPrivateFile {
    pub(super) id: u32,
    pub(super) objective: DataObjectiveSpec,
    pub(super) generator: GeneratorInit,
    #[serde(default = "no_plant")]
    pub(super) plant: Plant,
    #[serde(default = "no_controller")]
    pub(super) controller: Controller,
}

/// Just the `objective.family` of a private file, to choose how to read the rest.
#[derive(Deserialize)]
struct FamilyPeek {
    objective: Option<FamilyOnly>,
}

#[derive(Deserialize)]
struct FamilyOnly {
    family: Option<String>,
}

/// The data family a private file's text asks for, if it asks for one.
pub(super) fn data_family(text: &str) -> Option<DataFamily> {
    let peek: FamilyPeek = toml::from_str(text).ok()?;
    DataFamily::from_name(&peek.objective?.family?)
}

fn no_plant() -> Plant {
    Plant::None
}

fn no_controller() -> Controller {
    Controller::None
}
