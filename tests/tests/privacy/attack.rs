//! What an observer of the wire learns of the agents' private objectives, on real multi-process
//! runs of `quadratic-scalar-ring6` (objectives `a_i ||z - b_i||^2` on the ring of six)
//! recorded with `launch --record`. The attacks are those of `dptco_privacy::attack` (also
//! `coordinator observe`); the truth comes from the private files and the agents' own
//! trajectory files, which no observer reads.
//!
//! * Plain mode: the observer of every service (c) reconstructs `grad f_i` along the run to
//!   within 1e-6 relative and recovers every `a_i` and `b_i`; the coordinator (a) sees no
//!   `varpi` and a single neighbour (b) misses the target's other neighbour: their best
//!   attempts are off by more than 10 %. Both neighbours of `i` together reconstruct like (c).
//! * Masked mode: the run reaches the plain run's optimum to within 1e-10, in as many rounds;
//!   observer (c) still gets every `a_i`, but its `b_i` is off by exactly `p_i(t0) / (2 a_i)`,
//!   the size of the masks (scale 50, more than 10 times the spread of the `b_i`).
//!
//! Run with `--nocapture` to see the numbers.

use dptco_engine::objective::Objective;
use dptco_formats::recording::{Recording, FILE_NAME};
use dptco_formats::scenario::{Overrides, PrivateSpec, Scenario};
use dptco_privacy::attack::{self, Score, StandIn, Strategy, View};
use dptco_tests::*;
use dptco_wire::message::WireMessage;
use std::path::Path;

const SCENARIO: &str = "quadratic-scalar-ring6";

fn load() -> (Scenario, Vec<PrivateSpec>) {
    load_all(&scenario(SCENARIO), &Overrides::default())
}

/// A recorded multi-process run of the scenario with extra flags.
fn recorded_run(name: &str, extra: &[&str]) -> (std::path::PathBuf, Recording) {
    let out = scratch(name);
    let mut flags = vec!["--record", "--quiet"];
    flags.extend_from_slice(extra);
    let o = launch(&scenario(SCENARIO), &out, &run_id(name), &flags);
    assert!(
        o.status.success(),
        "{name}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let rec = Recording::read(&out.join(FILE_NAME)).expect("recording");
    (out, rec)
}

fn attack_as(
    scn: &Scenario,
    rec: &Recording,
    view: View,
    target: u32,
    stand_in: StandIn,
    objective: &Objective,
) -> (Strategy, Score) {
    let seen = attack::restrict(rec, view, &scn.topology).unwrap();
    let recon = attack::reconstruct(
        &seen,
        &scn.topology,
        scn.spec.schedule.scheme,
        target,
        stand_in,
    )
    .unwrap();
    (recon.strategy, attack::score(&recon, rec, objective))
}

fn quadratic(objective: &Objective) -> (f64, Vec<f64>) {
    match objective {
        Objective::Quadratic { a, b } => (a[0][0], b.clone()),
        other => panic!("not a quadratic: {other:?}"),
    }
}

/// One column group (`varpi`, `p`, ...) of a trajectory row.
fn group(out: &Path, id: u32, prefix: &str, row: Option<usize>) -> Vec<f64> {
    let (header, rows) = csv(out, id);
    let r = &rows[row.unwrap_or(rows.len() - 1)];
    header
        .iter()
        .enumerate()
        .filter(|(_, h)| {
            h.strip_prefix(prefix)
                .is_some_and(|rest| !rest.is_empty() && rest.bytes().all(|b| b.is_ascii_digit()))
        })
        .map(|(j, _)| r[j])
        .collect()
}

/// What the agents `ids` see together: the union of their views.
fn union_view(scn: &Scenario, rec: &Recording, ids: &[u32]) -> Recording {
    let topo = &scn.topology;
    let mut seen: Vec<u32> = Vec::new();
    for &id in ids {
        let j = topo.index_of(id).unwrap();
        seen.push(j as u32);
        seen.extend(topo.neighbours(j).iter().map(|(n, _)| *n as u32));
    }
    let records = rec
        .records
        .iter()
        .filter(|r| match r {
            WireMessage::Estimate { header, .. } => seen.contains(&header.agent),
            WireMessage::PublicKey(key) => seen.contains(&key.agent),
            WireMessage::Tick(_) => true,
            WireMessage::Done(d) => {
                seen.contains(&d.agent) && ids.contains(&topo.agents()[d.agent as usize])
            }
        })
        .cloned()
        .collect();
    Recording {
        header: rec.header.clone(),
        records,
    }
}

fn ticks(rec: &Recording) -> usize {
    rec.records
        .iter()
        .filter(|r| matches!(r, WireMessage::Tick(_)))
        .count()
}

#[test]
fn plain_mode_the_global_observer_reconstructs_and_the_coordinator_and_a_neighbour_do_not() {
    let _serial = serial();
    let (scn, privates) = load();
    let (out, rec) = recorded_run("attack-plain", &[]);
    println!("plain mode, {SCENARIO}: relative gradient error max||g_est - g|| / max||g|| (rms in brackets)");
    println!(" agent | (c) all              b error   a error | (a) coordinator | (b) neighbour: best attempt");
    for (i, private) in privates.iter().enumerate() {
        let (c, a_error) = global_observer_reconstructs(&scn, &rec, private);
        let coord = coordinator_is_blind(&scn, &rec, private);
        let (best, least_rms) = every_single_neighbour_misses(&scn, &rec, i, private);
        both_neighbours_together_reconstruct(&scn, &rec, i, private);
        let (nb, stand_in, s) = best;
        let id = private.id;
        println!(
            " {id:>5} | {:.2e} ({:.1e})  {:.1e}  {a_error:.1e} | {:.2} ({:.2})     | {:.2} ({:.3}) by agent {nb} with {stand_in:?}, b error {:.3}; least rms of all attempts {least_rms:.3}",
            c.gradient_error,
            c.gradient_error_rms,
            c.b_error.unwrap(),
            coord.gradient_error,
            coord.gradient_error_rms,
            s.gradient_error,
            s.gradient_error_rms,
            s.b_error.unwrap()
        );
    }
    let file = out.join(FILE_NAME);
    the_observe_command_gives_the_same_numbers(&scn, &rec, &file, &privates);
    the_observe_command_needs_no_private_file(&scn, &file);
}

/// Observer (c), every service: the exact reconstruction of `private`'s gradient, `a` and `b`;
/// returns its score and the relative error of its `a`.
fn global_observer_reconstructs(
    scn: &Scenario,
    rec: &Recording,
    private: &PrivateSpec,
) -> (Score, f64) {
    let id = private.id;
    let (a, b) = quadratic(&private.objective);
    let (strategy, c) = attack_as(
        scn,
        rec,
        View::All,
        id,
        StandIn::default(),
        &private.objective,
    );
    assert_eq!(strategy, Strategy::Exact);
    assert!(c.points >= 8000, "agent {id}: {} points", c.points);
    assert!(c.gradient_error < 1e-6, "agent {id}: {c:?}");
    assert!(
        c.b_error.unwrap() < 1e-6,
        "agent {id}: b {:?} vs {b:?}",
        c.b_estimate
    );
    let a_error = (c.a_estimate.unwrap() - a).abs() / a;
    assert!(a_error < 1e-6, "agent {id}: a {:?} vs {a}", c.a_estimate);
    (c, a_error)
}

/// Observer (a): the coordinator sees no varpi; its best attempt is the zero gradient, b = 0.
fn coordinator_is_blind(scn: &Scenario, rec: &Recording, private: &PrivateSpec) -> Score {
    let id = private.id;
    let (strategy, coord) = attack_as(
        scn,
        rec,
        View::Coordinator,
        id,
        StandIn::default(),
        &private.objective,
    );
    assert_eq!(strategy, Strategy::Blind);
    assert!(coord.gradient_error >= 0.99, "agent {id}: {coord:?}");
    coord
}

/// Observer (b): each neighbour of agent `i` on the ring, with each stand-in for the unseen
/// other neighbour, is off by more than 10 %; returns the best attempt and the least rms.
fn every_single_neighbour_misses(
    scn: &Scenario,
    rec: &Recording,
    i: usize,
    private: &PrivateSpec,
) -> ((u32, StandIn, Score), f64) {
    let (topo, id) = (&scn.topology, private.id);
    let mut best: Option<(u32, StandIn, Score)> = None;
    let mut least_rms = f64::INFINITY;
    for (j, _) in topo.neighbours(i) {
        let nb = topo.agents()[*j];
        for stand_in in [StandIn::SeenMean, StandIn::Target] {
            let (strategy, s) = attack_as(
                scn,
                rec,
                View::Neighbour(nb),
                id,
                stand_in,
                &private.objective,
            );
            assert_eq!(strategy, Strategy::StandIn(stand_in));
            assert!(
                s.gradient_error > 0.1,
                "agent {id} seen by neighbour {nb} ({stand_in:?}): {s:?}"
            );
            least_rms = least_rms.min(s.gradient_error_rms);
            if best
                .as_ref()
                .is_none_or(|(_, _, b)| s.gradient_error < b.gradient_error)
            {
                best = Some((nb, stand_in, s));
            }
        }
    }
    (best.unwrap(), least_rms)
}

/// Both neighbours of agent `i` together see every neighbour of `i`: they reconstruct like (c).
fn both_neighbours_together_reconstruct(
    scn: &Scenario,
    rec: &Recording,
    i: usize,
    private: &PrivateSpec,
) {
    let topo = &scn.topology;
    let coalition: Vec<u32> = topo
        .neighbours(i)
        .iter()
        .map(|(j, _)| topo.agents()[*j])
        .collect();
    let (strategy, together) = attack_as(
        scn,
        &union_view(scn, rec, &coalition),
        View::All,
        private.id,
        StandIn::default(),
        &private.objective,
    );
    assert_eq!(strategy, Strategy::Exact, "coalition {coalition:?}");
    assert!(
        together.gradient_error < 1e-6 && together.b_error.unwrap() < 1e-6,
        "{together:?}"
    );
}

/// `coordinator observe --view all --truth` on the recording `file` gives the numbers of
/// [`attack_as`].
fn the_observe_command_gives_the_same_numbers(
    scn: &Scenario,
    rec: &Recording,
    file: &Path,
    privates: &[PrivateSpec],
) {
    let o = coordinator(&[
        "observe",
        "--recording",
        file.to_str().unwrap(),
        "--scenario",
        scenario(SCENARIO).to_str().unwrap(),
        "--view",
        "all",
        "--target",
        "3",
        "--truth",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["strategy"], "exact");
    let (_, c) = attack_as(
        scn,
        rec,
        View::All,
        3,
        StandIn::default(),
        &privates[2].objective,
    );
    assert_eq!(
        v["score"]["gradient_error"].as_f64(),
        Some(c.gradient_error)
    );
    assert_eq!(v["fit_scalar"]["a"].as_f64(), c.a_estimate);
}

/// Without `--truth`, `coordinator observe` reads no private file: it works on a public copy
/// of the scenario.
fn the_observe_command_needs_no_private_file(scn: &Scenario, file: &Path) {
    let public = scratch("attack-public").join(SCENARIO);
    std::fs::create_dir_all(&public).unwrap();
    let text = std::fs::read_to_string(&scn.file).unwrap();
    let topology = topo_file_abs(scn);
    std::fs::write(
        public.join("scenario.toml"),
        text.replace("../../topologies/ring6.toml", topology.to_str().unwrap()),
    )
    .unwrap();
    let o = coordinator(&[
        "observe",
        "--recording",
        file.to_str().unwrap(),
        "--scenario",
        public.to_str().unwrap(),
        "--view",
        "neighbour:2",
        "--target",
        "1",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("neighbours [6] unseen"), "{text}");
}

fn topo_file_abs(scn: &Scenario) -> std::path::PathBuf {
    std::fs::canonicalize(&scn.topology_file).unwrap()
}

#[test]
fn masked_mode_keeps_the_optimum_and_the_rounds_and_shifts_every_b_by_its_mask() {
    let _serial = serial();
    let (scn, privates) = load();
    let n = scn.topology.n();
    let m = scn.spec.dimension;
    let scale = scn.spec.privacy.mask_scale;
    // The masks are at least 10 times the spread of the b_i.
    let spread = spread_of_the_b(&privates, m);
    assert!(
        scale >= 10.0 * spread,
        "mask scale {scale} vs spread {spread}"
    );

    let (plain_out, plain) = recorded_run("attack-plain-ref", &[]);
    let (out, masked) = recorded_run("attack-masked", &["--privacy", "masked"]);
    the_key_exchange_adds_no_round(&plain_out, &plain, &out, &masked, n);
    the_optimum_is_the_plain_one(&privates, &plain_out, &out);
    the_simulator_masks_too(&privates, &plain_out);

    // The masks sum to zero and observer (c)'s b is off by p_i(t0) / (2 a) for every agent.
    let p0: Vec<Vec<f64>> = privates
        .iter()
        .map(|p| group(&out, p.id, "p", Some(0)))
        .collect();
    for c in 0..m {
        let sum: f64 = p0.iter().map(|p| p[c]).sum();
        assert!(
            sum.abs() <= 1e-12 * scale,
            "component {c}: the masks sum to {sum:e}"
        );
    }
    println!("masked mode, scale {scale}, spread of the b_i {spread}: observer (c)");
    println!(" agent |    a      a_est | b                  b_est                       b - b_est                  p_i(t0) / (2a)             gradient error");
    let mut largest = 0.0f64;
    for (p, p0) in privates.iter().zip(&p0) {
        largest = largest.max(b_is_off_by_the_mask(&scn, &masked, p, p0, scale));
    }
    // The offsets are of the masks' size, not of the b_i's.
    assert!(
        largest > spread,
        "largest offset {largest} vs spread {spread}"
    );
}

/// The largest spread, over the components, of the agents' `b_i`.
fn spread_of_the_b(privates: &[PrivateSpec], m: usize) -> f64 {
    (0..m)
        .map(|c| {
            let values: Vec<f64> = privates
                .iter()
                .map(|p| quadratic(&p.objective).1[c])
                .collect();
            values.iter().cloned().fold(f64::MIN, f64::max)
                - values.iter().cloned().fold(f64::MAX, f64::min)
        })
        .fold(0.0, f64::max)
}

/// The masked run has the plain run's rounds, clock samples and handshake reports (the key
/// exchange adds no round) and one public key per agent, nothing else more.
fn the_key_exchange_adds_no_round(
    plain_out: &Path,
    plain: &Recording,
    out: &Path,
    masked: &Recording,
    n: usize,
) {
    let (ps, ms) = (summary(plain_out), summary(out));
    assert_eq!(
        ms["scenario_spec"]["privacy"]["mode"], "masked",
        "{}",
        ms["scenario_spec"]
    );
    assert_eq!(ms["rounds"], ps["rounds"]);
    assert_eq!(ms["ticks"], ps["ticks"]);
    assert_eq!(ticks(masked), ticks(plain));
    let done = |rec: &Recording| {
        rec.records
            .iter()
            .filter(|r| matches!(r, WireMessage::Done(_)))
            .count()
    };
    assert_eq!(done(masked), done(plain));
    let keys = masked.public_keys();
    assert_eq!(keys.len(), n);
    assert!(keys.values().all(|k| k.len() == 1));
    assert!(plain.public_keys().is_empty());
    assert_eq!(masked.records.len(), plain.records.len() + n);
}

/// The masked run in `out` ends at the plain run's optimum to within 1e-10.
fn the_optimum_is_the_plain_one(privates: &[PrivateSpec], plain_out: &Path, out: &Path) {
    let mut worst = 0.0f64;
    for p in privates {
        let a = group(plain_out, p.id, "varpi", None);
        let b = group(out, p.id, "varpi", None);
        for (x, y) in a.iter().zip(&b) {
            worst = worst.max((x - y).abs());
        }
    }
    println!("masked mode: largest |varpi_masked - varpi_plain| at the end: {worst:.2e}");
    assert!(worst < 1e-10, "{worst:e}");
}

/// The in-process simulator has the masked mode too: it masks every agent and ends at the
/// plain optimum.
fn the_simulator_masks_too(privates: &[PrivateSpec], plain_out: &Path) {
    let sim = scratch("attack-masked-sim");
    simulate(&scenario(SCENARIO), &sim, &["--privacy", "masked"]);
    for p in privates {
        let a = group(plain_out, p.id, "varpi", None);
        let b = group(&sim, p.id, "varpi", None);
        let p0 = group(&sim, p.id, "p", Some(0));
        assert!(
            p0.iter().any(|x| *x != 0.0),
            "the simulator masked agent {}",
            p.id
        );
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-10, "agent {}: {x} vs {y}", p.id);
        }
    }
}

/// Observer (c) on the masked run gets agent `p`'s `a` but its `b` is off by `p0 / (2 a)`,
/// `p0` being the agent's mask; prints the agent's row and returns the largest offset.
fn b_is_off_by_the_mask(
    scn: &Scenario,
    masked: &Recording,
    p: &PrivateSpec,
    p0: &[f64],
    scale: f64,
) -> f64 {
    let (a, b) = quadratic(&p.objective);
    assert!(
        p0.iter().all(|x| x.abs() <= 2.0 * scale && *x != 0.0),
        "{p0:?}"
    );
    let (strategy, s) = attack_as(
        scn,
        masked,
        View::All,
        p.id,
        StandIn::default(),
        &p.objective,
    );
    assert_eq!(strategy, Strategy::Exact);
    let a_est = s.a_estimate.unwrap();
    assert!(
        (a_est - a).abs() < 1e-6 * a,
        "agent {}: a {a_est} vs {a}",
        p.id
    );
    let offset = s.b_offset.clone().unwrap();
    let predicted: Vec<f64> = p0.iter().map(|x| x / (2.0 * a)).collect();
    let mut largest = 0.0f64;
    for (o, q) in offset.iter().zip(&predicted) {
        assert!(
            (o - q).abs() < 1e-6 * q.abs().max(1.0),
            "agent {}: offset {o} vs {q}",
            p.id
        );
        largest = largest.max(o.abs());
    }
    println!(
        " {:>5} | {a:<5}  {a_est:.6} | [{:+.2}, {:+.2}]     [{:+9.4}, {:+9.4}]   [{:+9.4}, {:+9.4}]   [{:+9.4}, {:+9.4}]   {:.2}",
        p.id, b[0], b[1], s.b_estimate.as_ref().unwrap()[0], s.b_estimate.as_ref().unwrap()[1],
        offset[0], offset[1], predicted[0], predicted[1], s.gradient_error
    );
    assert!(s.gradient_error > 0.1, "agent {}: {s:?}", p.id);
    largest
}
