//! Files of the tests: the shipped scenarios and topologies, scratch directories, scenario
//! copies and edits of them.
//!
//! This module uses the standard library and `dptco-formats` only, so that the tests of the
//! library crates (`shared/formats/tests`, `shared/protocol/tests`) compile this very file as
//! a module of their own (`#[path]`) instead of keeping a second copy of these functions.

use dptco_formats::scenario::{Overrides, PrivateSpec, Scenario};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// The shipped topologies.
pub const TOPOLOGIES: [&str; 6] = ["ring6", "path6", "star6", "complete6", "ring24", "random10"];

/// The shipped six-agent topologies.
pub const TOPOLOGIES_6: [&str; 4] = ["ring6", "path6", "star6", "complete6"];

/// The repository root: the closest directory above the crate being tested that holds
/// `scenarios/` and `topologies/`.
pub fn root() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest
        .ancestors()
        .find(|dir| dir.join("scenarios").is_dir() && dir.join("topologies").is_dir())
        .unwrap_or_else(|| panic!("no repository root above {}", manifest.display()))
        .to_path_buf()
}

/// A shipped scenario directory.
pub fn scenario(name: &str) -> PathBuf {
    root().join("scenarios").join(name)
}

/// A shipped topology file.
pub fn topology(name: &str) -> PathBuf {
    root().join("topologies").join(format!("{name}.toml"))
}

/// Load a scenario, panicking with the error message.
pub fn load(dir: &Path, overrides: &Overrides) -> Scenario {
    Scenario::load(dir, overrides).unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
}

/// Load a scenario and every private file of it, panicking with the error message.
pub fn load_all(dir: &Path, overrides: &Overrides) -> (Scenario, Vec<PrivateSpec>) {
    let scenario = load(dir, overrides);
    let privates = scenario
        .load_all_private()
        .unwrap_or_else(|e| panic!("private files: {e}"));
    (scenario, privates)
}

/// Overrides of `T` and `eps`.
pub fn at(big_t: f64, eps: f64) -> Overrides {
    Overrides {
        big_t: Some(big_t),
        eps: Some(eps),
        ..Overrides::default()
    }
}

/// Overrides of `eps`.
pub fn eps(eps: f64) -> Overrides {
    Overrides {
        eps: Some(eps),
        ..Overrides::default()
    }
}

static COUNTER: AtomicUsize = AtomicUsize::new(0);

/// A number unique within this test process.
pub fn unique() -> usize {
    COUNTER.fetch_add(1, Ordering::SeqCst)
}

/// A fresh, empty scratch directory under the target directory
/// (`target/test-outputs/<label>-<pid>-<n>`), kept after the test so that a failure can be
/// looked at.
pub fn scratch(label: &str) -> PathBuf {
    // A test executable is target/<profile>/deps/<test>, a binary target/<profile>/<bin>.
    let exe = std::env::current_exe().expect("the running executable");
    let in_deps = exe
        .parent()
        .is_some_and(|d| d.file_name().is_some_and(|n| n == "deps"));
    let up = if in_deps { 3 } else { 2 };
    let target = exe.ancestors().nth(up).expect("target dir").to_path_buf();
    let dir =
        target
            .join("test-outputs")
            .join(format!("{label}-{}-{}", std::process::id(), unique()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

/// A scratch directory under the system temporary directory, removed on drop: for tests that
/// make many small ones (a property test writes one per case).
pub struct TempDir {
    path: PathBuf,
}

impl TempDir {
    /// A fresh, empty directory whose name contains `label`.
    pub fn new(label: &str) -> TempDir {
        let path = std::env::temp_dir().join(format!(
            "dptco-tests-{}-{}-{label}",
            std::process::id(),
            unique()
        ));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).expect("create a scratch directory");
        TempDir { path }
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Write `contents` to `rel`, creating parent folders; returns the file.
    pub fn write(&self, rel: &str, contents: &str) -> PathBuf {
        let file = self.path.join(rel);
        if let Some(parent) = file.parent() {
            std::fs::create_dir_all(parent).expect("create a scratch folder");
        }
        std::fs::write(&file, contents).expect("write a scratch file");
        file
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

/// Copy the shipped scenario `name` into a fresh scratch directory (see [`scratch`], named
/// after `label`), with its `topology` path made absolute so that the copy loads from anywhere
/// and names the shipped topology file; returns the copy's directory.
pub fn scenario_copy(name: &str, label: &str) -> PathBuf {
    fn copy_dir(from: &Path, to: &Path) {
        std::fs::create_dir_all(to).expect("create directory");
        for e in std::fs::read_dir(from).expect("read directory").flatten() {
            let target = to.join(e.file_name());
            if e.path().is_dir() {
                copy_dir(&e.path(), &target);
            } else {
                std::fs::copy(e.path(), target).expect("copy file");
            }
        }
    }
    let dir = scratch(label).join(name);
    copy_dir(&scenario(name), &dir);
    let topologies = root().join("topologies");
    edit(
        &dir.join("scenario.toml"),
        "\"../../topologies/",
        &format!("\"{}/", topologies.display()),
    );
    dir
}

/// Replace every occurrence of `from` by `to` in a text file; panics if `from` does not occur.
pub fn edit(file: &Path, from: &str, to: &str) {
    let text = std::fs::read_to_string(file).expect("read file to edit");
    assert!(
        text.contains(from),
        "{} does not contain {from:?}",
        file.display()
    );
    std::fs::write(file, text.replace(from, to)).expect("write edited file");
}

/// The private files of a scenario directory (`private/*.toml`).
fn private_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir.join("private"))
        .expect("list the private files")
        .map(|e| e.expect("private entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    files
}

/// Replace `from` by `to` in every private file of a scenario directory.
pub fn edit_privates(dir: &Path, from: &str, to: &str) {
    for file in private_files(dir) {
        edit(&file, from, to);
    }
}

/// Remove the `[plant]` and `[controller]` tables of every private file, leaving the
/// objective and the generator: the agents' outputs are then their estimates.
pub fn strip_plants(dir: &Path) {
    for path in private_files(dir) {
        let text = std::fs::read_to_string(&path).expect("read a private file");
        let mut keep = true;
        let kept: Vec<&str> = text
            .lines()
            .filter(|line| {
                let l = line.trim();
                if l.starts_with('[') {
                    keep = l != "[plant]" && l != "[controller]";
                }
                keep
            })
            .collect();
        std::fs::write(&path, kept.join("\n") + "\n").expect("write a private file");
    }
}

/// A copy of `quadratic-ring6` (see [`scenario_copy`]) in which agent 3's objective is
/// positive definite but too stiff for the generator's step (Hessian 30 I, `h` about 0.1 in
/// `s`: outside RK4's stability region): a run diverges and agent 3's state overflows in the
/// middle of it (tick 1170 of 2073). Only the pre-flight, which knows every Hessian and
/// `lambda_N`, can see it before the run.
pub fn stiff_scenario(label: &str) -> PathBuf {
    let dir = scenario_copy("quadratic-ring6", label);
    std::fs::write(
        dir.join("private/agent-3.toml"),
        "id = 3\n\n[objective]\nfamily = \"quadratic\"\na = [[15.0, 0.0], [0.0, 15.0]]\n\
         b = [-1.5, 1.0]\n\n[generator]\nvarpi0 = [-1.0, 2.0]\np0 = [0.0, 0.0]\n",
    )
    .expect("write agent 3's private file");
    dir
}
