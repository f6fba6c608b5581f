//! `coordinator scaffold`: write a quadratic scenario for any topology.

use crate::cli::ScaffoldArgs;
use anyhow::{bail, Context, Result};
use dptco_formats::{scaffold, topology};

/// Write the scenario directory.
pub fn run(args: &ScaffoldArgs) -> Result<()> {
    let topo = topology::load(&args.topology)?;
    if args.dimension == 0 || args.dimension > dptco_engine::MAX_DIMENSION {
        bail!(
            "--dimension must be between 1 and {}",
            dptco_engine::MAX_DIMENSION
        );
    }
    if args.out.join("scenario.toml").exists() {
        bail!(
            "{} already holds a scenario; choose another --out",
            args.out.display()
        );
    }
    std::fs::create_dir_all(args.out.join("private"))
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    // The scenario gets its own copy of the topology, so it stays valid wherever it is moved.
    let topology_name = "topology.toml";
    std::fs::write(args.out.join(topology_name), topo.to_toml())?;
    for (path, text) in
        scaffold::quadratic_scenario(&topo, topology_name, args.dimension, args.seed)
    {
        std::fs::write(args.out.join(&path), text)
            .with_context(|| format!("cannot write {path}"))?;
    }
    tracing::info!(agents = topo.n(), out = %args.out.display(), "scaffolded a quadratic scenario");
    Ok(())
}
