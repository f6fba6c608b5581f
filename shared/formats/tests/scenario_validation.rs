//! Invalid scenario and private files are refused with a message naming the file and the
//! field.

#[allow(dead_code)]
#[path = "../../../tests/src/files.rs"]
mod files;

use dptco_formats::scenario::{Overrides, Scenario, ScenarioError};
use files::*;
use std::path::Path;

/// Assert that `err`'s message names `file` and `field`, and contains each of `words`.
fn assert_names(err: &ScenarioError, file: &Path, field: &str, words: &[&str]) {
    let message = err.to_string();
    assert!(
        message.contains(&file.display().to_string()),
        "the message must name {}: {message}",
        file.display()
    );
    assert!(
        message.contains(field),
        "the message must name the field {field}: {message}"
    );
    for w in words {
        assert!(
            message.contains(w),
            "the message must mention {w}: {message}"
        );
    }
}

/// Load a scratch scenario that must be refused.
fn refused(dir: &Path, overrides: &Overrides) -> ScenarioError {
    Scenario::load(dir, overrides).expect_err("the scenario must be refused")
}

/// Load every private file of a scratch scenario, which must be refused.
fn privates_refused(dir: &Path) -> ScenarioError {
    load(dir, &Overrides::default())
        .load_all_private()
        .expect_err("the private files must be refused")
}

#[test]
fn the_unedited_copies_load() {
    for name in ["paper-example1", "paper-example2", "quadratic-ring6"] {
        let dir = scenario_copy(name, "validation");
        let scenario = load(&dir, &Overrides::default());
        assert_eq!(scenario.load_all_private().expect("private files").len(), 6);
    }
}

#[test]
fn a_negative_prescribed_time_is_refused() {
    let dir = scenario_copy("quadratic-ring6", "validation");
    let file = dir.join("scenario.toml");
    edit(&file, "T = 1.0", "T = -1.0");
    let err = refused(&dir, &Overrides::default());
    assert_names(&err, &file, "`T`", &["positive"]);
    // The same value given as an override.
    let dir = scenario_copy("quadratic-ring6", "validation");
    let err = refused(
        &dir,
        &Overrides {
            big_t: Some(-1.0),
            ..Overrides::default()
        },
    );
    assert_names(&err, &dir.join("scenario.toml"), "`T`", &[]);
}

#[test]
fn an_end_fraction_outside_zero_one_is_refused() {
    let dir = scenario_copy("paper-example2", "validation");
    let file = dir.join("scenario.toml");
    edit(&file, "eps = 1e-3", "eps = 1.5");
    let err = refused(&dir, &Overrides::default());
    assert_names(&err, &file, "`end.eps`", &["1.5"]);
    let dir = scenario_copy("paper-example2", "validation");
    let err = refused(&dir, &eps(0.0));
    assert_names(&err, &dir.join("scenario.toml"), "`end.eps`", &[]);
}

#[test]
fn a_matrix_that_is_not_positive_definite_is_refused() {
    let dir = scenario_copy("quadratic-ring6", "validation");
    let file = dir.join("private/agent-1.toml");
    edit(
        &file,
        "a = [[2.0, 0.3], [0.3, 1.0]]",
        "a = [[1.0, 2.0], [2.0, 1.0]]",
    );
    let scenario = load(&dir, &Overrides::default());
    let err = scenario.load_private(1).expect_err("a non-PD matrix");
    assert_names(&err, &file, "`objective.a`", &["positive definite"]);
    assert!(
        scenario.load_private(2).is_ok(),
        "other agents are unaffected"
    );
    assert_names(&privates_refused(&dir), &file, "`objective.a`", &[]);
}

#[test]
fn an_asymmetric_matrix_is_refused() {
    let dir = scenario_copy("paper-example2", "validation");
    let file = dir.join("private/agent-1.toml");
    edit(
        &file,
        "p = [[0.8, -0.1], [-0.1, 1.2]]",
        "p = [[0.8, -0.1], [0.1, 1.2]]",
    );
    assert_names(
        &privates_refused(&dir),
        &file,
        "`objective.p`",
        &["symmetric"],
    );
}

#[test]
fn a_missing_private_file_is_refused() {
    let dir = scenario_copy("quadratic-ring6", "validation");
    let file = dir.join("private/agent-3.toml");
    std::fs::remove_file(&file).expect("remove a private file");
    let err = privates_refused(&dir);
    // The topology lists agent 3, the private directory has no file for it.
    assert!(matches!(err, ScenarioError::AgentsDiffer(_)), "{err:?}");
    assert_names(
        &err,
        &file,
        "cannot read",
        &[
            "the topology's agent ids and the scenario's agents differ",
            "has private files for [1, 2, 4, 5, 6]",
            "only in the topology: [3]; only in the scenario: []",
        ],
    );
}

#[test]
fn an_unknown_objective_family_is_refused() {
    let dir = scenario_copy("quadratic-ring6", "validation");
    let file = dir.join("private/agent-2.toml");
    edit(&file, "family = \"quadratic\"", "family = \"cubic\"");
    let err = privates_refused(&dir);
    assert!(matches!(err, ScenarioError::Parse { .. }), "{err:?}");
    assert_names(&err, &file, "family", &["cubic", "quadratic"]);
}

#[test]
fn a_dimension_mismatch_is_refused() {
    // The public dimension disagrees with every private file.
    let dir = scenario_copy("quadratic-ring6", "validation");
    edit(&dir.join("scenario.toml"), "dimension = 2", "dimension = 3");
    let err = privates_refused(&dir);
    assert_names(
        &err,
        &dir.join("private/agent-1.toml"),
        "`objective.a`",
        &["3x3"],
    );
    // One private vector has the wrong length.
    let dir = scenario_copy("quadratic-ring6", "validation");
    let file = dir.join("private/agent-4.toml");
    edit(&file, "b = [0.0, 2.5]", "b = [0.0, 2.5, 1.0]");
    assert_names(
        &privates_refused(&dir),
        &file,
        "`objective.b`",
        &["length 3"],
    );
    let dir = scenario_copy("paper-example1", "validation");
    let file = dir.join("private/agent-5.toml");
    edit(&file, "varpi0 = [1.0, 1.0]", "varpi0 = [1.0]");
    assert_names(
        &privates_refused(&dir),
        &file,
        "`generator.varpi0`",
        &["length 1"],
    );
    // The 2-link arm needs dimension 2.
    let dir = scenario_copy("paper-example1", "validation");
    let file = dir.join("private/agent-2.toml");
    edit(
        &file,
        "x0 = [[2.0, 2.0], [1.0, 1.0]]",
        "x0 = [[2.0, 2.0], [1.0]]",
    );
    assert_names(&privates_refused(&dir), &file, "`plant.x0`", &["block 1"]);
}

#[test]
fn initial_p_must_sum_to_zero() {
    let dir = scenario_copy("quadratic-ring6", "validation");
    let file = dir.join("private/agent-1.toml");
    edit(&file, "p0 = [0.0, 0.0]", "p0 = [1.0, 0.0]");
    let scenario = load(&dir, &Overrides::default());
    assert!(scenario.load_private(1).is_ok(), "one file alone is valid");
    let err = scenario
        .load_all_private()
        .expect_err("p0 does not sum to zero");
    assert_names(&err, &dir.join("private"), "`generator.p0[0]`", &["sum"]);
}

#[test]
fn a_generator_gain_that_is_not_class_k_infinity_is_refused() {
    let original = "alpha = { family = \"linear\", k = 10.0 }";
    for (gain, words) in [
        (
            "alpha = { family = \"exp\", k = 1.0 }",
            ["exp(1 mu)", "K-infinity"],
        ),
        (
            "alpha = { family = \"linear\", k = -1.0 }",
            ["-1 mu", "K-infinity"],
        ),
        (
            "alpha = { family = \"power\", k = 1.0, p = 0.0 }",
            ["mu^0", "K-infinity"],
        ),
    ] {
        let dir = scenario_copy("paper-example1", "validation");
        let file = dir.join("scenario.toml");
        edit(&file, original, gain);
        let err = refused(&dir, &Overrides::default());
        assert_names(&err, &file, "`gains.alpha`", &words);
    }
    // Section V's alpha_x must be class K-infinity too; alpha_s = exp(mu) is allowed.
    let dir = scenario_copy("paper-example1", "validation");
    let file = dir.join("scenario.toml");
    edit(
        &file,
        "alpha_x = { family = \"linear\", k = 1.0 }",
        "alpha_x = { family = \"exp\", k = 1.0 }",
    );
    assert_names(
        &refused(&dir, &Overrides::default()),
        &file,
        "`gains.alpha_x`",
        &[],
    );
}

#[test]
fn a_controller_needing_a_missing_gain_is_refused() {
    let dir = scenario_copy("paper-example2", "validation");
    let file = dir.join("scenario.toml");
    edit(
        &file,
        "alpha_xi = { family = \"power\", k = 1.0, p = 1.5 }",
        "",
    );
    assert_names(&privates_refused(&dir), &file, "`gains.alpha_xi`", &[]);
}

/// `qss_ratio` below `1e18` would let the quasi-steady switch neglect a term that `f64`
/// resolves (relative size `1/qss_ratio` against `epsilon = 2.2e-16`).
#[test]
fn a_quasi_steady_ratio_that_f64_resolves_is_refused() {
    for q in ["1.0", "1e12", "1e17"] {
        let dir = scenario_copy("paper-example1", "validation");
        let file = dir.join("private/agent-2.toml");
        edit(&file, "psi = 1.0", &format!("psi = 1.0\nqss_ratio = {q}"));
        assert_names(
            &privates_refused(&dir),
            &file,
            "`controller.qss_ratio`",
            &["O(1/qss_ratio)", "2.2e-16", "1e18"],
        );
    }
    let dir = scenario_copy("paper-example1", "validation");
    let file = dir.join("private/agent-2.toml");
    edit(&file, "psi = 1.0", "psi = 1.0\nqss_ratio = 1e18");
    assert!(load(&dir, &Overrides::default()).load_all_private().is_ok());
}

/// A formation objective's `initial_output` must be the plant's `x0[0]`; left out, it is
/// taken from it.
#[test]
fn an_initial_output_other_than_the_plants_x0_is_refused_and_a_missing_one_derived() {
    let dir = scenario_copy("paper-example1", "validation");
    let file = dir.join("private/agent-1.toml");
    edit(
        &file,
        "x0 = [[1.0, 1.0], [1.0, 1.0]]",
        "x0 = [[1.5, 1.0], [1.0, 1.0]]",
    );
    assert_names(
        &privates_refused(&dir),
        &file,
        "`objective.initial_output`",
        &[
            "[1.0, 1.0]",
            "plant.x0[0]",
            "[1.5, 1.0]",
            "leave objective.initial_output out",
        ],
    );

    let dir = scenario_copy("paper-example1", "validation");
    let file = dir.join("private/agent-1.toml");
    edit(&file, "initial_output = [1.0, 1.0]         # y(t0)\n", "");
    edit(
        &file,
        "x0 = [[1.0, 1.0], [1.0, 1.0]]",
        "x0 = [[1.5, 1.0], [1.0, 1.0]]",
    );
    let scenario = load(&dir, &Overrides::default());
    let p = scenario.load_private(1).expect("derived from x0[0]");
    match p.objective {
        dptco_engine::objective::Objective::Formation { initial_output, .. } => {
            assert_eq!(initial_output, vec![1.5, 1.0])
        }
        other => panic!("{other:?}"),
    }
}
