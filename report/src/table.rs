//! The results table printed by `coordinator report`: one line per agent with its final
//! output, target, error and peak input, then the run's totals.

use crate::data::RunData;
use dptco_engine::plant::Plant;

/// A vector as `[+1.00000000, -0.50000000]`.
pub fn vector(v: &[f64]) -> String {
    format!(
        "[{}]",
        v.iter()
            .map(|x| format!("{x:+.8}"))
            .collect::<Vec<_>>()
            .join(", ")
    )
}

/// Peak `|u|` of an agent, or a dash for an agent without a plant.
pub fn peak_u(run: &RunData, index: usize) -> String {
    if run.privates[index].plant == Plant::None {
        "—".to_string()
    } else {
        format!("{:.3e}", run.summary.per_agent[index].max_abs_u)
    }
}

/// The table.
pub fn table(run: &RunData) -> String {
    let s = &run.summary;
    let mut out = format!(
        "{:>6}  {:>34}  {:>34}  {:>10}  {:>10}\n",
        "agent", "final output", "target", "error", "peak |u|"
    );
    for (i, a) in s.per_agent.iter().enumerate() {
        out.push_str(&format!(
            "{:>6}  {:>34}  {:>34}  {:>10.3e}  {:>10}\n",
            a.id,
            vector(&a.y_final),
            vector(&a.target),
            a.output_error,
            peak_u(run, i)
        ));
    }
    out.push_str(&format!(
        "z* = {}   max output error {:.3e}   max varpi error {:.3e}\n\
         t_end = {}   ticks {}   rounds {}   wall {:.3} s\n",
        vector(&s.z_star),
        s.max_output_error,
        s.max_varpi_error,
        s.run.t_end,
        s.run.ticks,
        s.run.rounds,
        s.run.wall_seconds
    ));
    out
}
