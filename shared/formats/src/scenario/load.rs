//! Reading the files: the public file with its command-line [`Overrides`] and its topology,
//! each agent's private file (a data family's data file with it), and the listing of the
//! private directory.

use super::error::{invalid, AgentsDiffer, ScenarioError};
use super::spec::{data_family, DataPrivateFile, PrivateSpec, PublicSpec};
use super::validate::validate_public;
use super::{Scenario, PUBLIC_FILE};
use crate::data_spec::{self, PublicContext};
use crate::privacy_spec::PrivacyMode;
use crate::topology::{self, Topology};
use dptco_engine::clock::Spacing;
use dptco_engine::generator::Scheme;
use dptco_engine::objective::Objective;
use std::path::{Path, PathBuf};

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

impl Overrides {
    /// Writes the given fields into `spec` (the topology file is chosen by [`Scenario::load`]).
    fn apply(&self, spec: &mut PublicSpec) {
        if let Some(e) = self.eps {
            spec.end.eps = e;
        }
        if let Some(m) = self.mu_max {
            spec.end.mu_max = Some(m);
        }
        if let Some(t) = self.big_t {
            spec.big_t = t;
        }
        if let Some(h) = self.max_step {
            spec.schedule.max_step = h;
        }
        if let Some(s) = self.scheme {
            spec.schedule.scheme = s;
        }
        if let Some(s) = self.spacing {
            spec.schedule.spacing = s;
        }
        if let Some(r) = self.rtol {
            spec.schedule.rtol = Some(r);
        }
        if let Some(mode) = self.privacy {
            spec.privacy.mode = mode;
        }
        if let Some(scale) = self.mask_scale {
            spec.privacy.mask_scale = scale;
        }
    }
}

fn read(file: &Path) -> Result<String, ScenarioError> {
    std::fs::read_to_string(file).map_err(|cause| ScenarioError::Io {
        file: file.to_path_buf(),
        cause,
    })
}

/// `text` as a `T`; a parser's error names `file`.
fn parse<T: serde::de::DeserializeOwned>(file: &Path, text: &str) -> Result<T, ScenarioError> {
    toml::from_str(text).map_err(|cause| ScenarioError::Parse {
        file: file.to_path_buf(),
        cause: Box::new(cause),
    })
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
        overrides.apply(&mut spec);
        validate_public(&file, &spec)?;
        let topology_file = match &overrides.topology {
            Some(p) => p.clone(),
            None => dir.join(&spec.topology),
        };
        let topology = topology::load(&topology_file)?;
        check_agent_count(&file, &spec, &topology_file, &topology)?;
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
        self.check_p0_sum(&all)?;
        Ok(all)
    }
}

/// Refuses a topology with another number of agents than the public file's `agents`.
fn check_agent_count(
    file: &Path,
    spec: &PublicSpec,
    topology_file: &Path,
    topology: &Topology,
) -> Result<(), ScenarioError> {
    match spec.agents {
        Some(n) if topology.n() != n => Err(invalid(
            topology_file,
            "agents",
            format!(
                "the topology has {} agents but scenario {} is written for {n}",
                topology.n(),
                file.display()
            ),
        )),
        _ => Ok(()),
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

/// The agent id of a private file's name `agent-<id>.toml` (the id written as
/// [`Scenario::private_file`] writes it), if it is one.
pub(super) fn agent_id_of_file_name(name: &str) -> Option<u32> {
    let digits = name.strip_prefix("agent-")?.strip_suffix(".toml")?;
    let id: u32 = digits.parse().ok()?;
    (id.to_string() == digits).then_some(id)
}
