//! Scenario files: the public part (`scenario.toml`) and one private file per agent.
//!
//! ```text
//! scenarios/<name>/scenario.toml       public: topology, T, t0, dimension, gains, schedule, end
//! scenarios/<name>/private/agent-<id>.toml   private to agent <id>: objective, p0, plant, controller
//! ```
//!
//! The coordinator reads only the public file. Agent `i` reads the public file and its own
//! private file, nothing else. Only the after-run analysis (`summary`) reads every private file.
//! Every error names the file, the field and what is wrong.

use crate::data_file::DataFileError;
use crate::data_spec::{self, DataFamily, DataObjectiveSpec, FeatureScaling, PublicContext};
use crate::privacy_spec::{PrivacyMode, PrivacySpec};
use crate::topology::{self, Topology, TopologyError};
use dptco_engine::clock::{NaturalClock, Schedule, Spacing, Tick};
use dptco_engine::controller::Controller;
use dptco_engine::engine::AgentParams;
use dptco_engine::engine::StepTolerance;
use dptco_engine::gains::{GainFn, Horizon};
use dptco_engine::generator::Scheme;
use dptco_engine::objective::Objective;
use dptco_engine::plant::Plant;
use dptco_engine::step_control::StepControl;
use dptco_engine::stiff::StiffOptions;
use dptco_engine::tracking::LoopGains;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Name of the public scenario file inside a scenario directory.
pub const PUBLIC_FILE: &str = "scenario.toml";

/// The longest tick schedule a scenario may ask for (`schedule.max_step` against the span to
/// `t_end`). The coordinator holds the whole schedule in memory (48 bytes a tick) and a run
/// takes some 0.3 ms a tick, so longer schedules are refused before anything starts instead of
/// exhausting memory.
pub const MAX_TICKS: usize = 10_000_000;

/// A problem with a scenario or private file.
#[derive(Debug, Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{file}: cannot read: {cause}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The cause. Quoted in the message and deliberately not an error `source`, so that
        /// an error chain printed with `{:#}` does not repeat it.
        cause: std::io::Error,
    },
    /// The file is not valid TOML or does not match the format (the message names the field).
    #[error("{file}: {message}")]
    Parse {
        /// The file.
        file: PathBuf,
        /// Parser message, naming the field.
        message: String,
    },
    /// A field has a value that is not allowed.
    #[error("{file}: field `{field}`: {problem}")]
    Invalid {
        /// The file.
        file: PathBuf,
        /// The field, dotted (e.g. `objective.a`).
        field: String,
        /// What is wrong.
        problem: String,
    },
    /// A field has a value that is not allowed, at a known place in the file.
    #[error("{file}: line {line}, column {column}: field `{field}`: {problem}")]
    InvalidAt {
        /// The file.
        file: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The field, dotted.
        field: String,
        /// What is wrong.
        problem: String,
    },
    /// A data file named by a private file is not usable.
    #[error(transparent)]
    Data(#[from] DataFileError),
    /// An agent of the topology has no private file: the topology's agent ids and the
    /// scenario's agents (the `agent-<id>.toml` files of its private directory) differ.
    #[error(transparent)]
    AgentsDiffer(Box<AgentsDiffer>),
    /// The topology file is invalid.
    #[error(transparent)]
    Topology(#[from] TopologyError),
}

/// A private file that is missing because the topology lists an agent the scenario has no
/// file for ([`ScenarioError::AgentsDiffer`]): both lists of ids and their differences.
#[derive(Debug, Error)]
#[error(
    "{file}: cannot read: {cause}: the topology's agent ids and the scenario's agents differ: {topology_file} lists {topology_ids:?}, {private_dir} has private files for {scenario_ids:?} (only in the topology: {only_in_topology:?}; only in the scenario: {only_in_scenario:?})"
)]
pub struct AgentsDiffer {
    /// The private file that is missing.
    pub file: PathBuf,
    /// Why it cannot be read (quoted, not a `source`, as for [`ScenarioError::Io`]).
    pub cause: std::io::Error,
    /// The topology file.
    pub topology_file: PathBuf,
    /// The topology's agent ids, in its order.
    pub topology_ids: Vec<u32>,
    /// The scenario's private directory.
    pub private_dir: PathBuf,
    /// The ids of the private files present there, sorted.
    pub scenario_ids: Vec<u32>,
    /// Ids of the topology without a private file, sorted.
    pub only_in_topology: Vec<u32>,
    /// Ids with a private file that the topology does not list, sorted.
    pub only_in_scenario: Vec<u32>,
}

fn invalid(file: &Path, field: impl Into<String>, problem: impl Into<String>) -> ScenarioError {
    ScenarioError::Invalid {
        file: file.to_path_buf(),
        field: field.into(),
        problem: problem.into(),
    }
}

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
struct DataPrivateFile {
    id: u32,
    objective: DataObjectiveSpec,
    generator: GeneratorInit,
    #[serde(default = "no_plant")]
    plant: Plant,
    #[serde(default = "no_controller")]
    controller: Controller,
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
fn data_family(text: &str) -> Option<DataFamily> {
    let peek: FamilyPeek = toml::from_str(text).ok()?;
    DataFamily::from_name(&peek.objective?.family?)
}

fn no_plant() -> Plant {
    Plant::None
}

fn no_controller() -> Controller {
    Controller::None
}

/// Command-line overrides of public fields.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    /// Another topology file (no rebuild needed).
    pub topology: Option<PathBuf>,
    /// Another `eps`.
    pub eps: Option<f64>,
    /// Another `mu_max`.
    pub mu_max: Option<f64>,
    /// Another `T`.
    pub big_t: Option<f64>,
    /// Another largest step.
    pub max_step: Option<f64>,
    /// Another scheme.
    pub scheme: Option<Scheme>,
    /// Another spacing.
    pub spacing: Option<Spacing>,
    /// Another `schedule.rtol` (adaptive spacing).
    pub rtol: Option<f64>,
    /// Another privacy mode.
    pub privacy: Option<PrivacyMode>,
    /// Another mask scale.
    pub mask_scale: Option<f64>,
}

/// A loaded and validated public scenario with its topology.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The scenario directory.
    pub dir: PathBuf,
    /// The public file's path.
    pub file: PathBuf,
    /// The public fields (after overrides).
    pub spec: PublicSpec,
    /// The topology file actually used.
    pub topology_file: PathBuf,
    /// The validated topology.
    pub topology: Topology,
}

fn read(file: &Path) -> Result<String, ScenarioError> {
    std::fs::read_to_string(file).map_err(|cause| ScenarioError::Io {
        file: file.to_path_buf(),
        cause,
    })
}

fn parse<T: serde::de::DeserializeOwned>(file: &Path, text: &str) -> Result<T, ScenarioError> {
    toml::from_str(text).map_err(|e| ScenarioError::Parse {
        file: file.to_path_buf(),
        message: e.to_string().trim_end().to_string(),
    })
}

fn check_vec(file: &Path, field: &str, v: &[f64], m: usize) -> Result<(), ScenarioError> {
    if v.len() != m {
        return Err(invalid(
            file,
            field,
            format!("has length {}, expected the dimension {m}", v.len()),
        ));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(invalid(file, field, format!("entry {i} is not finite")));
    }
    Ok(())
}

/// Refuses bad fields of an adaptive schedule: `rtol` not in `[MIN_STEP_RTOL, 1)`, `atol` or
/// `first_step` not finite and positive, a scheme without an embedded error estimate, the
/// hold policy (its ticks have no step to control), and these fields without `adaptive`.
fn validate_step_tolerance(file: &Path, s: &PublicSpec) -> Result<(), ScenarioError> {
    let sch = &s.schedule;
    if sch.spacing != Spacing::Adaptive {
        for (name, v) in [
            ("rtol", sch.rtol),
            ("atol", sch.atol),
            ("first_step", sch.first_step),
        ] {
            if v.is_some() {
                return Err(invalid(
                    file,
                    format!("schedule.{name}"),
                    format!(
                        "is read only with spacing = \"adaptive\" (spacing is \"{}\")",
                        sch.spacing.name()
                    ),
                ));
            }
        }
        return Ok(());
    }
    if let Some(rtol) = sch.rtol {
        if !(MIN_STEP_RTOL..1.0).contains(&rtol) {
            return Err(invalid(
                file,
                "schedule.rtol",
                format!("must lie in [{MIN_STEP_RTOL:e}, 1) (below it the error estimate is rounding), got {rtol:?}"),
            ));
        }
    }
    for (name, v) in [("atol", sch.atol), ("first_step", sch.first_step)] {
        if let Some(v) = v {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(
                    file,
                    format!("schedule.{name}"),
                    format!("must be finite and positive, got {v:?}"),
                ));
            }
        }
    }
    if !sch.scheme.has_error_estimate() {
        return Err(invalid(
            file,
            "schedule.scheme",
            format!(
                "spacing = \"adaptive\" needs a scheme with an embedded error estimate (\"bs32\" or \"dp54\"), got \"{}\"",
                sch.scheme.name()
            ),
        ));
    }
    if s.end.policy == EndPolicy::Hold {
        return Err(invalid(
            file,
            "end.policy",
            "\"hold\" is not available with spacing = \"adaptive\" (a hold tick has no step to control); use a fixed spacing",
        ));
    }
    Ok(())
}

/// Parse and validate the text of a public scenario file, without loading its topology;
/// `file` names it in errors. [`Scenario::load`] does this and then applies the overrides.
pub fn parse_public(file: &Path, text: &str) -> Result<PublicSpec, ScenarioError> {
    let spec: PublicSpec = parse(file, text)?;
    validate_public(file, &spec)?;
    Ok(spec)
}

impl Scenario {
    /// Load `dir/scenario.toml` and its topology, apply overrides and validate.
    pub fn load(dir: &Path, overrides: &Overrides) -> Result<Scenario, ScenarioError> {
        let file = dir.join(PUBLIC_FILE);
        let mut spec: PublicSpec = parse(&file, &read(&file)?)?;
        if let Some(e) = overrides.eps {
            spec.end.eps = e;
        }
        if let Some(m) = overrides.mu_max {
            spec.end.mu_max = Some(m);
        }
        if let Some(t) = overrides.big_t {
            spec.big_t = t;
        }
        if let Some(h) = overrides.max_step {
            spec.schedule.max_step = h;
        }
        if let Some(s) = overrides.scheme {
            spec.schedule.scheme = s;
        }
        if let Some(s) = overrides.spacing {
            spec.schedule.spacing = s;
        }
        if let Some(r) = overrides.rtol {
            spec.schedule.rtol = Some(r);
        }
        if let Some(mode) = overrides.privacy {
            spec.privacy.mode = mode;
        }
        if let Some(scale) = overrides.mask_scale {
            spec.privacy.mask_scale = scale;
        }
        validate_public(&file, &spec)?;
        let topology_file = match &overrides.topology {
            Some(p) => p.clone(),
            None => dir.join(&spec.topology),
        };
        let topology = topology::load(&topology_file)?;
        if let Some(n) = spec.agents {
            if topology.n() != n {
                return Err(invalid(
                    &topology_file,
                    "agents",
                    format!(
                        "the topology has {} agents but scenario {} is written for {n}",
                        topology.n(),
                        file.display()
                    ),
                ));
            }
        }
        let scenario = Scenario {
            dir: dir.to_path_buf(),
            file,
            spec,
            topology_file,
            topology,
        };
        scenario.check_schedule_length()?;
        Ok(scenario)
    }

    /// Refuses an end that rounds to `t0 + T` (where `mu` is infinite) and a schedule longer
    /// than [`MAX_TICKS`] (or without a finite length).
    fn check_schedule_length(&self) -> Result<(), ScenarioError> {
        let h = self.horizon();
        // Also refuses a NaN end.
        if self.t_end().partial_cmp(&(h.t0 + h.big_t)) != Some(std::cmp::Ordering::Less) {
            return Err(invalid(
                &self.file,
                "end.eps",
                format!(
                    "{:?} is too small for T = {:?} and t0 = {:?}: t_end rounds to t0 + T, where mu is infinite",
                    self.spec.end.eps, h.big_t, h.t0
                ),
            ));
        }
        let s_end = self.clock().s_of_t(self.t_end());
        if !s_end.is_finite() {
            return Err(invalid(
                &self.file,
                "gains.alpha",
                format!(
                    "the natural clock s(t) = int alpha(mu) dt overflows before t_end = {:?} (s = {s_end:?}): use a smaller gain or a larger end.eps",
                    self.t_end()
                ),
            ));
        }
        let s = &self.spec.schedule;
        let ticks = Schedule::tick_count(&self.clock(), self.t_end(), s.max_step, s.spacing);
        if !(ticks.is_finite() && ticks <= MAX_TICKS as f64) {
            return Err(self.too_many_ticks(ticks));
        }
        self.check_hold()?;
        let h = Schedule::first_step(&self.clock(), self.t_end(), s.max_step, s.spacing);
        // Below the normal range the steps of later ticks can round to zero as well.
        if h.is_nan() || h < f64::MIN_POSITIVE {
            return Err(invalid(
                &self.file,
                "gains.alpha",
                format!(
                    "the natural clock s(t) = int alpha(mu) dt does not advance over the first tick (step {h:e} in s, below the normal f64 range): the gain is too small to move the generator; use a larger gain"
                ),
            ));
        }
        Ok(())
    }

    /// Refuses a hold without a `hold_until` past `t0 + T`, a `hold_step` finer than the
    /// spacing at `t_end`, a hold of more than [`MAX_TICKS`] ticks, and hold fields without
    /// `policy = "hold"`.
    fn check_hold(&self) -> Result<(), ScenarioError> {
        let end = &self.spec.end;
        let h = self.horizon();
        if end.policy != EndPolicy::Hold {
            for (field, value) in [
                ("end.hold_until", end.hold_until),
                ("end.hold_step", end.hold_step),
            ] {
                if value.is_some() {
                    return Err(invalid(
                        &self.file,
                        field,
                        format!(
                            "is only used with end.policy = \"hold\" (the policy is \"{}\")",
                            end.policy.name()
                        ),
                    ));
                }
            }
            return Ok(());
        }
        let big_t_end = h.t0 + h.big_t;
        let until = end.hold_until.ok_or_else(|| {
            invalid(
                &self.file,
                "end.hold_until",
                format!(
                    "end.policy = \"hold\" needs a time to hold until, past t0 + T = {big_t_end:?}"
                ),
            )
        })?;
        if !(until.is_finite() && until > big_t_end) {
            return Err(invalid(
                &self.file,
                "end.hold_until",
                format!("must be a finite time past t0 + T = {big_t_end:?}, got {until:?}"),
            ));
        }
        let spacing = self.spacing_at_end();
        let step = end.hold_step.unwrap_or(spacing);
        if !(step.is_finite() && step >= spacing) {
            return Err(invalid(
                &self.file,
                "end.hold_step",
                format!("must be finite and at least the spacing of the last tick before t_end, {spacing:e}, got {step:?}"),
            ));
        }
        let ticks = ((until - self.t_end()) / step).ceil();
        if ticks > MAX_TICKS as f64 {
            return Err(invalid(
                &self.file,
                "end.hold_until",
                format!("{until:?} with a hold step of {step:e} gives {ticks:e} hold ticks; at most {MAX_TICKS} are supported (give a coarser end.hold_step)"),
            ));
        }
        Ok(())
    }

    /// The spacing in `t` of the last tick before `t_end`.
    fn spacing_at_end(&self) -> f64 {
        let (clock, t_end) = (self.clock(), self.t_end());
        let s = &self.spec.schedule;
        let h = Schedule::largest_step(&clock, t_end, s.max_step, s.spacing);
        t_end - clock.t_of_s(clock.s_of_t(t_end) - h)
    }

    /// `t_end` and `mu(t_end)` when the run holds after `t_end`.
    pub fn hold_from(&self) -> Option<(f64, f64)> {
        (self.spec.end.policy == EndPolicy::Hold)
            .then(|| (self.t_end(), self.horizon().mu(self.t_end())))
    }

    fn too_many_ticks(&self, ticks: f64) -> ScenarioError {
        let s = &self.spec.schedule;
        invalid(
            &self.file,
            "schedule.max_step",
            format!(
                "{:?} gives {ticks:e} ticks to t_end = {:?}; at most {MAX_TICKS} are supported (use a larger step or a larger end.eps)",
                s.max_step,
                self.t_end()
            ),
        )
    }

    /// Prescribed time and initial time.
    pub fn horizon(&self) -> Horizon {
        Horizon {
            big_t: self.spec.big_t,
            t0: self.spec.t0,
        }
    }

    /// The generator's natural clock.
    pub fn clock(&self) -> NaturalClock {
        NaturalClock {
            alpha: self.spec.gains.alpha,
            horizon: self.horizon(),
        }
    }

    /// `t_end = min(t0 + T (1 - eps), time where mu = mu_max)`.
    pub fn t_end(&self) -> f64 {
        let h = self.horizon();
        let by_eps = h.t0 + h.big_t * (1.0 - self.spec.end.eps);
        match self.spec.end.mu_max {
            Some(mu_max) => by_eps.min(h.t_of_mu(mu_max)),
            None => by_eps,
        }
    }

    /// The number of ticks a run is expected to make, for progress displays: the schedule's
    /// length, or for an adaptive schedule the fewest it can make (every step `max_step`).
    pub fn expected_ticks(&self) -> usize {
        let s = &self.spec.schedule;
        match s.spacing {
            Spacing::Adaptive => {
                Schedule::tick_count(&self.clock(), self.t_end(), s.max_step, s.spacing) as usize
            }
            _ => self.schedule().len(),
        }
    }

    /// The tick schedule; with `end.policy = "hold"` the hold ticks follow the generator's.
    pub fn schedule(&self) -> Schedule {
        if let Some(control) = self.spec.schedule.step_control() {
            return Schedule::adaptive(&self.clock(), self.t_end(), control);
        }
        let mut schedule = Schedule::build(
            &self.clock(),
            self.t_end(),
            self.spec.schedule.max_step,
            self.spec.schedule.spacing,
        );
        if let Some(until) = self.spec.end.hold_until {
            if self.spec.end.policy == EndPolicy::Hold {
                let step = self.spec.end.hold_step.unwrap_or(self.spacing_at_end());
                schedule
                    .ticks
                    .extend(self.hold_ticks(schedule.ticks.len() as u64, until, step));
            }
        }
        schedule
    }

    /// The hold phase's ticks from `t_end` to `until`, numbered from `first`: `h = 0` (the
    /// generator stands still), `s = s(t_end)`, `mu = mu(t_end)` (the gains are frozen), equal
    /// steps of at most `step` in `t`, the last ending exactly at `until`.
    fn hold_ticks(&self, first: u64, until: f64, step: f64) -> Vec<Tick> {
        let t_end = self.t_end();
        let n = ((until - t_end) / step).ceil().max(1.0) as u64;
        let dt = (until - t_end) / n as f64;
        let (s, mu) = (self.clock().s_of_t(t_end), self.horizon().mu(t_end));
        (0..n)
            .map(|j| Tick {
                k: first + j,
                t: t_end + j as f64 * dt,
                t_next: if j + 1 == n {
                    until
                } else {
                    t_end + (j + 1) as f64 * dt
                },
                s,
                h: 0.0,
                mu,
            })
            .collect()
    }

    /// The plain parameter values of agent `private.id`'s engine: its private file, its place
    /// in the topology and the public gains, clock and tolerances.
    pub fn agent_params(&self, private: &PrivateSpec) -> Result<AgentParams, ScenarioError> {
        let index = self.topology.index_of(private.id).ok_or_else(|| {
            invalid(
                &self.private_file(private.id),
                "id",
                format!("agent {} is not in the topology", private.id),
            )
        })?;
        Ok(AgentParams {
            id: private.id,
            index,
            neighbours: self.topology.neighbours(index).to_vec(),
            scheme: self.spec.schedule.scheme,
            objective: private.objective.clone(),
            varpi0: private.generator.varpi0.clone(),
            p0: private.generator.p0.clone(),
            plant: private.plant.clone(),
            controller: private.controller.clone(),
            loop_gains: self.spec.gains.loop_gains(),
            clock: self.clock(),
            t0: self.spec.t0,
            hold_from: self.hold_from().map(|(t, _)| t),
            stiff: StiffOptions {
                rtol: self.spec.tracking.rtol.into(),
                atol: self.spec.tracking.atol.into(),
                ..StiffOptions::default()
            },
            step_tolerance: self.spec.schedule.step_tolerance(),
        })
    }

    /// Path of agent `id`'s private file.
    pub fn private_file(&self, id: u32) -> PathBuf {
        self.dir
            .join(&self.spec.private_dir)
            .join(format!("agent-{id}.toml"))
    }

    /// Load and validate agent `id`'s private file (the only private file agent `id` reads).
    /// A missing file of an agent that the topology lists is reported as
    /// [`ScenarioError::AgentsDiffer`], with both lists of ids.
    pub fn load_private(&self, id: u32) -> Result<PrivateSpec, ScenarioError> {
        let file = self.private_file(id);
        let text = match std::fs::read_to_string(&file) {
            Ok(text) => text,
            Err(cause) => return Err(self.unreadable_private(id, file, cause)),
        };
        self.parse_private(&file, id, &text)
    }

    /// The directory of the private files.
    pub fn private_dir(&self) -> PathBuf {
        self.dir.join(&self.spec.private_dir)
    }

    /// The ids of the private files present in the private directory (`agent-<id>.toml`),
    /// sorted: the scenario's agents.
    pub fn private_ids(&self) -> std::io::Result<Vec<u32>> {
        let mut ids: Vec<u32> = std::fs::read_dir(self.private_dir())?
            .flatten()
            .filter_map(|e| agent_id_of_file_name(e.file_name().to_str()?))
            .collect();
        ids.sort_unstable();
        Ok(ids)
    }

    /// The error for agent `id`'s private file that cannot be read: the topology's and the
    /// scenario's agents differ if the file is missing and the private directory can be listed.
    fn unreadable_private(&self, id: u32, file: PathBuf, cause: std::io::Error) -> ScenarioError {
        let listed = match self.private_ids() {
            Ok(ids) if cause.kind() == std::io::ErrorKind::NotFound && !ids.contains(&id) => ids,
            _ => return ScenarioError::Io { file, cause },
        };
        let topology_ids = self.topology.agents().to_vec();
        let mut only_in_topology: Vec<u32> = topology_ids
            .iter()
            .copied()
            .filter(|i| !listed.contains(i))
            .collect();
        only_in_topology.sort_unstable();
        let only_in_scenario = listed
            .iter()
            .copied()
            .filter(|i| !topology_ids.contains(i))
            .collect();
        ScenarioError::AgentsDiffer(Box::new(AgentsDiffer {
            file,
            cause,
            topology_file: self.topology_file.clone(),
            topology_ids,
            private_dir: self.private_dir(),
            scenario_ids: listed,
            only_in_topology,
            only_in_scenario,
        }))
    }

    /// Parse and validate the text of agent `id`'s private file against this scenario; `file`
    /// names it in errors. A data family's data file is read here, relative to `file`.
    pub fn parse_private(
        &self,
        file: &Path,
        id: u32,
        text: &str,
    ) -> Result<PrivateSpec, ScenarioError> {
        let private: PrivateSpec = match data_family(text) {
            Some(_) => {
                let written: DataPrivateFile = parse(file, text)?;
                let public = PublicContext {
                    file: &self.file,
                    dimension: self.spec.dimension,
                    features: self.spec.features.as_ref(),
                };
                PrivateSpec {
                    id: written.id,
                    objective: data_spec::load(file, text, &written.objective, &public)?,
                    generator: written.generator,
                    plant: written.plant,
                    controller: written.controller,
                }
            }
            None => parse(file, text)?,
        };
        let mut private = private;
        derive_initial_output(&mut private);
        self.validate_private(file, id, &private)?;
        Ok(private)
    }

    /// Load every agent's private file (after-run analysis and the in-process simulator only),
    /// and check that the initial `p_i` sum to zero.
    pub fn load_all_private(&self) -> Result<Vec<PrivateSpec>, ScenarioError> {
        let all: Vec<PrivateSpec> = self
            .topology
            .agents()
            .iter()
            .map(|&id| self.load_private(id))
            .collect::<Result<_, _>>()?;
        let m = self.spec.dimension;
        for c in 0..m {
            let sum: f64 = all.iter().map(|a| a.generator.p0[c]).sum();
            let scale: f64 = all
                .iter()
                .map(|a| a.generator.p0[c].abs())
                .sum::<f64>()
                .max(1.0);
            if sum.abs() > 1e-9 * scale {
                return Err(invalid(
                    &self.dir.join(&self.spec.private_dir),
                    format!("generator.p0[{c}]"),
                    format!("the initial p_i must sum to zero over all agents (Proposition prop:sol); component {c} sums to {sum:e}"),
                ));
            }
        }
        Ok(all)
    }

    fn validate_private(&self, file: &Path, id: u32, p: &PrivateSpec) -> Result<(), ScenarioError> {
        let m = self.spec.dimension;
        if p.id != id {
            return Err(invalid(
                file,
                "id",
                format!("is {} but the file belongs to agent {id}", p.id),
            ));
        }
        p.objective
            .validate(m)
            .map_err(|e| invalid(file, format!("objective.{}", e.field), e.problem))?;
        check_vec(file, "generator.varpi0", &p.generator.varpi0, m)?;
        check_vec(file, "generator.p0", &p.generator.p0, m)?;
        p.plant
            .validate(m)
            .map_err(|e| invalid(file, format!("plant.{}", e.field), e.problem))?;
        p.controller
            .validate(p.plant.order())
            .map_err(|e| invalid(file, format!("controller.{}", e.field), e.problem))?;
        check_initial_output(file, p)?;
        let g = &self.spec.gains;
        let need = |gain: Option<GainFn>, name: &str| match gain {
            Some(_) => Ok(()),
            None => Err(invalid(
                &self.file,
                format!("gains.{name}"),
                format!("agent {id}'s controller needs this gain function"),
            )),
        };
        match (&p.plant, &p.controller) {
            (Plant::None, Controller::None) => {}
            (Plant::Chain { .. } | Plant::EulerLagrange2Link { .. }, Controller::RobustSliding { .. }) => {
                need(g.alpha_x, "alpha_x")?;
                need(g.alpha_s, "alpha_s")?;
            }
            (Plant::StrictFeedback { .. }, Controller::AdaptiveBackstepping { .. }) => need(g.alpha_xi, "alpha_xi")?,
            _ => return Err(invalid(file, "controller.design", "does not fit the plant model (none/none, chain or euler-lagrange-2link with robust-sliding, strict-feedback with adaptive-backstepping)")),
        }
        Ok(())
    }
}

/// A formation objective without `initial_output` takes the plant's `x0[0]`, the robot's
/// actual `y_i(t0)` that the paper's `f_i` uses.
fn derive_initial_output(p: &mut PrivateSpec) {
    if let Objective::Formation { initial_output, .. } = &mut p.objective {
        if initial_output.is_empty() {
            if let Some(y0) = p.plant.x0().first() {
                *initial_output = y0.clone();
            }
        }
    }
}

/// A formation objective's `initial_output` must be the plant's `x0[0]`: the paper's `f_i`
/// uses the robot's actual `y_i(t0)`, so editing one without the other would silently change
/// the problem.
fn check_initial_output(file: &Path, p: &PrivateSpec) -> Result<(), ScenarioError> {
    let Objective::Formation { initial_output, .. } = &p.objective else {
        return Ok(());
    };
    match p.plant.x0().first() {
        Some(y0) if y0 != initial_output => Err(invalid(
            file,
            "objective.initial_output",
            format!(
                "is {initial_output:?} but plant.x0[0], the robot's initial output y(t0), is {y0:?}: the formation objective uses the robot's actual y(t0); make them equal, or leave objective.initial_output out to take plant.x0[0]"
            ),
        )),
        _ => Ok(()),
    }
}

/// The agent id of a private file's name `agent-<id>.toml` (the id written as
/// [`Scenario::private_file`] writes it), if it is one.
fn agent_id_of_file_name(name: &str) -> Option<u32> {
    let digits = name.strip_prefix("agent-")?.strip_suffix(".toml")?;
    let id: u32 = digits.parse().ok()?;
    (id.to_string() == digits).then_some(id)
}

fn validate_public(file: &Path, s: &PublicSpec) -> Result<(), ScenarioError> {
    if s.dimension == 0 || s.dimension > dptco_engine::MAX_DIMENSION {
        return Err(invalid(
            file,
            "dimension",
            format!("must be between 1 and {}", dptco_engine::MAX_DIMENSION),
        ));
    }
    if !(s.big_t.is_finite() && s.big_t > 0.0) {
        return Err(invalid(file, "T", "must be finite and positive"));
    }
    if !s.t0.is_finite() {
        return Err(invalid(file, "t0", "must be finite"));
    }
    if !(s.end.eps > 0.0 && s.end.eps < 1.0) {
        return Err(invalid(
            file,
            "end.eps",
            format!("must lie in (0, 1), got {}", s.end.eps),
        ));
    }
    if let Some(mu_max) = s.end.mu_max {
        if !(mu_max.is_finite() && mu_max > 1.0 / s.big_t) {
            return Err(invalid(
                file,
                "end.mu_max",
                "must be finite and above mu(t0) = 1/T",
            ));
        }
    }
    if !(s.schedule.max_step.is_finite() && s.schedule.max_step > 0.0) {
        return Err(invalid(
            file,
            "schedule.max_step",
            "must be finite and positive",
        ));
    }
    validate_step_tolerance(file, s)?;
    if !s.gains.alpha.is_class_k_infinity() {
        return Err(invalid(
            file,
            "gains.alpha",
            format!(
                "{} is not a class K-infinity function",
                s.gains.alpha.describe()
            ),
        ));
    }
    for (name, g) in [("alpha_x", s.gains.alpha_x), ("alpha_xi", s.gains.alpha_xi)] {
        if let Some(g) = g {
            if !g.is_class_k_infinity() {
                return Err(invalid(
                    file,
                    format!("gains.{name}"),
                    format!("{} is not a class K-infinity function", g.describe()),
                ));
            }
        }
    }
    if let Some(g) = s.gains.alpha_s {
        g.check_parameters()
            .map_err(|p| invalid(file, "gains.alpha_s", p.to_string()))?;
    }
    if !(s.tracking.rtol > 0.0
        && s.tracking.rtol < 1.0
        && s.tracking.atol > 0.0
        && s.tracking.atol.is_finite())
    {
        return Err(invalid(
            file,
            "tracking.rtol",
            "rtol must lie in (0, 1) and atol be finite and positive",
        ));
    }
    if !(s.privacy.mask_scale.is_finite() && s.privacy.mask_scale > 0.0) {
        return Err(invalid(
            file,
            "privacy.mask_scale",
            format!("must be finite and positive, got {}", s.privacy.mask_scale),
        ));
    }
    if let Some(features) = &s.features {
        features
            .check()
            .map_err(|(field, problem)| invalid(file, field, problem))?;
    }
    if s.runtime.stage_timeout_ms == 0 || s.runtime.connect_timeout_ms == 0 {
        return Err(invalid(
            file,
            "runtime.stage_timeout_ms",
            "deadlines must be positive",
        ));
    }
    if !(100..=600_000).contains(&s.runtime.zenoh_lease_ms) {
        return Err(invalid(
            file,
            "runtime.zenoh_lease_ms",
            format!(
                "must be 100 to 600000 milliseconds, got {}",
                s.runtime.zenoh_lease_ms
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn private_file_names_give_agent_ids() {
        assert_eq!(agent_id_of_file_name("agent-1.toml"), Some(1));
        assert_eq!(
            agent_id_of_file_name("agent-4294967295.toml"),
            Some(u32::MAX)
        );
        for other in [
            "agent-01.toml",
            "agent-+1.toml",
            "agent-.toml",
            "agent-1.toml.bak",
            "agent-x.toml",
            "Agent-1.toml",
            "agent-4294967296.toml",
        ] {
            assert_eq!(agent_id_of_file_name(other), None, "{other}");
        }
    }

    /// A scenario for agents 1-3 under a topology with ids [1, 9, 2]: the missing file is
    /// named, with both lists and their differences; the listing ignores other files.
    #[test]
    fn a_topology_with_other_ids_than_the_private_files_is_named() {
        let dir = std::env::temp_dir().join(format!("dptco-ids-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("private")).unwrap();
        for name in ["agent-3.toml", "agent-1.toml", "agent-2.toml", "notes.txt"] {
            std::fs::write(dir.join("private").join(name), "").unwrap();
        }
        let topology = topology::parse(
            "name = \"t\"\nagents = [1, 9, 2]\nedges = [[1, 9], [9, 2]]\n",
            "t.toml",
        )
        .unwrap();
        let text = "name = \"s\"\ntopology = \"t.toml\"\ndimension = 1\nT = 1.0\n[gains]\nalpha = { family = \"linear\", k = 10.0 }\n";
        let scenario = Scenario {
            dir: dir.clone(),
            file: dir.join(PUBLIC_FILE),
            spec: parse_public(&dir.join(PUBLIC_FILE), text).unwrap(),
            topology_file: dir.join("t.toml"),
            topology,
        };
        assert_eq!(scenario.private_ids().unwrap(), vec![1, 2, 3]);
        let err = scenario.load_private(9).unwrap_err();
        assert!(matches!(err, ScenarioError::AgentsDiffer(_)), "{err:?}");
        let text = err.to_string();
        let file = dir.join("private/agent-9.toml");
        for words in [
            format!("{}: cannot read", file.display()),
            "the topology's agent ids and the scenario's agents differ".to_owned(),
            format!("{} lists [1, 9, 2]", dir.join("t.toml").display()),
            format!(
                "{} has private files for [1, 2, 3]",
                dir.join("private").display()
            ),
            "only in the topology: [9]; only in the scenario: [3]".to_owned(),
        ] {
            assert!(text.contains(&words), "{words:?} not in {text}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
