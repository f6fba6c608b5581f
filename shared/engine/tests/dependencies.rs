//! The engine's dependency check: `dptco-engine` is pure computation (no I/O, no IPC, no OS
//! randomness), and this test holds its dependency graph to that.
//!
//! It runs `cargo metadata` on the engine's manifest and walks the resolved graph from
//! `dptco-engine` through normal dependencies only (dev and build dependencies are not part of
//! the engine as others link it). It fails, naming the crate and the path from the engine to
//! it, if any crate reached is on [`DENIED`] (or starts with one of [`DENIED_PREFIXES`]), and
//! it fails if a direct normal dependency of the engine is not on [`ALLOWED_DIRECT`].
//!
//! The graph is the workspace's resolve, features unified over every member: a feature of
//! `nalgebra` that another crate of the workspace turns on is in the engine's graph too, as it
//! is in a workspace build.

use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::fmt;
use std::path::Path;
use std::process::Command;

/// The crate under check.
const ENGINE: &str = "dptco-engine";

/// The only crates the engine may depend on directly.
const ALLOWED_DIRECT: [&str; 3] = ["nalgebra", "serde", "thiserror"];

/// Crates the engine must not reach, directly or not: transports, OS interfaces, command
/// lines, logging back ends, file formats, randomness, async run-times, cryptography and
/// binaries' error handling.
const DENIED: [&str; 12] = [
    "libc",
    "clap",
    "tracing-subscriber",
    "toml",
    "serde_json",
    "postcard",
    "getrandom",
    "tokio",
    "mio",
    "x25519-dalek",
    "blake3",
    "anyhow",
];

/// Families of crates the engine must not reach: every `iceoryx2*` and every `rand*` crate.
const DENIED_PREFIXES: [&str; 2] = ["iceoryx2", "rand"];

/// One breach of the rules.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Violation {
    /// A denied crate is reached; `path` runs from the engine to it (package names).
    Denied {
        /// The engine, the crates in between, the denied crate.
        path: Vec<String>,
    },
    /// A direct normal dependency that is not on the allow list.
    NotAllowedDirect {
        /// Its package name.
        name: String,
    },
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Violation::Denied { path } => write!(
                f,
                "{} is denied to the engine, reached by {}",
                path.last().map_or("?", String::as_str),
                path.join(" -> ")
            ),
            Violation::NotAllowedDirect { name } => write!(
                f,
                "{ENGINE} depends directly on {name}; its direct dependencies may only be {}",
                ALLOWED_DIRECT.join(", ")
            ),
        }
    }
}

/// Whether `name` is on the deny list.
fn denied(name: &str) -> bool {
    DENIED.contains(&name) || DENIED_PREFIXES.iter().any(|p| name.starts_with(p))
}

/// Whether a dependency edge of the resolve graph is a normal one (at least one of its kinds
/// is `null`, i.e. neither `dev` nor `build`).
fn is_normal(dep: &Value) -> Result<bool, String> {
    let kinds = dep["dep_kinds"]
        .as_array()
        .ok_or_else(|| format!("dependency without dep_kinds: {dep}"))?;
    Ok(kinds.iter().any(|k| k["kind"].is_null()))
}

/// The ids of `node`'s normal dependencies.
fn normal_deps(node: &Value) -> Result<Vec<&str>, String> {
    let mut out = Vec::new();
    for dep in node["deps"].as_array().into_iter().flatten() {
        if is_normal(dep)? {
            out.push(
                dep["pkg"]
                    .as_str()
                    .ok_or_else(|| format!("dependency without pkg: {dep}"))?,
            );
        }
    }
    Ok(out)
}

/// What [`check`] found.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Walk {
    /// Every violation of the rules, in the order the walk (breadth first, so along shortest
    /// paths) found them.
    violations: Vec<Violation>,
    /// The package names the walk reached through normal dependencies, the engine included
    /// (not below a denied crate).
    reached: BTreeSet<String>,
}

/// Checks a `cargo metadata --format-version 1` document; `Err` if the document is not what
/// `cargo metadata` writes or has no engine.
fn check(metadata: &Value) -> Result<Walk, String> {
    let mut names: BTreeMap<&str, &str> = BTreeMap::new();
    for p in metadata["packages"]
        .as_array()
        .ok_or("no `packages` array")?
    {
        let id = p["id"].as_str().ok_or("a package without id")?;
        let name = p["name"].as_str().ok_or("a package without name")?;
        names.insert(id, name);
    }
    let mut nodes: BTreeMap<&str, &Value> = BTreeMap::new();
    for n in metadata["resolve"]["nodes"]
        .as_array()
        .ok_or("no `resolve.nodes` array (was --no-deps given?)")?
    {
        nodes.insert(n["id"].as_str().ok_or("a node without id")?, n);
    }
    let engines: Vec<&str> = names
        .iter()
        .filter(|(_, name)| **name == ENGINE)
        .map(|(id, _)| *id)
        .collect();
    let [engine] = engines[..] else {
        return Err(format!("{} packages named {ENGINE}", engines.len()));
    };
    let name_of = |id: &str| -> Result<String, String> {
        names
            .get(id)
            .map(|n| n.to_string())
            .ok_or_else(|| format!("no package {id}"))
    };
    let node_of = |id: &str| -> Result<&Value, String> {
        nodes
            .get(id)
            .copied()
            .ok_or_else(|| format!("no resolve node {id}"))
    };

    let mut violations = Vec::new();
    for dep in normal_deps(node_of(engine)?)? {
        let name = name_of(dep)?;
        if !ALLOWED_DIRECT.contains(&name.as_str()) {
            violations.push(Violation::NotAllowedDirect { name });
        }
    }
    // Breadth-first walk; `parent` leads every reached crate back to the engine.
    let mut parent: BTreeMap<&str, Option<&str>> = BTreeMap::from([(engine, None)]);
    let mut queue = VecDeque::from([engine]);
    let mut reached = BTreeSet::new();
    while let Some(id) = queue.pop_front() {
        reached.insert(name_of(id)?);
        for dep in normal_deps(node_of(id)?)? {
            if parent.contains_key(dep) {
                continue;
            }
            parent.insert(dep, Some(id));
            if denied(&name_of(dep)?) {
                let mut path = vec![name_of(dep)?];
                let mut at = id;
                loop {
                    path.push(name_of(at)?);
                    match parent[at] {
                        Some(up) => at = up,
                        None => break,
                    }
                }
                path.reverse();
                violations.push(Violation::Denied { path });
            } else {
                queue.push_back(dep);
            }
        }
    }
    Ok(Walk {
        violations,
        reached,
    })
}

/// `cargo metadata` of the engine's manifest, with the cargo running this test.
fn metadata() -> Value {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml");
    let out = Command::new(&cargo)
        .args(["metadata", "--format-version", "1", "--manifest-path"])
        .arg(&manifest)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", cargo.to_string_lossy()));
    assert!(
        out.status.success(),
        "cargo metadata --manifest-path {} failed: {}",
        manifest.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("cargo metadata writes JSON")
}

#[test]
fn the_engine_depends_on_pure_crates_only() {
    let walk = check(&metadata()).expect("a cargo metadata document");
    let list: Vec<String> = walk.violations.iter().map(|v| format!("  {v}")).collect();
    assert!(
        walk.violations.is_empty(),
        "the engine must stay pure computation (shared/engine/Cargo.toml):\n{}",
        list.join("\n")
    );
    // The walk did read the graph: the engine's own dependencies and one of nalgebra's.
    for name in ["nalgebra", "serde", "thiserror", "num-traits"] {
        assert!(
            walk.reached.contains(name),
            "{name} not reached: {:?}",
            walk.reached
        );
    }
}

// ---------------------------------------------------------------------------------------------
// The check itself, on hand-written documents
// ---------------------------------------------------------------------------------------------

/// A minimal metadata document: `edges` are `(from, to, kinds)` between package names (ids
/// are made from the names), a kind being `None` (normal), `Some("dev")` or `Some("build")`.
fn document(edges: &[(&str, &str, &[Option<&str>])]) -> Value {
    let id = |name: &str| format!("registry+https://example.invalid#{name}@1.0.0");
    let mut packages: Vec<&str> = vec![ENGINE];
    for (from, to, _) in edges {
        for name in [*from, *to] {
            if !packages.contains(&name) {
                packages.push(name);
            }
        }
    }
    let nodes: Vec<Value> = packages
        .iter()
        .map(|p| {
            let deps: Vec<Value> = edges
                .iter()
                .filter(|(from, _, _)| from == p)
                .map(|(_, to, kinds)| {
                    let kinds: Vec<Value> = kinds
                        .iter()
                        .map(|k| serde_json::json!({ "kind": k, "target": null }))
                        .collect();
                    serde_json::json!({
                        "name": to.replace('-', "_"),
                        "pkg": id(to),
                        "dep_kinds": kinds,
                    })
                })
                .collect();
            serde_json::json!({ "id": id(p), "deps": deps, "features": [] })
        })
        .collect();
    let packages: Vec<Value> = packages
        .iter()
        .map(|p| serde_json::json!({ "id": id(p), "name": p, "version": "1.0.0" }))
        .collect();
    serde_json::json!({
        "packages": packages,
        "resolve": { "nodes": nodes, "root": id(ENGINE) },
        "version": 1,
    })
}

const NORMAL: &[Option<&str>] = &[None];
const DEV: &[Option<&str>] = &[Some("dev")];
const BUILD: &[Option<&str>] = &[Some("build")];

fn denied_path(path: &[&str]) -> Violation {
    Violation::Denied {
        path: path.iter().map(|s| s.to_string()).collect(),
    }
}

#[test]
fn a_pure_graph_passes_and_dev_and_build_dependencies_do_not_count() {
    let doc = document(&[
        (ENGINE, "nalgebra", NORMAL),
        (ENGINE, "serde", NORMAL),
        (ENGINE, "thiserror", NORMAL),
        ("nalgebra", "num-traits", NORMAL),
        ("nalgebra", "libm", NORMAL),
        ("num-traits", "autocfg", BUILD),
        // What the engine's tests and build scripts use is not the engine.
        (ENGINE, "serde_json", DEV),
        (ENGINE, "iceoryx2", DEV),
        ("serde", "libc", BUILD),
    ]);
    let walk = check(&doc).unwrap();
    assert_eq!(walk.violations, vec![]);
    let reached: Vec<&str> = walk.reached.iter().map(String::as_str).collect();
    assert_eq!(
        reached,
        [
            ENGINE,
            "libm",
            "nalgebra",
            "num-traits",
            "serde",
            "thiserror"
        ]
    );
}

#[test]
fn a_direct_iceoryx2_dependency_fails() {
    let doc = document(&[
        (ENGINE, "nalgebra", NORMAL),
        (ENGINE, "iceoryx2", NORMAL),
        ("iceoryx2", "iceoryx2-cal", NORMAL),
    ]);
    let violations = check(&doc).unwrap().violations;
    assert_eq!(
        violations,
        vec![
            Violation::NotAllowedDirect {
                name: "iceoryx2".into()
            },
            denied_path(&[ENGINE, "iceoryx2"]),
        ]
    );
    assert_eq!(
        violations[1].to_string(),
        "iceoryx2 is denied to the engine, reached by dptco-engine -> iceoryx2"
    );
    assert!(violations[0]
        .to_string()
        .contains("nalgebra, serde, thiserror"));
}

#[test]
fn a_transitive_libc_fails_with_its_path() {
    let doc = document(&[
        (ENGINE, "nalgebra", NORMAL),
        (ENGINE, "foo", NORMAL),
        ("foo", "bar", NORMAL),
        ("bar", "libc", NORMAL),
    ]);
    assert_eq!(
        check(&doc).unwrap().violations,
        vec![
            Violation::NotAllowedDirect { name: "foo".into() },
            denied_path(&[ENGINE, "foo", "bar", "libc"]),
        ]
    );
}

#[test]
fn an_allowed_crate_that_pulls_in_randomness_fails() {
    // As if a feature of nalgebra turned on its `rand` dependency; an edge that is both a
    // dev and a normal dependency counts as normal.
    let doc = document(&[
        (ENGINE, "nalgebra", NORMAL),
        ("nalgebra", "rand_core", &[Some("dev"), None]),
        ("rand_core", "getrandom", NORMAL),
    ]);
    assert_eq!(
        check(&doc).unwrap().violations,
        vec![denied_path(&[ENGINE, "nalgebra", "rand_core"])]
    );
}

#[test]
fn a_document_without_the_engine_or_a_resolve_is_refused() {
    let mut doc = document(&[(ENGINE, "nalgebra", NORMAL)]);
    doc["packages"][0]["name"] = "other".into();
    assert!(check(&doc)
        .unwrap_err()
        .contains("0 packages named dptco-engine"));
    let mut doc = document(&[(ENGINE, "nalgebra", NORMAL)]);
    doc["resolve"] = Value::Null;
    assert!(check(&doc).unwrap_err().contains("resolve.nodes"));
}
