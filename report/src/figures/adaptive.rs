//! Fig. 5 (Section VI runs): the first adaptive agent's `theta_hat(t)`, `||x2(t)||` and
//! `||x3(t)||`, once on a linear axis (as in the paper) and once as magnitudes on a log axis,
//! where their prescribed-time convergence to zero shows.

use super::curves::{time_axis, TIME};
use super::style::{self, Curve};
use crate::axis::{Axis, LogAxis};
use crate::data::RunData;
use crate::error::DrawError;
use crate::error::NotApplicable;
use crate::render::Picture;
use crate::series::AdaptiveSeries;
use plotters::coord::Shift;
use plotters::prelude::*;

/// The adaptive-states figure.
pub struct Adaptive {
    title: String,
    t_axis: Axis,
    mark: f64,
    hold: Option<(f64, f64)>,
    series: AdaptiveSeries,
    linear: Axis,
    log: LogAxis,
    notes: Vec<String>,
}

impl Adaptive {
    /// Prepare from a run; `Err` says why the figure does not apply.
    pub fn new(run: &RunData, series: Option<AdaptiveSeries>) -> Result<Adaptive, NotApplicable> {
        let series = series.ok_or_else(|| {
            NotApplicable("no agent has a Section VI adaptive controller".to_string())
        })?;
        let all = || {
            series
                .theta_hat
                .iter()
                .chain(&series.x2)
                .chain(series.x3.iter().flatten())
                .copied()
                .filter(|v| v.is_finite())
        };
        let lo = all().fold(0.0f64, f64::min);
        let hi = all().fold(0.0f64, f64::max);
        let pad = 0.05 * (hi - lo).max(1e-12);
        let log = LogAxis::fit(all().map(f64::abs));
        let notes = log.note().into_iter().collect();
        Ok(Adaptive {
            title: format!(
                "Fig. 5 — adaptive states of agent {} ({})",
                series.id, run.summary.run.scenario
            ),
            t_axis: time_axis(run),
            mark: run.prescribed_instant(),
            hold: run.hold_phase(),
            linear: Axis::linear(lo - pad, hi + pad, 6),
            log,
            series,
            notes,
        })
    }

    /// What the log axis clamped, if anything.
    pub fn clamping(&self) -> &[String] {
        &self.notes
    }

    /// The agent shown.
    pub fn agent(&self) -> u32 {
        self.series.id
    }

    fn curves(&self, map: impl Fn(f64) -> f64) -> Vec<Curve> {
        let s = &self.series;
        let pts = |v: &[f64]| s.t.iter().zip(v).map(|(t, v)| (*t, map(*v))).collect();
        let mut out = vec![
            Curve::solid("θ_hat(t)", pts(&s.theta_hat), style::color(0)),
            Curve::solid("‖x2(t)‖", pts(&s.x2), style::color(1)),
        ];
        if let Some(x3) = &s.x3 {
            out.push(Curve::solid("‖x3(t)‖", pts(x3), style::color(2)));
        }
        out
    }
}

impl Picture for Adaptive {
    fn size(&self) -> (u32, u32) {
        (960, 880)
    }

    fn draw<DB>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), DrawError>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
    {
        let area = style::page(root, &self.title, &self.notes)?;
        let (_, h) = area.dim_in_pixel();
        let (top, bottom) = area.split_vertically(h / 2);

        let mut chart = style::chart(
            &top,
            Some("θ_hat, ‖x2‖, ‖x3‖ (linear scale)"),
            &self.t_axis,
            TIME,
            &self.linear,
            "value",
        )?;
        style::shade(&mut chart, self.hold)?;
        style::draw_curves(&mut chart, &self.curves(|v| v))?;
        style::vline(&mut chart, self.mark, "t = T")?;
        style::legend(&mut chart, SeriesLabelPosition::MiddleRight)?;

        let mut chart = style::chart(
            &bottom,
            Some("magnitudes |θ_hat|, ‖x2‖, ‖x3‖ (log scale)"),
            &self.t_axis,
            TIME,
            &self.log.axis,
            "magnitude (log scale)",
        )?;
        let log = &self.log;
        let mut curves = self.curves(|v| log.coord(v.abs()).unwrap_or(f64::NAN));
        curves[0].label = "|θ_hat(t)|".into();
        style::shade(&mut chart, self.hold)?;
        style::draw_curves(&mut chart, &curves)?;
        style::vline(&mut chart, self.mark, "t = T")?;
        style::legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
        Ok(())
    }
}
