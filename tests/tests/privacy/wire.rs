//! Privacy on the wire: a spy process attaches to every service of a real multi-process run
//! (found with iceoryx2's service listing) and records every sample. The test then shows that
//!
//! * the only services are the clock, the done signals and one `varpi` service per agent;
//! * each agent's `varpi` service is published only by that agent: its single publisher port
//!   belongs to node `agent-<index>` of that agent's process, every sample on it comes from
//!   that port and carries the agent's own index;
//! * no payload type has room for anything but `(k, stage, varpi)`, clock data and the done
//!   reports' error norm (0 in every report of a fixed schedule, checked here): the types
//!   declared by the services are exactly the wire types, field by field and byte by byte, and
//!   every estimate holds exactly `dimension` values;
//! * the spy saw the real traffic: the estimates equal the agents' trajectory files and the
//!   sample counts match the rounds of the run;
//! * the coordinator never opened a private file: it runs on a copy of the scenario without
//!   any private file and the run still gives the simulator's trajectories to the last bit.
//!
//! In the masked privacy mode (`--privacy masked`) exactly one more payload type appears: the
//! agents' X25519 public keys, on one key service per agent (`dptco/<run>/key/<j>`, type
//! `dptco.wire.PublicKey.v1`, 36 bytes), published only by that agent, read only by its
//! neighbours, one sample per agent, received before the first round's tick; the clock, done
//! and estimate traffic is exactly that of the plain mode, round for round.
//!
//! The processes are started here, as the launcher does, with one more step: the spy attaches
//! after the coordinator created the services and before any agent starts, since iceoryx2
//! delivers a sample only to the subscribers that exist when it is sent.

use dptco_formats::scenario::{Overrides, Scenario};
use dptco_iox::{COORDINATOR_NODE_NAME, OBSERVER_NODE_NAME, OBSERVER_SLOTS};
use dptco_tests::*;
use dptco_wire::message::{Done, DoneKind, EstimateHeader, PublicKey, TickKind, WireTick};
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::mem::{align_of, size_of, size_of_val};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Copies the shipped `quadratic-ring6` scenario under `root`, keeping the layout
/// `scenarios/<name>/` next to `topologies/` so that the scenario's relative topology path
/// still resolves. Private files are copied only if `with_private`.
fn copy_scenario(root: &Path, with_private: bool) -> PathBuf {
    let src = scenario("quadratic-ring6");
    let shipped = Scenario::load(&src, &Overrides::default()).expect("shipped scenario");
    let dest = root.join("scenarios").join("quadratic-ring6");
    std::fs::create_dir_all(&dest).unwrap();
    std::fs::copy(&shipped.file, dest.join("scenario.toml")).unwrap();
    let topology = dest.join(&shipped.spec.topology);
    std::fs::create_dir_all(topology.parent().unwrap()).unwrap();
    std::fs::copy(&shipped.topology_file, &topology).unwrap();
    if with_private {
        let private = dest.join(&shipped.spec.private_dir);
        std::fs::create_dir_all(&private).unwrap();
        for &id in shipped.topology.agents() {
            let file = shipped.private_file(id);
            std::fs::copy(&file, private.join(file.file_name().unwrap())).unwrap();
        }
    }
    dest
}

/// `program` with `args`, its output collected ([`Proc`]).
fn start(program: &Path, args: &[&str]) -> Proc {
    let mut command = Command::new(program);
    command.args(args);
    Proc::spawn(command)
}

/// The spy's JSON lines, by record type.
struct Recording {
    services: Vec<Value>,
    ports: Vec<Value>,
    publishers: Vec<Value>,
    samples: Vec<Value>,
    end: Value,
}

impl Recording {
    fn read(file: &Path) -> Recording {
        let text = std::fs::read_to_string(file).expect("spy recording");
        let mut rec = Recording {
            services: Vec::new(),
            ports: Vec::new(),
            publishers: Vec::new(),
            samples: Vec::new(),
            end: Value::Null,
        };
        for line in text.lines() {
            let v: Value = serde_json::from_str(line).expect("a JSON line");
            match v["record"].as_str().expect("record type") {
                "service" => rec.services.push(v),
                "port" => rec.ports.push(v),
                "publisher" => rec.publishers.push(v),
                "sample" => rec.samples.push(v),
                "end" => rec.end = v,
                other => panic!("unknown record {other:?}"),
            }
        }
        rec
    }

    fn service(&self, name: &str, pattern: &str) -> &Value {
        self.services
            .iter()
            .find(|s| s["name"] == name && s["pattern"] == pattern)
            .unwrap_or_else(|| panic!("no {pattern} service {name}"))
    }

    /// Sorted node names of the ports with `role` on service `(name, pattern)`.
    fn port_nodes(&self, name: &str, pattern: &str, role: &str) -> Vec<String> {
        let mut nodes: Vec<String> = self
            .ports
            .iter()
            .filter(|p| p["service"] == name && p["pattern"] == pattern && p["role"] == role)
            .map(|p| {
                p["node"]["name"]
                    .as_str()
                    .expect("port with a node")
                    .to_owned()
            })
            .collect();
        nodes.sort();
        nodes
    }

    fn samples_of<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a Value> + 'a {
        self.samples.iter().filter(move |s| s["service"] == name)
    }
}

fn u64_of(v: &Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not an integer: {v}"))
}

/// A float recorded as a string in shortest round-trip notation.
fn f64_of(v: &Value) -> f64 {
    v.as_str()
        .unwrap_or_else(|| panic!("not a float string: {v}"))
        .parse()
        .unwrap()
}

fn text(v: &Value) -> String {
    v.as_str()
        .unwrap_or_else(|| panic!("not a string: {v}"))
        .to_owned()
}

fn sorted(mut names: Vec<String>) -> Vec<String> {
    names.sort();
    names
}

/// `nodes` and the spy's node, sorted.
fn with_observer(mut nodes: Vec<String>) -> Vec<String> {
    nodes.push(OBSERVER_NODE_NAME.to_owned());
    sorted(nodes)
}

/// The layout a service declares for one message part, as `(type name, size, alignment,
/// slice)`.
fn layout(part: &Value) -> (String, u64, u64, bool) {
    (
        part["name"].as_str().unwrap().to_owned(),
        u64_of(&part["size"]),
        u64_of(&part["alignment"]),
        part["slice"].as_bool().unwrap(),
    )
}

fn fixed<T>(name: &str) -> (String, u64, u64, bool) {
    (
        name.to_owned(),
        size_of::<T>() as u64,
        align_of::<T>() as u64,
        false,
    )
}

/// Sum of the field sizes of each wire type. The patterns list every field without `..`, so
/// adding a field to a wire type stops this test from compiling until it is reviewed here.
fn field_bytes() -> (usize, usize, usize, usize) {
    let WireTick {
        kind,
        stage,
        k,
        t,
        t_next,
        s,
        h,
        mu,
    } = WireTick::default();
    let tick = size_of_val(&kind)
        + size_of_val(&stage)
        + size_of_val(&k)
        + size_of_val(&t)
        + size_of_val(&t_next)
        + size_of_val(&s)
        + size_of_val(&h)
        + size_of_val(&mu);
    let EstimateHeader { k, stage, agent } = EstimateHeader::default();
    let header = size_of_val(&k) + size_of_val(&stage) + size_of_val(&agent);
    let Done {
        k,
        stage,
        agent,
        status,
        kind,
        error_norm,
    } = Done::default();
    let done = size_of_val(&k)
        + size_of_val(&stage)
        + size_of_val(&agent)
        + size_of_val(&status)
        + size_of_val(&kind)
        + size_of_val(&error_norm);
    let PublicKey { agent, key } = PublicKey::default();
    let public_key = size_of_val(&agent) + size_of_val(&key);
    (tick, header, done, public_key)
}

#[test]
fn the_wire_carries_only_clock_data_and_varpi_and_the_coordinator_needs_no_private_file() {
    check_the_wire(false);
}

#[test]
fn the_masked_mode_adds_only_one_public_key_per_agent_before_the_first_tick() {
    check_the_wire(true);
}

/// The whole check, in the plain mode or the masked mode. One test at a time ([`serial`]):
/// each starts eight processes, and the spy must keep up with the run on a two-core machine.
fn check_the_wire(masked: bool) {
    let _serial = serial();
    let dir = scratch(if masked {
        "privacy-wire-masked"
    } else {
        "privacy-wire"
    });
    let setup = Setup {
        masked,
        mode: if masked {
            &["--privacy", "masked"]
        } else {
            &[]
        },
        full: copy_scenario(&dir.join("full"), true),
        public: copy_scenario(&dir.join("public"), false),
        sim: dir.join("sim"),
        out: dir.join("procs"),
        recording: dir.join("spy.jsonl"),
        run: run_id("privwire"),
    };
    let scn = Scenario::load(&setup.full, &Overrides::default()).unwrap();
    check_the_coordinators_copy_is_public(&setup.public, scn.topology.agents());
    simulate(&setup.full, &setup.sim, setup.mode);
    let pid_of = record_the_wire(&setup, &scn);
    let (ticks, rounds) = check_the_run_against_the_simulator(&setup, &scn);
    let rec = Recording::read(&setup.recording);
    assert_eq!(rec.end["reason"], "stop", "{}", rec.end);
    assert_eq!(u64_of(&rec.end["samples"]), rec.samples.len() as u64);

    let wire = Wire::new(&setup, &scn, ticks, rounds, rec, pid_of);
    wire.check_the_service_list();
    wire.check_the_message_types();
    wire.check_the_ports();
    let senders = wire.senders();
    wire.check_the_estimates(&senders);
    let clock_samples = wire.check_the_clock(&senders);
    wire.check_the_done_reports(&senders);
    wire.check_the_keys(&senders, &clock_samples);
    wire.check_that_nothing_else_was_sent();
}

/// The mode, the paths and the run id of one wire check.
struct Setup {
    masked: bool,
    mode: &'static [&'static str],
    /// The scenario with its private files, for the agents and the simulator.
    full: PathBuf,
    /// The scenario without any private file, for the coordinator.
    public: PathBuf,
    sim: PathBuf,
    out: PathBuf,
    recording: PathBuf,
    run: String,
}

/// Checks that the coordinator's copy holds the public file (its topology sits beside it, as
/// in the repository) and nothing private.
fn check_the_coordinators_copy_is_public(public: &Path, ids: &[u32]) {
    let entries: Vec<String> = std::fs::read_dir(public)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(entries, vec!["scenario.toml".to_owned()]);
    let public_scn = Scenario::load(public, &Overrides::default()).unwrap();
    assert!(!public.join(&public_scn.spec.private_dir).exists());
    for &id in ids {
        assert!(
            public_scn.load_private(id).is_err(),
            "agent {id}'s private file is reachable from the coordinator's copy"
        );
    }
}

/// Runs the coordinator on the public copy, the spy, then the agents on the full copy, checks
/// that every process succeeded and the run left no files, and returns each node's pid.
fn record_the_wire(setup: &Setup, scn: &Scenario) -> BTreeMap<String, u32> {
    let (run, mode) = (setup.run.as_str(), setup.mode);
    let n = scn.topology.n();
    let out_s = setup.out.to_str().unwrap();
    let rec_s = setup.recording.to_str().unwrap();
    // Every process of the test, with its label; those still running when the test fails
    // are killed on drop.
    let mut procs: Vec<(String, Proc)> = Vec::new();
    let mut coordinator_args = vec![
        "run",
        "--scenario",
        setup.public.to_str().unwrap(),
        "--run",
        run,
        "--out",
        out_s,
        // The wire of one coordinator round per stage, checked round by round below.
        "--protocol",
        "per-stage",
    ];
    coordinator_args.extend_from_slice(mode);
    procs.push((
        "coordinator".to_owned(),
        start(&bin("coordinator"), &coordinator_args),
    ));
    let ready = procs[0].1.wait_line("dptco-services-ready");
    assert_eq!(ready, format!("dptco-services-ready {run}"));
    procs.push((
        "spy".to_owned(),
        start(
            Path::new(env!("CARGO_BIN_EXE_spy")),
            &["--run", run, "--out", rec_s, "--timeout-secs", "600"],
        ),
    ));
    let attached = procs[1].1.wait_line("spy-attached");
    let key_services = if setup.masked { n } else { 0 };
    assert_eq!(
        attached,
        // Clock and done (pub/sub and event each), per agent an estimate and a wake-up service.
        format!("spy-attached {run} {}", 4 + 2 * n + key_services)
    );
    for &id in scn.topology.agents() {
        let id_text = id.to_string();
        let mut agent_args = vec![
            "--scenario",
            setup.full.to_str().unwrap(),
            "--id",
            &id_text,
            "--run",
            run,
            "--out",
            out_s,
        ];
        agent_args.extend_from_slice(mode);
        procs.push((format!("agent {id}"), start(&bin("agent"), &agent_args)));
    }
    for (label, p) in &mut procs {
        let (status, stderr) = p.finish(LIMIT, label);
        assert!(
            status.success(),
            "{label} exited with {status}; its log:\n{stderr}"
        );
    }
    let pid_of: BTreeMap<String, u32> = procs
        .iter()
        .enumerate()
        .map(|(i, (_, p))| {
            let node = match i {
                0 => COORDINATOR_NODE_NAME.to_owned(),
                1 => OBSERVER_NODE_NAME.to_owned(),
                _ => dptco_iox::agent_node_name(i - 2),
            };
            (node, p.pid() as u32)
        })
        .collect();
    drop(procs);
    dptco_iox::cleanup_run(run).unwrap();
    assert_eq!(dptco_iox::leftover_files(run), Vec::<PathBuf>::new());
    pid_of
}

/// Checks that the run succeeded without private files for the coordinator, bit-identical to
/// the simulator on the full copy (in the masked mode the masks are fresh random draws in each
/// run, so only the shape of the trajectories is compared); returns `(ticks, rounds)`.
fn check_the_run_against_the_simulator(setup: &Setup, scn: &Scenario) -> (u64, u64) {
    let (out, sim) = (&setup.out, &setup.sim);
    let stages = scn.spec.schedule.scheme.stages() as u64;
    let record = summary(out);
    assert_eq!(record["mode"], "processes");
    assert!(record["failure"].is_null(), "{}", record["failure"]);
    let ticks = u64_of(&record["ticks"]);
    let rounds = u64_of(&record["rounds"]);
    assert_eq!(rounds, ticks * stages);
    assert_eq!(record["rounds"], summary(sim)["rounds"]);
    for &id in scn.topology.agents() {
        let (header, rows) = csv(out, id);
        if setup.masked {
            let (sim_header, sim_rows) = csv(sim, id);
            assert_eq!(
                (&header, rows.len()),
                (&sim_header, sim_rows.len()),
                "agent {id}"
            );
        } else {
            assert_eq!((header.clone(), rows.clone()), csv(sim, id), "agent {id}");
        }
        assert_eq!(rows.len() as u64, ticks + 1, "agent {id}: one row per tick");
    }
    (ticks, rounds)
}

/// A clock sample's kind, as a [`TickKind`].
fn tick_kind(s: &Value) -> Option<TickKind> {
    TickKind::from_u32(u64_of(&s["kind"]) as u32)
}

/// The node that published each sample, as resolved by the spy on a publisher's first sample.
struct Senders(BTreeMap<(String, String), String>);

impl Senders {
    /// The node name of the publisher of sample `s`.
    fn of(&self, s: &Value) -> &str {
        let key = (text(&s["service"]), text(&s["origin"]));
        self.0
            .get(&key)
            .unwrap_or_else(|| panic!("sample from an unknown publisher: {s}"))
    }
}

/// One recorded run: the spy's recording and what the checks need to know about the run.
struct Wire<'a> {
    topo: &'a dptco_formats::topology::Topology,
    ids: &'a [u32],
    n: usize,
    dim: usize,
    stages: u64,
    ticks: u64,
    rounds: u64,
    out: &'a Path,
    rec: Recording,
    pid_of: BTreeMap<String, u32>,
    clock: String,
    done: String,
    varpi: Vec<String>,
    key: Vec<String>,
    wake: Vec<String>,
}

/// The two messaging patterns of iceoryx2, as the spy names them.
const PS: &str = "publish_subscribe";
const EV: &str = "event";

impl<'a> Wire<'a> {
    /// The run's facts and service names; key services only in the masked mode.
    fn new(
        setup: &'a Setup,
        scn: &'a Scenario,
        ticks: u64,
        rounds: u64,
        rec: Recording,
        pid_of: BTreeMap<String, u32>,
    ) -> Wire<'a> {
        let run = &setup.run;
        let n = scn.topology.n();
        let key_services = if setup.masked { n } else { 0 };
        Wire {
            topo: &scn.topology,
            ids: scn.topology.agents(),
            n,
            dim: scn.spec.dimension,
            stages: scn.spec.schedule.scheme.stages() as u64,
            ticks,
            rounds,
            out: &setup.out,
            rec,
            pid_of,
            clock: format!("dptco/{run}/clock"),
            done: format!("dptco/{run}/done"),
            varpi: (0..n).map(|j| format!("dptco/{run}/varpi/{j}")).collect(),
            key: (0..key_services)
                .map(|j| format!("dptco/{run}/key/{j}"))
                .collect(),
            wake: (0..n).map(|j| format!("dptco/{run}/wake/{j}")).collect(),
        }
    }

    /// The agents that read agent `j`'s services: its neighbours.
    fn readers(&self, j: usize) -> Vec<usize> {
        (0..self.n)
            .filter(|&i| self.topo.neighbours(i).iter().any(|(m, _)| *m == j))
            .collect()
    }

    /// Checks that the services are exactly the clock, the done signals, one estimate service
    /// and one wake-up event service per agent (and, masked, one key service per agent).
    fn check_the_service_list(&self) {
        let rec = &self.rec;
        let mut expected = BTreeSet::new();
        for name in [&self.clock, &self.done] {
            expected.insert((name.clone(), PS.to_owned()));
            expected.insert((name.clone(), EV.to_owned()));
        }
        for name in self.varpi.iter().chain(&self.key) {
            expected.insert((name.clone(), PS.to_owned()));
        }
        for name in &self.wake {
            expected.insert((name.clone(), EV.to_owned()));
        }
        let listed: BTreeSet<(String, String)> = rec
            .services
            .iter()
            .map(|s| {
                assert_eq!(s["observed"], true, "the spy could not attach to {s}");
                let name = s["name"].as_str().unwrap().to_owned();
                (name, s["pattern"].as_str().unwrap().to_owned())
            })
            .collect();
        assert_eq!(
            listed.len(),
            rec.services.len(),
            "a service is listed twice"
        );
        assert_eq!(listed, expected);
    }

    /// Checks that the declared message types are the wire types and nothing else.
    fn check_the_message_types(&self) {
        let (rec, n) = (&self.rec, self.n);
        let (tick_bytes, header_bytes, done_bytes, key_bytes) = field_bytes();
        assert_eq!((tick_bytes, size_of::<WireTick>()), (56, 56));
        assert_eq!((header_bytes, size_of::<EstimateHeader>()), (16, 16));
        assert_eq!((done_bytes, size_of::<Done>()), (32, 32));
        assert_eq!((key_bytes, size_of::<PublicKey>()), (36, 36));
        let unit = ("()".to_owned(), 0, 1, false);
        let iceoryx_header = layout(&rec.service(&self.clock, PS)["header"]);
        assert!(
            iceoryx_header.0.starts_with("iceoryx2::"),
            "{iceoryx_header:?}"
        );
        let s = rec.service(&self.clock, PS);
        assert_eq!(
            layout(&s["payload"]),
            fixed::<WireTick>("dptco.wire.Tick.v1")
        );
        assert_eq!(layout(&s["user_header"]), unit);
        assert_eq!(u64_of(&s["max_writers"]), 1, "one clock publisher");
        assert_eq!(u64_of(&s["max_readers"]), (n + OBSERVER_SLOTS) as u64);
        let s = rec.service(&self.done, PS);
        assert_eq!(layout(&s["payload"]), fixed::<Done>("dptco.wire.Done.v2"));
        assert_eq!(layout(&s["user_header"]), unit);
        assert_eq!(u64_of(&s["max_writers"]), n as u64);
        assert_eq!(u64_of(&s["max_readers"]), (1 + OBSERVER_SLOTS) as u64);
        for (j, name) in self.varpi.iter().enumerate() {
            let s = rec.service(name, PS);
            assert_eq!(
                layout(&s["payload"]),
                ("f64".to_owned(), 8, align_of::<f64>() as u64, true),
                "{name}: a slice of f64"
            );
            assert_eq!(
                layout(&s["user_header"]),
                fixed::<EstimateHeader>("dptco.wire.EstimateHeader.v1")
            );
            assert_eq!(u64_of(&s["max_writers"]), 1, "{name}: one publisher");
            assert_eq!(
                u64_of(&s["max_readers"]),
                (self.readers(j).len() + OBSERVER_SLOTS) as u64
            );
        }
        for (j, name) in self.key.iter().enumerate() {
            let s = rec.service(name, PS);
            assert_eq!(
                layout(&s["payload"]),
                fixed::<PublicKey>("dptco.wire.PublicKey.v1")
            );
            assert_eq!(layout(&s["user_header"]), unit);
            assert_eq!(u64_of(&s["max_writers"]), 1, "{name}: one publisher");
            assert_eq!(
                u64_of(&s["max_readers"]),
                (self.readers(j).len() + OBSERVER_SLOTS) as u64
            );
        }
        for s in rec.services.iter().filter(|s| s["pattern"] == PS) {
            assert_eq!(layout(&s["header"]), iceoryx_header, "{}", s["name"]);
        }
    }

    /// Checks who holds which port, listed by the spy once every process had connected. Node
    /// names are checked against the pids of the processes started here.
    fn check_the_ports(&self) {
        let rec = &self.rec;
        for p in &rec.ports {
            let node = &p["node"];
            let name = node["name"].as_str().expect("every port has a node");
            assert_eq!(
                u64_of(&node["pid"]),
                self.pid_of[name] as u64,
                "port {p}: node {name} is not owned by the {name} process"
            );
        }
        self.check_the_clock_and_done_ports();
        self.check_the_estimate_and_key_ports();
        assert!(
            rec.ports
                .iter()
                .all(|p| p["node"]["name"] != OBSERVER_NODE_NAME
                    || p["role"] == "subscriber"
                    || p["role"] == "listener"),
            "the spy only reads"
        );
    }

    /// Checks that the coordinator writes the clock and the agents read it, and the reverse
    /// for the done signals, the spy reading both.
    fn check_the_clock_and_done_ports(&self) {
        let rec = &self.rec;
        let agents: Vec<String> = (0..self.n).map(dptco_iox::agent_node_name).collect();
        let coordinator = vec![COORDINATOR_NODE_NAME.to_owned()];
        let (clock, done) = (&self.clock, &self.done);
        assert_eq!(rec.port_nodes(clock, PS, "publisher"), coordinator);
        assert_eq!(
            rec.port_nodes(clock, PS, "subscriber"),
            with_observer(agents.clone())
        );
        assert_eq!(rec.port_nodes(clock, EV, "notifier"), coordinator);
        assert_eq!(
            rec.port_nodes(clock, EV, "listener"),
            with_observer(agents.clone())
        );
        assert_eq!(rec.port_nodes(done, PS, "publisher"), agents);
        assert_eq!(
            rec.port_nodes(done, PS, "subscriber"),
            with_observer(coordinator.clone())
        );
        assert_eq!(rec.port_nodes(done, EV, "notifier"), agents);
        assert_eq!(
            rec.port_nodes(done, EV, "listener"),
            with_observer(coordinator.clone())
        );
    }

    /// Checks that each agent's estimate (and key) service is written by that agent alone,
    /// with room for `dim` values, and read by its neighbours and the spy.
    fn check_the_estimate_and_key_ports(&self) {
        let (rec, dim) = (&self.rec, self.dim);
        for (j, name) in self.varpi.iter().enumerate() {
            assert_eq!(
                rec.port_nodes(name, PS, "publisher"),
                vec![dptco_iox::agent_node_name(j)],
                "{name} is published by agent {j} only"
            );
            let publisher = rec
                .ports
                .iter()
                .find(|p| &p["service"] == name && p["role"] == "publisher")
                .unwrap();
            assert_eq!(
                u64_of(&publisher["max_slice_len"]),
                dim as u64,
                "{name}: room for exactly {dim} values per sample"
            );
            let expected = self
                .readers(j)
                .into_iter()
                .map(dptco_iox::agent_node_name)
                .collect();
            assert_eq!(
                rec.port_nodes(name, PS, "subscriber"),
                with_observer(expected)
            );
        }
        for (j, name) in self.key.iter().enumerate() {
            assert_eq!(
                rec.port_nodes(name, PS, "publisher"),
                vec![dptco_iox::agent_node_name(j)],
                "{name} is published by agent {j} only"
            );
            let expected = self
                .readers(j)
                .into_iter()
                .map(dptco_iox::agent_node_name)
                .collect();
            assert_eq!(
                rec.port_nodes(name, PS, "subscriber"),
                with_observer(expected)
            );
        }
    }

    /// The publisher of every sample, each checked against the pid of its process.
    fn senders(&self) -> Senders {
        Senders(
            self.rec
                .publishers
                .iter()
                .map(|p| {
                    let name = p["node"]["name"].as_str().expect("publisher with a node");
                    assert_eq!(u64_of(&p["node"]["pid"]), self.pid_of[name] as u64, "{p}");
                    let key = (text(&p["service"]), text(&p["id"]));
                    (key, name.to_owned())
                })
                .collect(),
        )
    }

    /// Checks the estimates: from their own agent only, exactly `dim` values, every round's
    /// tag in order, and the values the agents wrote to their trajectory files.
    fn check_the_estimates(&self, senders: &Senders) {
        let (dim, ids) = (self.dim, self.ids);
        let mut tags = vec![(0, 0)];
        for k in 0..self.ticks {
            for stage in 1..self.stages {
                tags.push((k, stage));
            }
            tags.push((k + 1, 0));
        }
        for (j, name) in self.varpi.iter().enumerate() {
            let samples: Vec<&Value> = self.rec.samples_of(name).collect();
            assert_eq!(
                samples.len() as u64,
                self.rounds + 1,
                "{name}: initial + one per round"
            );
            let (header, rows) = csv(self.out, ids[j]);
            let columns: Vec<usize> = (1..=dim)
                .map(|c| {
                    header
                        .iter()
                        .position(|h| *h == format!("varpi{c}"))
                        .unwrap()
                })
                .collect();
            let mut at_tick_ends = 0;
            for (sample, &tag) in samples.iter().zip(&tags) {
                assert_eq!(sample["type"], "estimate");
                assert_eq!(u64_of(&sample["agent"]), j as u64, "{sample}");
                assert_eq!(
                    senders.of(sample),
                    dptco_iox::agent_node_name(j),
                    "{sample}"
                );
                assert_eq!(
                    (u64_of(&sample["k"]), u64_of(&sample["stage"])),
                    tag,
                    "{name}"
                );
                let values: Vec<f64> = sample["varpi"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(f64_of)
                    .collect();
                assert_eq!(values.len(), dim, "{sample}");
                if tag.1 == 0 {
                    let row = &rows[tag.0 as usize];
                    for (c, value) in columns.iter().zip(&values) {
                        assert_eq!(
                            row[*c].to_bits(),
                            value.to_bits(),
                            "agent {}: varpi tagged {tag:?} differs from row {} of its file",
                            ids[j],
                            tag.0
                        );
                    }
                    at_tick_ends += 1;
                }
            }
            assert_eq!(at_tick_ends, self.ticks + 1);
        }
    }

    /// Checks the clock: the start-up barrier, every round in order, Stop; only from the
    /// coordinator. The end of each tick is the time of the next row of the trajectory files.
    /// Returns the clock samples.
    fn check_the_clock(&self, senders: &Senders) -> Vec<&Value> {
        let stages = self.stages;
        let clock_samples: Vec<&Value> = self.rec.samples_of(&self.clock).collect();
        assert_eq!(clock_samples.len() as u64, self.rounds + 2);
        assert_eq!(tick_kind(clock_samples[0]), Some(TickKind::Connected));
        assert_eq!(
            tick_kind(clock_samples.last().unwrap()),
            Some(TickKind::Stop)
        );
        let (header, rows) = csv(self.out, self.ids[0]);
        let t_column = header.iter().position(|h| h == "t").unwrap();
        for (i, s) in clock_samples[1..clock_samples.len() - 1].iter().enumerate() {
            let i = i as u64;
            let (k, stage) = (i / stages, i % stages);
            assert_eq!(s["type"], "tick");
            assert_eq!(tick_kind(s), Some(TickKind::Run), "{s}");
            assert_eq!((u64_of(&s["k"]), u64_of(&s["stage"])), (k, stage));
            assert_eq!(f64_of(&s["t_next"]), rows[k as usize + 1][t_column], "{s}");
        }
        for s in &clock_samples {
            assert_eq!(senders.of(s), COORDINATOR_NODE_NAME, "{s}");
        }
        clock_samples
    }

    /// Checks the done signals: hello, ready and one report per round from each agent, sent
    /// by that agent.
    fn check_the_done_reports(&self, senders: &Senders) {
        let stages = self.stages;
        let mut per_agent: BTreeMap<u64, Vec<&Value>> = BTreeMap::new();
        for s in self.rec.samples_of(&self.done) {
            assert_eq!(s["type"], "done");
            assert_eq!(u64_of(&s["status"]), Done::STATUS_OK as u64, "{s}");
            // The error norm exists for error-controlled ticks only: on a fixed schedule it is
            // 0 in every report (tests/adaptive.rs checks what it is on an adaptive one).
            assert_eq!(f64_of(&s["error_norm"]).to_bits(), 0.0f64.to_bits(), "{s}");
            let agent = u64_of(&s["agent"]);
            assert_eq!(
                senders.of(s),
                dptco_iox::agent_node_name(agent as usize),
                "{s}"
            );
            per_agent.entry(agent).or_default().push(s);
        }
        assert_eq!(per_agent.len(), self.n);
        for reports in per_agent.values() {
            assert_eq!(reports.len() as u64, self.rounds + 2);
            let kinds: Vec<_> = reports
                .iter()
                .map(|s| DoneKind::from_u32(u64_of(&s["kind"]) as u32))
                .collect();
            assert_eq!(kinds[..2], [Some(DoneKind::Hello), Some(DoneKind::Ready)]);
            for (i, s) in reports[2..].iter().enumerate() {
                let i = i as u64;
                assert_eq!(kinds[i as usize + 2], Some(DoneKind::Round));
                assert_eq!(
                    (u64_of(&s["k"]), u64_of(&s["stage"])),
                    (i / stages, i % stages)
                );
            }
        }
    }

    /// Checks the keys (masked): one public key per agent, from that agent, received no later
    /// than the drain that received the first round's tick (every key is sent before its
    /// agent is ready, and the coordinator sends the first tick once every agent is ready).
    fn check_the_keys(&self, senders: &Senders, clock_samples: &[&Value]) {
        let first_run_drain = clock_samples
            .iter()
            .find(|s| tick_kind(s) == Some(TickKind::Run))
            .map(|s| u64_of(&s["drain"]))
            .expect("a first round");
        let mut seen_keys = BTreeSet::new();
        for (j, name) in self.key.iter().enumerate() {
            let samples: Vec<&Value> = self.rec.samples_of(name).collect();
            assert_eq!(samples.len(), 1, "{name}: exactly one key");
            let s = samples[0];
            assert_eq!(s["type"], "public_key", "{s}");
            assert_eq!(u64_of(&s["agent"]), j as u64, "{s}");
            assert_eq!(senders.of(s), dptco_iox::agent_node_name(j), "{s}");
            assert!(
                u64_of(&s["drain"]) <= first_run_drain,
                "{s} after the first tick"
            );
            let key_hex = text(&s["key"]);
            assert_eq!(key_hex.len(), 64, "{s}");
            assert_ne!(key_hex, "0".repeat(64));
            assert!(seen_keys.insert(key_hex), "two agents with one key");
        }
    }

    /// Checks that nothing else was sent: estimates, ticks, done reports and keys are all the
    /// samples.
    fn check_that_nothing_else_was_sent(&self) {
        let (n, rounds) = (self.n as u64, self.rounds);
        assert_eq!(
            self.rec.samples.len() as u64,
            n * (rounds + 1) + (rounds + 2) + n * (rounds + 2) + self.key.len() as u64,
            "estimates + ticks + done reports (+ keys)"
        );
    }
}
