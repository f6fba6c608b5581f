//! `coordinator scaffold`: write a quadratic scenario for any topology.

use crate::cli::{BadFlags, ScaffoldArgs};
use anyhow::{Context, Result};
use dptco_formats::{scaffold, topology};
use std::path::{Path, PathBuf};

/// The topology file the scenario gets: its own copy, so it stays valid wherever it is moved.
const TOPOLOGY_NAME: &str = "topology.toml";

/// Write the scenario directory.
pub fn run(args: &ScaffoldArgs) -> Result<()> {
    let topo = topology::load(&args.topology)?;
    if args.dimension == 0 || args.dimension > dptco_engine::MAX_DIMENSION {
        return Err(BadFlags(format!(
            "--dimension must be between 1 and {}",
            dptco_engine::MAX_DIMENSION
        ))
        .into());
    }
    if args.out.join("scenario.toml").exists() {
        if !args.force {
            return Err(BadFlags(format!(
                "{} already holds a scenario; choose another --out, or pass --force to replace it",
                args.out.display()
            ))
            .into());
        }
        let removed = remove_scenario(&args.out)?;
        let private = removed
            .iter()
            .filter(|p| p.parent() != Some(args.out.as_path()))
            .count();
        let public: Vec<String> = removed
            .iter()
            .filter(|p| p.parent() == Some(args.out.as_path()))
            .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .collect();
        tracing::info!(
            out = %args.out.display(),
            "--force: removed the scenario that was there ({}, {private} private agent files)",
            public.join(", ")
        );
    }
    std::fs::create_dir_all(args.out.join("private"))
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    std::fs::write(args.out.join(TOPOLOGY_NAME), topo.to_toml())?;
    for (path, text) in
        scaffold::quadratic_scenario(&topo, TOPOLOGY_NAME, args.dimension, args.seed)
    {
        std::fs::write(args.out.join(&path), text)
            .with_context(|| format!("cannot write {path}"))?;
    }
    tracing::info!(agents = topo.n(), out = %args.out.display(), "scaffolded a quadratic scenario");
    Ok(())
}

/// Removes what a scaffolded scenario consists of from `dir`: `scenario.toml`,
/// `topology.toml` and `private/agent-<id>.toml` (whatever the ids; a scenario of another
/// topology may have had more agents). Anything else stays. Returns the removed files.
fn remove_scenario(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files = vec![dir.join("scenario.toml"), dir.join(TOPOLOGY_NAME)];
    if let Ok(entries) = std::fs::read_dir(dir.join("private")) {
        let mut private: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .and_then(|n| n.strip_prefix("agent-"))
                    .and_then(|n| n.strip_suffix(".toml"))
                    .is_some_and(|id| !id.is_empty() && id.bytes().all(|b| b.is_ascii_digit()))
            })
            .collect();
        private.sort();
        files.extend(private);
    }
    let mut removed = Vec::new();
    for file in files {
        match std::fs::remove_file(&file) {
            Ok(()) => removed.push(file),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e).with_context(|| format!("cannot remove {}", file.display())),
        }
    }
    Ok(removed)
}
