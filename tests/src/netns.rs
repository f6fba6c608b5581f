//! Three emulated hosts for the zenoh tests: network namespaces A, B and C joined by veth
//! pairs, A the hub ([`Hosts`]), and the run's processes started inside them with
//! `ip netns exec`.
//!
//! Layout (the same as `scripts/hosts3.sh`): a veth pair A-B on 10.213.1.0/24 (A is
//! 10.213.1.1, B 10.213.1.2) and one A-C on 10.213.2.0/24 (A 10.213.2.1, C 10.213.2.2); B
//! and C route to each other's link through A. The coordinator listens on [`HUB`] in A. The
//! veth ends are created directly inside the namespaces, so nothing is added to the host's own
//! network namespace, and the namespaces have no link to it: every packet of a test stays
//! inside namespaces the test made. Since every [`Hosts`] has its own network stacks, two of
//! them may use the same addresses and ports at the same time.
//!
//! Creating namespaces needs root: [`Hosts::new`] panics with a message saying so (the tests
//! fail, they are never skipped silently).

use crate::{bin, Proc};
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};

/// The coordinator's address: A's end of the A-B link.
pub const HUB: &str = "10.213.1.1";
/// The port the coordinator listens on (inside namespace A).
pub const PORT: u16 = 7447;

/// One of the three emulated hosts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Host {
    /// The hub: the coordinator and the first third of the agents.
    A,
    /// The second third of the agents.
    B,
    /// The last third of the agents.
    C,
}

impl Host {
    fn index(self) -> usize {
        match self {
            Host::A => 0,
            Host::B => 1,
            Host::C => 2,
        }
    }

    /// The host of agent `id` (1-based) of a run of `n` agents: agents are split in three
    /// consecutive thirds, so that for six agents 1-2 are on A, 3-4 on B and 5-6 on C.
    pub fn of_agent(id: u32, n: u32) -> Host {
        assert!(id >= 1 && id <= n, "agent {id} of {n}");
        match (id - 1) * 3 / n {
            0 => Host::A,
            1 => Host::B,
            _ => Host::C,
        }
    }
}

/// The hub's zenoh endpoint, `tcp/10.213.1.1:7447`.
pub fn endpoint() -> String {
    format!("tcp/{HUB}:{PORT}")
}

/// Panics unless this process is root and `ip netns` works: the tests of networked runs must
/// fail loudly where they cannot run.
pub fn require_root() {
    // SAFETY: geteuid(2) has no preconditions.
    let euid = unsafe { libc::geteuid() };
    assert_eq!(
        euid, 0,
        "these tests create network namespaces and veth pairs and must run as root \
         (effective uid is {euid}); run them with sudo"
    );
    let o = Command::new("ip")
        .args(["netns", "list"])
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| panic!("cannot run `ip netns list` (is iproute2 installed?): {e}"));
    assert!(
        o.status.success(),
        "`ip netns list` fails, network namespaces are not available here: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Run `ip ARGS`; panics with its stderr if it fails.
pub fn ip(args: &[&str]) {
    let o = ip_output(args);
    assert!(
        o.status.success(),
        "`ip {}` failed: {}",
        args.join(" "),
        String::from_utf8_lossy(&o.stderr)
    );
}

fn ip_output(args: &[&str]) -> Output {
    Command::new("ip")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("start ip")
}

/// The names of the network namespaces that exist now.
pub fn namespaces() -> Vec<String> {
    let o = ip_output(&["netns", "list"]);
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .map(str::to_string)
        .collect()
}

/// Pids of the processes inside a namespace (`ip netns pids`).
fn pids_in(ns: &str) -> Vec<i32> {
    let o = ip_output(&["netns", "pids", ns]);
    String::from_utf8_lossy(&o.stdout)
        .split_whitespace()
        .filter_map(|p| p.parse().ok())
        .collect()
}

/// How [`Hosts::cut`] cuts a host off.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cut {
    /// The hub's end of the host's veth pair taken down (`ip link set to-b down` in A), on the
    /// coordinator's side.
    HubEnd,
    /// The host's own end taken down (`ip link set to-a down` in B), on the agents' side.
    HostEnd,
    /// Both ends left up and every frame between them lost without an answer, as behind a
    /// broken cable past a switch: each end's neighbour entry for the other points to a
    /// hardware address no one has.
    Silent,
}

static COUNTER: AtomicUsize = AtomicUsize::new(0);

/// Three network namespaces joined by veth pairs (see the module doc); removed, with their
/// links and whatever still runs inside them, on drop or by [`Hosts::remove`].
pub struct Hosts {
    names: Vec<String>,
    removed: bool,
}

impl Hosts {
    /// Creates the three hosts; the namespace names hold `label`, this process's id and a
    /// counter, so that every test (and every test process) has its own.
    pub fn new(label: &str) -> Hosts {
        require_root();
        let n = COUNTER.fetch_add(1, Ordering::SeqCst);
        let pid = std::process::id();
        let mut hosts = Hosts {
            names: Vec::new(),
            removed: false,
        };
        // Each namespace is recorded as soon as it exists, so that a failure half-way
        // through still removes what was made.
        for h in ["a", "b", "c"] {
            let name = format!("dptco-{label}-{pid}-{n}-{h}");
            ip(&["netns", "add", &name]);
            hosts.names.push(name);
        }
        let [a, b, c] = [hosts.ns(Host::A), hosts.ns(Host::B), hosts.ns(Host::C)];
        for ns in [a, b, c] {
            ip(&["-n", ns, "link", "set", "lo", "up"]);
        }
        ip(&[
            "link", "add", "to-b", "netns", a, "type", "veth", "peer", "name", "to-a", "netns", b,
        ]);
        ip(&[
            "link", "add", "to-c", "netns", a, "type", "veth", "peer", "name", "to-a", "netns", c,
        ]);
        ip(&["-n", a, "addr", "add", "10.213.1.1/24", "dev", "to-b"]);
        ip(&["-n", b, "addr", "add", "10.213.1.2/24", "dev", "to-a"]);
        ip(&["-n", a, "addr", "add", "10.213.2.1/24", "dev", "to-c"]);
        ip(&["-n", c, "addr", "add", "10.213.2.2/24", "dev", "to-a"]);
        for (ns, dev) in [(a, "to-b"), (a, "to-c"), (b, "to-a"), (c, "to-a")] {
            ip(&["-n", ns, "link", "set", dev, "up"]);
        }
        ip(&[
            "-n",
            b,
            "route",
            "add",
            "10.213.2.0/24",
            "via",
            "10.213.1.1",
        ]);
        ip(&[
            "-n",
            c,
            "route",
            "add",
            "10.213.1.0/24",
            "via",
            "10.213.2.1",
        ]);
        hosts
    }

    /// The namespace of a host.
    pub fn ns(&self, host: Host) -> &str {
        &self.names[host.index()]
    }

    /// The names of the three namespaces.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// `ip netns exec NS BIN` (the command execs `BIN`, so its pid is the binary's).
    pub fn command(&self, host: Host, binary: &Path) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", self.ns(host)]).arg(binary);
        c
    }

    /// Cuts host `host` off from the others (a partition) in the way `cut` says: from then on
    /// it can neither send to nor receive from the hub, nor through it from the third host.
    pub fn cut(&self, host: Host, cut: Cut) {
        let (hub_dev, hub_addr, host_addr) = match host {
            Host::A => panic!("A is the hub; cut B or C"),
            Host::B => ("to-b", "10.213.1.1", "10.213.1.2"),
            Host::C => ("to-c", "10.213.2.1", "10.213.2.2"),
        };
        let (a, other) = (self.ns(Host::A), self.ns(host));
        match cut {
            Cut::HubEnd => ip(&["-n", a, "link", "set", hub_dev, "down"]),
            Cut::HostEnd => ip(&["-n", other, "link", "set", "to-a", "down"]),
            Cut::Silent => {
                // Each end sends its frames to a hardware address no one has; the other end
                // drops them, and no error comes back.
                for (ns, dev, peer, mac) in [
                    (a, hub_dev, host_addr, "02:00:00:00:00:0b"),
                    (other, "to-a", hub_addr, "02:00:00:00:00:0a"),
                ] {
                    ip(&[
                        "-n",
                        ns,
                        "neigh",
                        "replace",
                        peer,
                        "lladdr",
                        mac,
                        "dev",
                        dev,
                        "nud",
                        "permanent",
                    ]);
                }
            }
        }
    }

    /// Kills (by pid) whatever still runs inside the namespaces, then deletes them (which
    /// deletes their veth ends). Returns the namespaces that could not be removed.
    fn teardown(&mut self) -> Vec<String> {
        self.removed = true;
        for ns in &self.names {
            for pid in pids_in(ns) {
                crate::try_signal(pid, libc::SIGKILL);
            }
        }
        for ns in &self.names {
            if !pids_in(ns).is_empty() {
                crate::wait_until(std::time::Duration::from_secs(5), || pids_in(ns).is_empty());
            }
            let _ = ip_output(&["netns", "delete", ns]);
        }
        let left = namespaces();
        self.names
            .iter()
            .filter(|n| left.contains(n))
            .cloned()
            .collect()
    }

    /// Removes the hosts now and asserts that none of their namespaces remains.
    pub fn remove(mut self) {
        let left = self.teardown();
        assert!(left.is_empty(), "namespaces left: {left:?}");
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        if !self.removed {
            let left = self.teardown();
            if !left.is_empty() {
                eprintln!("network namespaces could not be removed: {left:?}");
            }
        }
    }
}

/// A zenoh run across [`Hosts`]: where its processes find the scenario, the run key and the
/// output directory, and the flags common to every one of them.
pub struct NetRun<'a> {
    pub hosts: &'a Hosts,
    pub scenario: &'a Path,
    pub out: &'a Path,
    pub run: &'a str,
    pub key: &'a Path,
    /// Given to every process (e.g. `--max-step 0.01`).
    pub extra: &'a [&'a str],
}

impl NetRun<'_> {
    fn common(&self, c: &mut Command) {
        // Each process logs what a user sees by default (the tests check that zenoh's own
        // lines stay out of it).
        c.env_remove("RUST_LOG");
        c.arg("--scenario")
            .arg(self.scenario)
            .args(["--run", self.run, "--out"])
            .arg(self.out)
            .args(["--transport", "zenoh", "--run-key"])
            .arg(self.key)
            .args(self.extra);
    }

    /// `coordinator run` in A, listening on [`endpoint`].
    pub fn spawn_coordinator(&self) -> Proc {
        let mut c = self.hosts.command(Host::A, &bin("coordinator"));
        c.arg("run");
        self.common(&mut c);
        c.args(["--listen", &endpoint()]);
        Proc::spawn(c)
    }

    /// `agent --id ID` on `host`, connecting to [`endpoint`].
    pub fn spawn_agent(&self, id: u32, host: Host) -> Proc {
        let mut c = self.hosts.command(host, &bin("agent"));
        self.common(&mut c);
        c.args(["--id", &id.to_string(), "--connect", &endpoint()]);
        Proc::spawn(c)
    }

    /// The coordinator, then agents `1..=n`, each on [`Host::of_agent`].
    pub fn spawn_all(&self, n: u32) -> (Proc, Vec<Proc>) {
        let coordinator = self.spawn_coordinator();
        let agents = (1..=n)
            .map(|id| self.spawn_agent(id, Host::of_agent(id, n)))
            .collect();
        (coordinator, agents)
    }
}

/// A new run key written by `coordinator keygen` to `dir/run.key`.
pub fn keygen(dir: &Path) -> std::path::PathBuf {
    let key = dir.join("run.key");
    let o = crate::coordinator(&["keygen", "--out", key.to_str().unwrap()]);
    assert!(
        o.status.success(),
        "coordinator keygen failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    key
}
