//! Writing a topology back in the file format ([`Topology::to_toml`]).

use std::fmt::Write as _;

use super::{Edge, Topology};

/// Number of ids per line written by [`Topology::to_toml`] for `agents`.
const AGENTS_PER_LINE: usize = 16;

impl Topology {
    /// Writes the topology in the file format; [`parse`] reads it back to an
    /// equal topology.
    pub fn to_toml(&self) -> String {
        let mut text = String::new();
        let _ = writeln!(text, "name = {}", toml_string(&self.name));
        let _ = writeln!(text, "description = {}", toml_string(&self.description));
        text.push_str(&agents_toml(&self.agents));
        text.push_str("edges = [\n");
        for edge in &self.edges {
            let _ = writeln!(text, "    {},", edge_toml(edge));
        }
        text.push_str("]\n");
        text
    }
}

/// The `agents = [...]` line, wrapped for long lists.
fn agents_toml(agents: &[u32]) -> String {
    let lines: Vec<String> = agents
        .chunks(AGENTS_PER_LINE)
        .map(|chunk| {
            let ids: Vec<String> = chunk.iter().map(u32::to_string).collect();
            ids.join(", ")
        })
        .collect();
    if lines.len() <= 1 {
        format!("agents = [{}]\n", lines.concat())
    } else {
        format!("agents = [\n    {},\n]\n", lines.join(",\n    "))
    }
}

/// One edge as `[a, b]` (unit weight) or `{ between = [a, b], weight = w }`.
fn edge_toml(edge: &Edge) -> String {
    if edge.weight == 1.0 {
        format!("[{}, {}]", edge.a, edge.b)
    } else {
        format!(
            "{{ between = [{}, {}], weight = {:?} }}",
            edge.a, edge.b, edge.weight
        )
    }
}

/// A TOML basic string with the necessary escapes.
fn toml_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\t' => out.push_str("\\t"),
            '\r' => out.push_str("\\r"),
            c if c.is_control() => {
                let _ = write!(out, "\\u{:04X}", u32::from(c));
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}
