//! Figures of norms against time on a logarithmic value axis: the generator residual `e_r`
//! and its rate (Fig. 3), every agent's tracking error (Fig. 4), and the generator error
//! against `t` and against `T - t` (log-log).

use super::style::{self, Curve};
use crate::axis::{decades, Axis, Labels, LogAxis};
use crate::data::RunData;
use crate::error::DrawError;
use crate::render::Picture;
use crate::series::{AgentSeries, GeneratorSeries};
use plotters::coord::Shift;
use plotters::prelude::*;

/// A raw curve: label, times, values, colour, dashed or not.
pub(super) struct Raw {
    pub(super) label: String,
    pub(super) t: Vec<f64>,
    pub(super) v: Vec<f64>,
    pub(super) color: RGBColor,
    pub(super) dashed: bool,
}

/// The time axis of a run: `t0 .. t0 + 1.05 T`, so that the mark at `T` shows, or on to the
/// end of the hold phase.
pub fn time_axis(run: &RunData) -> Axis {
    let r = &run.summary.run;
    let end = run
        .hold_phase()
        .map_or(r.t0 + 1.05 * r.big_t, |(_, until)| {
            (r.t0 + 1.05 * r.big_t).max(until + 0.02 * r.big_t)
        });
    Axis::linear(r.t0, end, 8)
}

/// Description of the time axis.
pub const TIME: &str = "t [s]";

/// One chart of norms against `t`, log scale, with the prescribed time marked.
pub struct TimeLog {
    title: String,
    y_desc: String,
    t_axis: Axis,
    y: LogAxis,
    curves: Vec<Raw>,
    mark: f64,
    hold: Option<(f64, f64)>,
    notes: Vec<String>,
    clamping: Vec<String>,
}

impl TimeLog {
    pub(super) fn new(
        run: &RunData,
        title: String,
        y_desc: &str,
        curves: Vec<Raw>,
        notes: Vec<String>,
    ) -> Self {
        let y = LogAxis::fit(curves.iter().flat_map(|c| c.v.iter().copied()));
        let clamping: Vec<String> = y.note().into_iter().collect();
        let mut all_notes = clamping.clone();
        all_notes.extend(notes);
        TimeLog {
            title,
            y_desc: y_desc.into(),
            t_axis: time_axis(run),
            y,
            curves,
            mark: run.prescribed_instant(),
            hold: run.hold_phase(),
            notes: all_notes,
            clamping,
        }
    }

    /// What the log axis clamped, if anything.
    pub fn clamping(&self) -> &[String] {
        &self.clamping
    }

    fn plot_curves(&self) -> Vec<Curve> {
        self.curves
            .iter()
            .map(|c| {
                let pts =
                    c.t.iter()
                        .zip(&c.v)
                        .map(|(t, v)| (*t, self.y.coord(*v).unwrap_or(f64::NAN)))
                        .collect();
                let curve = Curve::solid(c.label.clone(), pts, c.color);
                if c.dashed {
                    curve.dashed()
                } else {
                    curve
                }
            })
            .collect()
    }
}

impl Picture for TimeLog {
    fn size(&self) -> (u32, u32) {
        (960, 600)
    }

    fn draw<DB>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), DrawError>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
    {
        let area = style::page(root, &self.title, &self.notes)?;
        let mut chart = style::chart(&area, None, &self.t_axis, TIME, &self.y.axis, &self.y_desc)?;
        style::shade(&mut chart, self.hold)?;
        style::draw_curves(&mut chart, &self.plot_curves())?;
        style::vline(&mut chart, self.mark, "t = T")?;
        // The curves fall from the upper left towards T: the lower left stays empty.
        style::legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
        Ok(())
    }
}

/// Fig. 3: `||e_r||` and `||d e_r/dt||` against `t`.
pub fn residual(run: &RunData, g: &GeneratorSeries) -> TimeLog {
    TimeLog::new(
        run,
        format!(
            "Fig. 3 — generator error e_r and its rate ({})",
            run.summary.run.scenario
        ),
        "norm (log scale)",
        vec![
            Raw {
                label: "‖e_r(t)‖".into(),
                t: g.t.clone(),
                v: g.e_r.clone(),
                color: style::color(0),
                dashed: false,
            },
            Raw {
                label: "‖de_r/dt(t)‖  [per s]".into(),
                t: g.t.clone(),
                v: g.e_r_rate.clone(),
                color: style::color(3),
                dashed: true,
            },
        ],
        vec![
            "e_r = [ϖ − 1⊗z*; p + ∇F(1⊗z*)] over all agents; de_r/dt is the generator's right-hand side at the logged states".into(),
        ],
    )
}

/// Fig. 4: every agent's `||y_i - target_i||` against `t`.
pub fn tracking(run: &RunData, series: &[AgentSeries]) -> TimeLog {
    let formation = run
        .privates
        .iter()
        .any(|p| p.objective.output_offset().iter().any(|w| *w != 0.0));
    let target = if formation { "z* + ω_i" } else { "z*" };
    let many = series.len() > 12;
    let curves = series
        .iter()
        .enumerate()
        .map(|(i, s)| Raw {
            label: if many && i >= 11 {
                String::new()
            } else {
                format!("agent {}", s.id)
            },
            t: s.t.clone(),
            v: s.v.clone(),
            color: style::color(i),
            dashed: i >= 10,
        })
        .collect();
    let mut notes = Vec::new();
    if many {
        notes.push(format!(
            "{} agents: the legend names the first 11; colours repeat after 10 (dashed)",
            series.len()
        ));
    }
    TimeLog::new(
        run,
        format!(
            "Fig. 4 — tracking error of each agent ({})",
            run.summary.run.scenario
        ),
        &format!("‖y_i(t) − ({target})‖  (log scale)"),
        curves,
        notes,
    )
}

/// The generator error `||varpi - 1 z*||` against `t` (left) and against `T - t` on log-log
/// axes (right).
pub struct GeneratorError {
    title: String,
    t_axis: Axis,
    y: LogAxis,
    /// `-log10(T + t0 - t)`.
    left_axis: Axis,
    t: Vec<f64>,
    v: Vec<f64>,
    mark: f64,
    hold: Option<(f64, f64)>,
    big_t: f64,
    t0: f64,
    notes: Vec<String>,
    clamping: Vec<String>,
}

impl GeneratorError {
    /// Prepare from the generator series.
    pub fn new(run: &RunData, g: &GeneratorSeries) -> GeneratorError {
        let r = &run.summary.run;
        let y = LogAxis::fit(g.varpi_error.iter().copied());
        let remaining =
            g.t.iter()
                .map(|t| r.t0 + r.big_t - t)
                .filter(|d| *d > 0.0)
                .fold(r.big_t, f64::min);
        let lo = (-r.big_t.log10() + 1e-9).floor();
        let hi = (-remaining.log10() - 1e-9).ceil().max(lo + 1.0);
        let clamping: Vec<String> = y.note().into_iter().collect();
        let mut notes = clamping.clone();
        notes.push("right: time runs left to right as T − t shrinks; dashed: a line ∝ (T − t) through the initial error, for scale".into());
        GeneratorError {
            title: format!(
                "Generator error ‖ϖ − 1⊗z*‖: prescribed-time convergence ({})",
                r.scenario
            ),
            t_axis: time_axis(run),
            y,
            left_axis: decades(lo, hi, Labels::NegPower),
            t: g.t.clone(),
            v: g.varpi_error.clone(),
            mark: run.prescribed_instant(),
            hold: run.hold_phase(),
            big_t: r.big_t,
            t0: r.t0,
            notes,
            clamping,
        }
    }

    /// What the log axis clamped, if anything.
    pub fn clamping(&self) -> &[String] {
        &self.clamping
    }
}

impl Picture for GeneratorError {
    fn size(&self) -> (u32, u32) {
        (1280, 560)
    }

    fn draw<DB>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), DrawError>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
    {
        let area = style::page(root, &self.title, &self.notes)?;
        let (w, _) = area.dim_in_pixel();
        let (left, right) = area.split_horizontally(w / 2);
        let y_desc = "‖ϖ(t) − 1⊗z*‖  (log scale)";
        let coord = |v: f64| self.y.coord(v).unwrap_or(f64::NAN);

        let mut chart = style::chart(
            &left,
            Some("against t"),
            &self.t_axis,
            TIME,
            &self.y.axis,
            y_desc,
        )?;
        let pts = self
            .t
            .iter()
            .zip(&self.v)
            .map(|(t, v)| (*t, coord(*v)))
            .collect();
        style::shade(&mut chart, self.hold)?;
        style::draw_curves(&mut chart, &[Curve::solid("", pts, style::color(0))])?;
        style::vline(&mut chart, self.mark, "t = T")?;

        let remaining = |t: f64| self.t0 + self.big_t - t;
        let x_desc = if self.t0 == 0.0 {
            "T − t [s]  (log scale)"
        } else {
            "T + t0 − t [s]  (log scale)"
        };
        let mut chart = style::chart(
            &right,
            Some("against T − t, log-log"),
            &self.left_axis,
            x_desc,
            &self.y.axis,
            y_desc,
        )?;
        let pts: Vec<(f64, f64)> = self
            .t
            .iter()
            .zip(&self.v)
            .filter(|(t, _)| remaining(**t) > 0.0)
            .map(|(t, v)| (-remaining(*t).log10(), coord(*v)))
            .collect();
        let mut curves = vec![Curve::solid("‖ϖ − 1⊗z*‖", pts, style::color(0))];
        if let Some(e0) = self.v.first().copied().filter(|e| *e > 0.0) {
            let (a, b) = (self.left_axis.range.start, self.left_axis.range.end);
            let x0 = -self.big_t.log10();
            let floor = self.y.floor;
            let line = |x: f64| {
                let v = e0 * 10f64.powf(-(x - x0));
                if v >= floor {
                    coord(v)
                } else {
                    f64::NAN
                }
            };
            let n = 50;
            let pts = (0..=n)
                .map(|k| a + (b - a) * k as f64 / n as f64)
                .filter(|x| *x >= x0)
                .map(|x| (x, line(x)))
                .collect();
            curves.push(Curve::solid("∝ (T − t)", pts, style::GREY).dashed());
        }
        style::draw_curves(&mut chart, &curves)?;
        style::legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
        Ok(())
    }
}
