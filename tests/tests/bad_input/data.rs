//! Bad input of the data objectives through the real `coordinator launch` binary: a missing
//! data file, a ragged row, a non-numeric or non-finite cell, a label outside the allowed set,
//! an unknown column, `lambda <= 0` where the data alone are not strongly convex and a feature
//! count that disagrees with the scenario's `dimension`. Each is refused with exit code 2 and
//! a message naming the file, the line and the column, before any process of the run starts.
//! The last case shows that an agent started without the pre-flight check refuses its own bad
//! file the same way.

use dptco_tests::*;
use std::path::Path;

/// Launch `scenario`; it must be refused with every one of `words` in the message.
fn refused(case: &str, scenario: &Path, words: &[&str]) {
    let out = scratch("data-bad-input").join("out");
    let run = run_id("databad");
    let o = launch(scenario, &out, &run, &["--quiet"]);
    assert_refused(&o, case, &out, &run, words);
}

/// Replace line `line` (1-based) of a text file with `text`.
fn set_line(file: &Path, line: usize, text: &str) {
    let old = std::fs::read_to_string(file).unwrap();
    let mut lines: Vec<&str> = old.lines().collect();
    assert!(line <= lines.len(), "{} has no line {line}", file.display());
    lines[line - 1] = text;
    std::fs::write(file, lines.join("\n") + "\n").unwrap();
}

/// Line `line` of a text file.
fn line_of(file: &Path, line: usize) -> String {
    std::fs::read_to_string(file)
        .unwrap()
        .lines()
        .nth(line - 1)
        .unwrap()
        .to_string()
}

/// A fresh copy of a data scenario and the path of its private file or shard `name`.
fn copy(scenario: &str, case: &str, name: &str) -> (std::path::PathBuf, std::path::PathBuf) {
    let dir = scenario_copy(scenario, case);
    let file = dir.join("private").join(name);
    (dir, file)
}

#[test]
fn a_missing_data_file_is_named() {
    let (dir, file) = copy("diabetes-ring6", "data-missing", "agent-3.toml");
    edit(
        &file,
        "data = \"agent-3.csv\"",
        "data = \"agent-3-gone.csv\"",
    );
    refused(
        "missing data file",
        &dir,
        &["private/agent-3-gone.csv: cannot read", "No such file"],
    );
}

#[test]
fn a_ragged_row_names_its_line() {
    let (dir, file) = copy("diabetes-ring6", "data-ragged", "agent-2.csv");
    let row = line_of(&file, 7);
    let short = row.rsplit_once(',').unwrap().0.to_string();
    set_line(&file, 7, &short);
    refused(
        "ragged row",
        &dir,
        &["private/agent-2.csv: line 7: has 10 cells, but the header has 11 columns"],
    );
}

#[test]
fn a_non_numeric_cell_names_its_line_and_column() {
    let (dir, file) = copy("diabetes-ring6", "data-text", "agent-5.csv");
    let row = line_of(&file, 12);
    let cells: Vec<&str> = row.split(',').collect();
    let mut changed = cells.clone();
    changed[2] = "n/a";
    set_line(&file, 12, &changed.join(","));
    refused(
        "non-numeric cell",
        &dir,
        &["private/agent-5.csv: line 12, column 3 (`bmi`): `n/a` is not a number"],
    );
}

#[test]
fn a_non_finite_cell_names_its_line_and_column() {
    let (dir, file) = copy("breast-cancer-ring6", "data-nan", "agent-6.csv");
    let row = line_of(&file, 40);
    let mut cells: Vec<&str> = row.split(',').collect();
    cells[0] = "NaN";
    set_line(&file, 40, &cells.join(","));
    refused(
        "non-finite cell",
        &dir,
        &["private/agent-6.csv: line 40, column 1 (`mean radius`): `NaN` is not finite"],
    );
}

#[test]
fn a_label_outside_the_allowed_set_names_its_line_and_column() {
    let (dir, file) = copy("breast-cancer-ring6", "data-label", "agent-2.csv");
    let row = line_of(&file, 9);
    let (features, _) = row.rsplit_once(',').unwrap();
    set_line(&file, 9, &format!("{features},2"));
    refused(
        "label outside {0, 1}",
        &dir,
        &["private/agent-2.csv: line 9, column 31 (`target`): label 2 is outside the allowed set"],
    );
    // A file that mixes the sets {0, 1} and {-1, 1}.
    let (dir, file) = copy("breast-cancer-ring6", "data-label-mix", "agent-4.csv");
    let text = std::fs::read_to_string(&file).unwrap();
    let (zero, _) = text
        .lines()
        .enumerate()
        .find(|(i, l)| *i > 0 && l.ends_with(",0"))
        .expect("a label 0");
    let row = line_of(&file, zero + 2);
    let (features, _) = row.rsplit_once(',').unwrap();
    set_line(&file, zero + 2, &format!("{features},-1"));
    refused(
        "labels 0 and -1 mixed",
        &dir,
        &[&format!(
            "private/agent-4.csv: line {}, column 31 (`target`): label -1 is outside the allowed set: line {} has the label 0",
            zero + 2,
            zero + 1
        )],
    );
}

#[test]
fn an_unknown_column_is_named() {
    let (dir, file) = copy("diabetes-ring6", "data-label-column", "agent-1.toml");
    edit(&file, "label = \"target\"", "label = \"progression\"");
    refused(
        "unknown label column",
        &dir,
        &["private/agent-1.csv: line 1: unknown column `progression` (`objective.label` of"],
    );
    let (dir, file) = copy("diabetes-ring6", "data-feature-column", "agent-6.csv");
    edit(&file, "age,sex,", "years,sex,");
    refused(
        "unknown feature column",
        &dir,
        &[
            "private/agent-6.csv: line 1, column 1 (`years`): unknown column: not one of the features of",
            "scenario.toml (`features.names`)",
        ],
    );
}

#[test]
fn lambda_at_or_below_zero_is_refused_where_the_data_are_not_strongly_convex() {
    // Logistic regression is never strongly convex on its own.
    let (dir, file) = copy(
        "breast-cancer-ring6",
        "data-lambda-logistic",
        "agent-1.toml",
    );
    edit(&file, "lambda = 0.1", "lambda = 0.0");
    refused(
        "logistic lambda = 0",
        &dir,
        &[
            "private/agent-1.toml: line 10, column 10: field `objective.lambda`: is 0 but the logistic loss alone is not strongly convex",
        ],
    );
    // Least squares on 5 samples of 11 coordinates: X'X is singular.
    let (dir, file) = copy("diabetes-ring6", "data-lambda-ls", "agent-2.toml");
    edit(&file, "lambda = 0.1", "lambda = 0.0");
    let shard = dir.join("private/agent-2.csv");
    let text = std::fs::read_to_string(&shard).unwrap();
    let head: Vec<&str> = text.lines().take(6).collect();
    std::fs::write(&shard, head.join("\n") + "\n").unwrap();
    refused(
        "least-squares lambda = 0 on rank-deficient data",
        &dir,
        &[
            "private/agent-2.toml: line 10, column 10: field `objective.lambda`: is 0 but the data alone are not strongly convex (X'X is singular",
        ],
    );
    let (dir, file) = copy("diabetes-ring6", "data-lambda-negative", "agent-3.toml");
    edit(&file, "lambda = 0.1", "lambda = -0.5");
    refused(
        "negative lambda",
        &dir,
        &["private/agent-3.toml: line 10, column 10: field `objective.lambda`: must be finite and >= 0, got -0.5"],
    );
}

#[test]
fn least_squares_without_a_ridge_is_accepted_where_the_data_are_strongly_convex() {
    // 74 samples of 11 coordinates of full rank: lambda = 0 is allowed, and the run converges.
    let dir = scenario_copy("diabetes-ring6", "data-lambda-zero");
    edit(
        &dir.join("private/agent-1.toml"),
        "lambda = 0.1",
        "lambda = 0.0",
    );
    let out = scratch("data-lambda-zero-out");
    simulate(&dir, &out, &["--eps", "0.5"]);
    assert!(summary(&out)["z_star"].as_array().unwrap().len() == 11);
}

#[test]
fn a_feature_count_other_than_the_dimension_is_named() {
    let (dir, file) = copy("diabetes-ring6", "data-dimension", "agent-4.toml");
    edit(&file, "intercept = true", "intercept = false");
    refused(
        "feature count",
        &dir,
        &["private/agent-4.csv: line 1: has 10 feature columns, 10 coordinates, but the scenario's dimension is 11 (`dimension` of"],
    );
}

#[test]
fn an_agent_started_without_the_pre_flight_refuses_its_own_bad_data_file() {
    let (dir, file) = copy("diabetes-ring6", "data-agent-own", "agent-5.csv");
    let row = line_of(&file, 3);
    let mut cells: Vec<&str> = row.split(',').collect();
    cells[10] = "inf";
    set_line(&file, 3, &cells.join(","));
    let out = scratch("data-agent-own-out");
    let run = run_id("dataown");
    let o = launch(&dir, &out, &run, &["--no-preflight", "--quiet"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{stderr}");
    assert!(
        stderr.contains("private/agent-5.csv: line 3, column 11 (`target`): `inf` is not finite"),
        "{stderr}"
    );
    assert!(stderr.contains("agent 5"), "{stderr}");
    assert_nothing_left(&run, "agent refused its data file");
}
