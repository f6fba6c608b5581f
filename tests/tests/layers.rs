//! The layers of the workspace, checked against `cargo metadata`: every library crate states
//! the crates it may depend on directly, the workspace crates it may reach at all (only those
//! below it: dependencies point down) and the outside crates it must never reach. Adding a
//! dependency to a crate's `Cargo.toml` that its row does not allow fails this test, naming
//! the crate, the dependency and the path to it.
//!
//! The graph is the workspace's resolve through normal dependencies only (dev and build
//! dependencies are not part of a crate as others link it), features unified over every
//! member, as in a workspace build.
//!
//! The table [`LAYERS`] is the code map of ARCHITECTURE.md in executable form; the tests at
//! the bottom run the same check on hand-written documents, so that a forbidden edge is shown
//! to fail for several crates.

use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::fmt;
use std::path::Path;
use std::process::Command;

/// One library crate's boundary.
#[derive(Debug, Clone, Copy)]
struct Layer {
    /// The package name.
    name: &'static str,
    /// Its only allowed direct normal dependencies (workspace crates and outside ones).
    direct: &'static [&'static str],
    /// The workspace crates it may reach, directly or not: the layers below it.
    below: &'static [&'static str],
    /// Outside crates it must not reach, directly or not (in groups).
    denied: &'static [&'static [&'static str]],
    /// Families of outside crates it must not reach (name prefixes).
    denied_prefixes: &'static [&'static str],
}

/// What no library crate below the binaries uses: command lines, logging back ends, binaries'
/// error handling, async run-times, progress bars.
const EDGE_CRATES: [&str; 5] = ["clap", "tracing-subscriber", "anyhow", "tokio", "indicatif"];

/// iceoryx2 itself and its OS layers: only the transport reaches them (the wire types need
/// iceoryx2's `ZeroCopySend` trait and derive, `iceoryx2-bb-elementary-traits` and
/// `iceoryx2-bb-derive-macros`, which are neither).
const IOX: [&str; 4] = [
    "iceoryx2",
    "iceoryx2-cal",
    "iceoryx2-bb-posix",
    "iceoryx2-pal-posix",
];

/// zenoh's crates, by prefix: only its transport reaches them.
const ZENOH: [&str; 1] = ["zenoh"];

/// The workspace's library crates from the bottom up.
const LAYERS: [Layer; 12] = [
    Layer {
        name: "dptco-engine",
        direct: &["nalgebra", "serde", "thiserror"],
        below: &[],
        // Pure computation: no I/O, no OS interface, no file format, no randomness, no
        // cryptography.
        denied: &[&[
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
        ]],
        denied_prefixes: &["iceoryx2", "zenoh", "rand"],
    },
    Layer {
        name: "dptco-os",
        direct: &["libc", "thiserror"],
        below: &[],
        denied: &[&EDGE_CRATES, &IOX],
        denied_prefixes: &ZENOH,
    },
    Layer {
        name: "dptco-wire",
        direct: &[
            "dptco-engine",
            "serde",
            "thiserror",
            "postcard",
            "blake3",
            "iceoryx2-bb-elementary-traits",
            "iceoryx2-bb-derive-macros",
        ],
        below: &["dptco-engine"],
        // Only iceoryx2's ZeroCopySend trait and derive, never iceoryx2 itself or its OS
        // layers; no file format.
        denied: &[&IOX, &EDGE_CRATES, &["toml", "serde_json"]],
        denied_prefixes: &ZENOH,
    },
    Layer {
        name: "dptco-formats",
        direct: &[
            "dptco-engine",
            "dptco-wire",
            "dptco-os",
            "nalgebra",
            "serde",
            "serde_json",
            "postcard",
            // The hash that ends a checkpoint file.
            "blake3",
            "toml",
            "thiserror",
        ],
        below: &["dptco-engine", "dptco-wire", "dptco-os"],
        denied: &[&EDGE_CRATES, &IOX],
        denied_prefixes: &ZENOH,
    },
    Layer {
        name: "dptco-plan",
        direct: &["dptco-engine", "dptco-formats", "nalgebra", "thiserror"],
        below: &["dptco-engine", "dptco-wire", "dptco-os", "dptco-formats"],
        denied: &[&EDGE_CRATES, &IOX],
        denied_prefixes: &ZENOH,
    },
    Layer {
        name: "dptco-privacy",
        direct: &[
            "dptco-engine",
            "dptco-wire",
            "dptco-formats",
            "nalgebra",
            "serde",
            "thiserror",
            "x25519-dalek",
            "blake3",
            "getrandom",
        ],
        below: &["dptco-engine", "dptco-wire", "dptco-os", "dptco-formats"],
        denied: &[&EDGE_CRATES, &IOX],
        denied_prefixes: &ZENOH,
    },
    Layer {
        name: "dptco-protocol",
        direct: &[
            "dptco-engine",
            "dptco-wire",
            "dptco-formats",
            "dptco-privacy",
            "serde",
            "thiserror",
            "tracing",
        ],
        below: &[
            "dptco-engine",
            "dptco-wire",
            "dptco-os",
            "dptco-formats",
            "dptco-privacy",
        ],
        denied: &[&EDGE_CRATES, &IOX],
        denied_prefixes: &ZENOH,
    },
    Layer {
        name: "dptco-iox",
        direct: &[
            "dptco-engine",
            "dptco-wire",
            "dptco-os",
            "dptco-protocol",
            "iceoryx2",
            "libc",
            "thiserror",
            "tracing",
        ],
        below: &[
            "dptco-engine",
            "dptco-wire",
            "dptco-os",
            "dptco-formats",
            "dptco-privacy",
            "dptco-protocol",
        ],
        denied: &[&EDGE_CRATES],
        denied_prefixes: &ZENOH,
    },
    Layer {
        name: "dptco-zenoh",
        direct: &[
            "dptco-engine",
            "dptco-wire",
            "dptco-protocol",
            "dptco-os",
            "zenoh",
            "blake3",
            "thiserror",
            "tracing",
            "getrandom",
        ],
        below: &[
            "dptco-engine",
            "dptco-wire",
            "dptco-os",
            "dptco-formats",
            "dptco-privacy",
            "dptco-protocol",
        ],
        // zenoh brings its own tokio run-time, anyhow and tracing-subscriber; no command line.
        denied: &[&["clap", "indicatif"], &IOX],
        denied_prefixes: &[],
    },
    Layer {
        name: "dptco-report",
        direct: &[
            "dptco-engine",
            "dptco-wire",
            "dptco-formats",
            "dptco-plan",
            "plotters",
            "png",
            "thiserror",
            "serde_json",
        ],
        below: &[
            "dptco-engine",
            "dptco-wire",
            "dptco-os",
            "dptco-formats",
            "dptco-plan",
        ],
        denied: &[&EDGE_CRATES, &IOX],
        denied_prefixes: &ZENOH,
    },
    Layer {
        name: "dptco-cli",
        direct: &[
            "dptco-engine",
            "dptco-os",
            "dptco-formats",
            "dptco-zenoh",
            "clap",
            "tracing-subscriber",
        ],
        below: &[
            "dptco-engine",
            "dptco-wire",
            "dptco-os",
            "dptco-formats",
            "dptco-privacy",
            "dptco-protocol",
            "dptco-zenoh",
        ],
        denied: &[&["indicatif"], &IOX],
        denied_prefixes: &[],
    },
    Layer {
        name: "dptco-launch",
        direct: &["dptco-os", "tokio", "thiserror"],
        below: &["dptco-os"],
        // Processes only: no dptco data, no transport, no command line or progress bar (the
        // launcher's), no binaries' error handling.
        denied: &[
            &[
                "clap",
                "tracing-subscriber",
                "anyhow",
                "indicatif",
                "serde_json",
                "toml",
            ],
            &IOX,
        ],
        denied_prefixes: &ZENOH,
    },
];

/// One breach of a layer's rules.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Violation {
    /// A direct normal dependency that the layer does not allow.
    NotAllowedDirect {
        /// The layer.
        layer: String,
        /// The dependency's package name.
        name: String,
    },
    /// A crate the layer must not reach is reached; `path` runs from the layer to it.
    Denied {
        /// The layer, the crates in between, the denied crate.
        path: Vec<String>,
    },
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Violation::NotAllowedDirect { layer, name } => {
                let allowed = LAYERS
                    .iter()
                    .find(|l| l.name == layer)
                    .map_or(String::new(), |l| l.direct.join(", "));
                write!(
                    f,
                    "{layer} depends directly on {name}; its direct dependencies may only be \
                     {allowed}"
                )
            }
            Violation::Denied { path } => write!(
                f,
                "{} is denied to {}, reached by {}",
                path.last().map_or("?", String::as_str),
                path.first().map_or("?", String::as_str),
                path.join(" -> ")
            ),
        }
    }
}

impl Layer {
    /// Whether the layer may not reach the package `name`.
    fn denies(&self, name: &str) -> bool {
        if name.starts_with("dptco-") {
            return name != self.name && !self.below.contains(&name);
        }
        self.denied.iter().any(|group| group.contains(&name))
            || self.denied_prefixes.iter().any(|p| name.starts_with(p))
    }
}

/// A `cargo metadata --format-version 1` document, indexed.
struct Graph<'a> {
    names: BTreeMap<&'a str, &'a str>,
    nodes: BTreeMap<&'a str, &'a Value>,
}

impl<'a> Graph<'a> {
    fn new(metadata: &'a Value) -> Result<Self, String> {
        let mut names = BTreeMap::new();
        for p in metadata["packages"]
            .as_array()
            .ok_or("no `packages` array")?
        {
            let id = p["id"].as_str().ok_or("a package without id")?;
            names.insert(id, p["name"].as_str().ok_or("a package without name")?);
        }
        let mut nodes = BTreeMap::new();
        for n in metadata["resolve"]["nodes"]
            .as_array()
            .ok_or("no `resolve.nodes` array (was --no-deps given?)")?
        {
            nodes.insert(n["id"].as_str().ok_or("a node without id")?, n);
        }
        Ok(Graph { names, nodes })
    }

    fn name(&self, id: &str) -> Result<&'a str, String> {
        self.names
            .get(id)
            .copied()
            .ok_or_else(|| format!("no package {id}"))
    }

    fn id_of(&self, name: &str) -> Result<&'a str, String> {
        let ids: Vec<&str> = self
            .names
            .iter()
            .filter(|(_, n)| **n == name)
            .map(|(id, _)| *id)
            .collect();
        match ids[..] {
            [id] => Ok(id),
            _ => Err(format!("{} packages named {name}", ids.len())),
        }
    }

    /// The ids of `id`'s normal dependencies (an edge that is both dev and normal counts).
    fn normal_deps(&self, id: &str) -> Result<Vec<&'a str>, String> {
        let node = self
            .nodes
            .get(id)
            .ok_or_else(|| format!("no resolve node {id}"))?;
        let mut out = Vec::new();
        for dep in node["deps"].as_array().into_iter().flatten() {
            let kinds = dep["dep_kinds"]
                .as_array()
                .ok_or_else(|| format!("dependency without dep_kinds: {dep}"))?;
            if kinds.iter().any(|k| k["kind"].is_null()) {
                out.push(
                    dep["pkg"]
                        .as_str()
                        .ok_or_else(|| format!("dependency without pkg: {dep}"))?,
                );
            }
        }
        Ok(out)
    }
}

/// What [`check`] found for one layer.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Walk {
    /// Every breach, direct ones first, then in breadth-first order (shortest paths).
    violations: Vec<Violation>,
    /// The package names reached through normal dependencies, the layer included (not below
    /// a denied crate).
    reached: BTreeSet<String>,
}

/// Checks `layer` in a `cargo metadata` document.
fn check(metadata: &Value, layer: &Layer) -> Result<Walk, String> {
    let graph = Graph::new(metadata)?;
    let root = graph.id_of(layer.name)?;
    let mut violations = Vec::new();
    for dep in graph.normal_deps(root)? {
        let name = graph.name(dep)?;
        if !layer.direct.contains(&name) {
            violations.push(Violation::NotAllowedDirect {
                layer: layer.name.into(),
                name: name.into(),
            });
        }
    }
    let mut parent: BTreeMap<&str, Option<&str>> = BTreeMap::from([(root, None)]);
    let mut queue = VecDeque::from([root]);
    let mut reached = BTreeSet::new();
    while let Some(id) = queue.pop_front() {
        reached.insert(graph.name(id)?.to_string());
        for dep in graph.normal_deps(id)? {
            if parent.contains_key(dep) {
                continue;
            }
            parent.insert(dep, Some(id));
            if layer.denies(graph.name(dep)?) {
                let mut path = vec![graph.name(dep)?.to_string()];
                let mut at = id;
                loop {
                    path.push(graph.name(at)?.to_string());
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

/// `cargo metadata` of the workspace, with the cargo running this test.
fn metadata() -> Value {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml");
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
fn every_library_crate_keeps_to_its_layer() {
    let doc = metadata();
    let mut breaches = Vec::new();
    for layer in &LAYERS {
        let walk = check(&doc, layer).unwrap_or_else(|e| panic!("{}: {e}", layer.name));
        breaches.extend(walk.violations.iter().map(|v| format!("  {v}")));
        // The walk did read the graph: every allowed direct dependency is reached.
        for name in layer.direct {
            assert!(
                walk.reached.contains(*name),
                "{}: {name} not reached: {:?}",
                layer.name,
                walk.reached
            );
        }
    }
    assert!(
        breaches.is_empty(),
        "crates outside their layer (see each crate's Cargo.toml and ARCHITECTURE.md):\n{}",
        breaches.join("\n")
    );
}

#[test]
fn every_library_crate_of_the_workspace_has_a_layer() {
    let doc = metadata();
    let mut missing = Vec::new();
    for member in doc["workspace_members"]
        .as_array()
        .expect("workspace_members")
    {
        let id = member.as_str().unwrap();
        let package = doc["packages"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["id"] == id)
            .unwrap();
        let name = package["name"].as_str().unwrap();
        let is_library = package["targets"]
            .as_array()
            .unwrap()
            .iter()
            .any(|t| t["kind"].as_array().unwrap().iter().any(|k| k == "lib"));
        // The test and benchmark packages are harnesses: they may use anything.
        let harness = matches!(name, "dptco-tests" | "dptco-bench");
        if is_library && !harness && !LAYERS.iter().any(|l| l.name == name) {
            missing.push(name.to_string());
        }
    }
    assert!(
        missing.is_empty(),
        "no layer for {missing:?}: add a row to LAYERS"
    );
}

// ---------------------------------------------------------------------------------------------
// The check itself, on hand-written documents
// ---------------------------------------------------------------------------------------------

/// A minimal metadata document: `edges` are `(from, to, kinds)` between package names (ids
/// are made from the names), a kind being `None` (normal), `Some("dev")` or `Some("build")`.
fn document(edges: &[(&str, &str, &[Option<&str>])]) -> Value {
    let id = |name: &str| format!("registry+https://example.invalid#{name}@1.0.0");
    let mut packages: Vec<&str> = Vec::new();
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
        "resolve": { "nodes": nodes, "root": null },
        "version": 1,
    })
}

const NORMAL: &[Option<&str>] = &[None];
const DEV: &[Option<&str>] = &[Some("dev")];
const BUILD: &[Option<&str>] = &[Some("build")];

fn layer(name: &str) -> &'static Layer {
    LAYERS.iter().find(|l| l.name == name).unwrap()
}

fn denied_path(path: &[&str]) -> Violation {
    Violation::Denied {
        path: path.iter().map(|s| s.to_string()).collect(),
    }
}

#[test]
fn a_pure_engine_passes_and_dev_and_build_dependencies_do_not_count() {
    let doc = document(&[
        ("dptco-engine", "nalgebra", NORMAL),
        ("dptco-engine", "serde", NORMAL),
        ("dptco-engine", "thiserror", NORMAL),
        ("nalgebra", "num-traits", NORMAL),
        ("num-traits", "autocfg", BUILD),
        // What the engine's tests and build scripts use is not the engine.
        ("dptco-engine", "serde_json", DEV),
        ("dptco-engine", "iceoryx2", DEV),
        ("serde", "libc", BUILD),
    ]);
    let walk = check(&doc, layer("dptco-engine")).unwrap();
    assert_eq!(walk.violations, vec![]);
    let reached: Vec<&str> = walk.reached.iter().map(String::as_str).collect();
    assert_eq!(
        reached,
        [
            "dptco-engine",
            "nalgebra",
            "num-traits",
            "serde",
            "thiserror"
        ]
    );
}

#[test]
fn an_engine_that_reaches_libc_fails_with_its_path() {
    let doc = document(&[
        ("dptco-engine", "nalgebra", NORMAL),
        ("dptco-engine", "foo", NORMAL),
        ("foo", "bar", NORMAL),
        ("bar", "libc", NORMAL),
    ]);
    let violations = check(&doc, layer("dptco-engine")).unwrap().violations;
    assert_eq!(
        violations,
        vec![
            Violation::NotAllowedDirect {
                layer: "dptco-engine".into(),
                name: "foo".into()
            },
            denied_path(&["dptco-engine", "foo", "bar", "libc"]),
        ]
    );
    assert_eq!(
        violations[1].to_string(),
        "libc is denied to dptco-engine, reached by dptco-engine -> foo -> bar -> libc"
    );
    assert!(violations[0]
        .to_string()
        .contains("may only be nalgebra, serde, thiserror"));
}

#[test]
fn an_allowed_crate_that_pulls_in_randomness_fails() {
    // As if a feature of nalgebra turned on its `rand` dependency; an edge that is both a
    // dev and a normal dependency counts as normal.
    let doc = document(&[
        ("dptco-engine", "nalgebra", NORMAL),
        ("nalgebra", "rand_core", &[Some("dev"), None]),
        ("rand_core", "getrandom", NORMAL),
    ]);
    assert_eq!(
        check(&doc, layer("dptco-engine")).unwrap().violations,
        vec![denied_path(&["dptco-engine", "nalgebra", "rand_core"])]
    );
}

#[test]
fn a_transport_that_takes_clap_fails() {
    let doc = document(&[
        ("dptco-iox", "dptco-protocol", NORMAL),
        ("dptco-iox", "iceoryx2", NORMAL),
        ("dptco-iox", "clap", NORMAL),
        ("clap", "clap_builder", NORMAL),
    ]);
    assert_eq!(
        check(&doc, layer("dptco-iox")).unwrap().violations,
        vec![
            Violation::NotAllowedDirect {
                layer: "dptco-iox".into(),
                name: "clap".into()
            },
            denied_path(&["dptco-iox", "clap"]),
        ]
    );
}

#[test]
fn an_edge_that_points_up_fails() {
    // The file formats reaching the round protocol, directly or through another crate.
    let doc = document(&[
        ("dptco-formats", "dptco-wire", NORMAL),
        ("dptco-formats", "dptco-protocol", NORMAL),
        ("dptco-wire", "dptco-engine", NORMAL),
        ("dptco-wire", "dptco-privacy", NORMAL),
    ]);
    assert_eq!(
        check(&doc, layer("dptco-formats")).unwrap().violations,
        vec![
            Violation::NotAllowedDirect {
                layer: "dptco-formats".into(),
                name: "dptco-protocol".into()
            },
            denied_path(&["dptco-formats", "dptco-protocol"]),
            denied_path(&["dptco-formats", "dptco-wire", "dptco-privacy"]),
        ]
    );
    // And the planner reaching a transport.
    let doc = document(&[
        ("dptco-plan", "dptco-formats", NORMAL),
        ("dptco-formats", "zenoh", NORMAL),
    ]);
    assert_eq!(
        check(&doc, layer("dptco-plan")).unwrap().violations,
        vec![denied_path(&["dptco-plan", "dptco-formats", "zenoh"])]
    );
}

#[test]
fn a_document_without_the_crate_or_a_resolve_is_refused() {
    let doc = document(&[("other", "nalgebra", NORMAL)]);
    assert!(check(&doc, layer("dptco-engine"))
        .unwrap_err()
        .contains("0 packages named dptco-engine"));
    let mut doc = document(&[("dptco-engine", "nalgebra", NORMAL)]);
    doc["resolve"] = Value::Null;
    assert!(check(&doc, layer("dptco-engine"))
        .unwrap_err()
        .contains("resolve.nodes"));
}
