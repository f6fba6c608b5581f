//! `coordinator observe`: one observer's attack on a recording (see PRIVACY.md).
//!
//! The recording is restricted to what the observer sees ([`attack::restrict`]); the attack
//! uses only that and the public scenario (topology, weights, scheme). With `--truth` the
//! target's private file scores the result.

use crate::cli::ObserveArgs;
use anyhow::{bail, Context, Result};
use dptco_formats::recording::Recording;
use dptco_privacy::attack::{self, Quadratic, Reconstruction, ScalarQuadratic, Score, Strategy};
use serde_json::json;

/// Run the attack and print what it found.
pub fn run(args: &ObserveArgs) -> Result<()> {
    let scenario = crate::cli::load_scenario(&args.scenario)?;
    let topo = &scenario.topology;
    let full = Recording::read(&args.recording)?;
    if full.header.agent_ids != topo.agents() {
        bail!(
            "{}: the recording's agents {:?} are not the topology's {:?}",
            args.recording.display(),
            full.header.agent_ids,
            topo.agents()
        );
    }
    if full.header.dimension as usize != scenario.spec.dimension {
        bail!(
            "{}: the recording has dimension {}, the scenario {}",
            args.recording.display(),
            full.header.dimension,
            scenario.spec.dimension
        );
    }
    let seen = attack::restrict(&full, args.view, topo)?;
    let recon = attack::reconstruct(
        &seen,
        topo,
        scenario.spec.schedule.scheme,
        args.target,
        args.stand_in,
    )?;
    let scalar = attack::fit_scalar_quadratic(&recon.points);
    let general = attack::fit_quadratic(&recon.points);
    let score = if args.truth {
        let private = scenario
            .load_private(args.target)
            .context("--truth reads the target's private file")?;
        Some(attack::score(&recon, &full, &private.objective))
    } else {
        None
    };
    if args.json {
        let out = json!({
            "view": args.view.to_string(),
            "target": args.target,
            "strategy": recon.strategy,
            "missing": recon.missing,
            "records_seen": seen.records.len(),
            "records_total": full.records.len(),
            "points": recon.points.len(),
            "fit_scalar": scalar,
            "fit_general": general,
            "score": score,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print!(
            "{}",
            text(args, &seen, &full, &recon, &scalar, &general, &score)
        );
    }
    Ok(())
}

fn vector(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|x| format!("{x:+.10}")).collect();
    format!("[{}]", parts.join(", "))
}

fn text(
    args: &ObserveArgs,
    seen: &Recording,
    full: &Recording,
    recon: &Reconstruction,
    scalar: &Option<ScalarQuadratic>,
    general: &Option<Quadratic>,
    score: &Option<Score>,
) -> String {
    let mut s = format!(
        "observer {} attacks agent {}: sees {} of {} records\n",
        args.view,
        args.target,
        seen.records.len(),
        full.records.len()
    );
    let strategy = match recon.strategy {
        Strategy::Exact => "exact algebra on the RK stages (every neighbour seen)".to_string(),
        Strategy::StandIn(stand_in) => format!(
            "neighbours {:?} unseen, replaced by stand-in {:?}",
            recon.missing, stand_in
        ),
        Strategy::Blind => "no varpi of the target seen: guesses a zero gradient".to_string(),
    };
    s.push_str(&format!("strategy: {strategy}\n"));
    s.push_str(&format!(
        "gradient estimated at {} stage points\n",
        recon.points.len()
    ));
    if let Some(f) = scalar {
        s.push_str(&format!(
            "fit a ||z - b||^2:     a = {:.10}, b = {}\n",
            f.a,
            vector(&f.b)
        ));
    }
    if let Some(f) = general {
        let rows: Vec<String> = f.a.iter().map(|r| vector(r)).collect();
        s.push_str(&format!(
            "fit (z-b)' A (z-b):    A = [{}], b = {}\n",
            rows.join(", "),
            vector(&f.b)
        ));
    }
    if let Some(sc) = score {
        s.push_str(&format!(
            "truth: gradient error {:.3e} (max norm ratio), {:.3e} (rms) over {} points\n",
            sc.gradient_error, sc.gradient_error_rms, sc.points
        ));
        if let (Some(b), Some(e), Some(err)) = (&sc.b_true, &sc.b_estimate, sc.b_error) {
            s.push_str(&format!(
                "truth: b = {}, estimate {}, error {err:.3e}\n",
                vector(b),
                vector(e)
            ));
        }
        if let (Some(a), Some(e)) = (sc.a_true, sc.a_estimate) {
            s.push_str(&format!("truth: a = {a:.10}, estimate {e:.10}\n"));
        }
    }
    s
}
