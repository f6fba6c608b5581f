//! The key expressions of a run, all under `dptco/<run>/`, and how an index is read back from
//! one.

/// `dptco/<run>`: every key expression of the run starts with it.
pub fn root(run: &str) -> String {
    format!("dptco/{run}")
}

/// The clock: the coordinator's ticks to every agent.
pub fn clock(run: &str) -> String {
    format!("dptco/{run}/clock")
}

/// Agent `agent`'s reports to the coordinator.
pub fn done(run: &str, agent: usize) -> String {
    format!("dptco/{run}/done/{agent}")
}

/// Every agent's reports (the coordinator's subscription).
pub fn every_done(run: &str) -> String {
    format!("dptco/{run}/done/*")
}

/// Agent `agent`'s estimates, to the agents that read it.
pub fn varpi(run: &str, agent: usize) -> String {
    format!("dptco/{run}/varpi/{agent}")
}

/// Agent `agent`'s public key (masked privacy mode).
pub fn public_key(run: &str, agent: usize) -> String {
    format!("dptco/{run}/key/{agent}")
}

/// The coordinator's liveliness token.
pub fn coordinator_alive(run: &str) -> String {
    format!("dptco/{run}/alive/coordinator")
}

/// Agent `agent`'s liveliness token.
pub fn agent_alive(run: &str, agent: usize) -> String {
    format!("dptco/{run}/alive/agent/{agent}")
}

/// Every agent's liveliness token (the coordinator's liveliness subscription).
pub fn every_agent_alive(run: &str) -> String {
    format!("dptco/{run}/alive/agent/*")
}

/// The index that ends `key` after `prefix` and a `/`: `index_after("a/done/3", "a/done")` is
/// `Some(3)`.
pub fn index_after(key: &str, prefix: &str) -> Option<usize> {
    key.strip_prefix(prefix)?.strip_prefix('/')?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_key_lies_under_the_run_root() {
        let root = root("r1");
        for key in [
            clock("r1"),
            done("r1", 2),
            every_done("r1"),
            varpi("r1", 0),
            public_key("r1", 5),
            coordinator_alive("r1"),
            agent_alive("r1", 3),
            every_agent_alive("r1"),
        ] {
            assert!(key.starts_with(&format!("{root}/")), "{key}");
        }
    }

    #[test]
    fn indices_read_back() {
        assert_eq!(index_after(&done("r", 17), "dptco/r/done"), Some(17));
        assert_eq!(
            index_after(&agent_alive("r", 0), "dptco/r/alive/agent"),
            Some(0)
        );
        assert_eq!(index_after("dptco/r/done/x", "dptco/r/done"), None);
        assert_eq!(index_after("dptco/r/done7", "dptco/r/done"), None);
        assert_eq!(index_after("dptco/q/done/1", "dptco/r/done"), None);
    }
}
