//! The data scenarios' figures: the pooled training loss against `t` (above its optimum, log
//! scale) and the classification accuracy or the residual norm against `t` (linear scale), for
//! every agent's estimate and for the consensus.

use super::curves::{time_axis, Raw, TimeLog, TIME};
use super::style::{self, Curve};
use crate::axis::Axis;
use crate::data::RunData;
use crate::error::DrawError;
use crate::model::{ModelSeries, Quality};
use crate::render::Picture;
use plotters::coord::Shift;
use plotters::prelude::*;

/// The curves' colours and dashes: agents solid, the consensus dashed and black.
fn raw(series: &ModelSeries, values: impl Fn(usize) -> Vec<f64>) -> Vec<Raw> {
    let agents = series.curves.len() - 1;
    series
        .curves
        .iter()
        .enumerate()
        .map(|(i, c)| Raw {
            label: c.label.clone(),
            t: series.t.clone(),
            v: values(i),
            color: if i < agents {
                style::color(i)
            } else {
                RGBColor(0, 0, 0)
            },
            dashed: i == agents,
        })
        .collect()
}

/// The training loss above its optimum, `F(z(t)) - F(z*)`, log scale.
pub fn loss(run: &RunData, series: &ModelSeries) -> TimeLog {
    let curves = raw(series, |i| {
        series.curves[i]
            .loss
            .iter()
            .map(|l| (l - series.loss_star).max(0.0))
            .collect()
    });
    TimeLog::new(
        run,
        format!(
            "Training loss above its optimum ({})",
            run.summary.run.scenario
        ),
        "F(z(t)) − F(z*)  (log scale)",
        curves,
        vec![format!(
            "F = Σ_j f_j over all agents' samples; F(z*) = {:.6e}",
            series.loss_star
        )],
    )
}

/// Accuracy or residual norm against `t` on a linear axis, with the value at `z*` marked.
pub struct QualityFigure {
    title: String,
    y_desc: String,
    t_axis: Axis,
    y_axis: Axis,
    curves: Vec<Raw>,
    star: f64,
    mark: f64,
    hold: Option<(f64, f64)>,
    notes: Vec<String>,
}

impl QualityFigure {
    /// Prepare from the model series.
    pub fn new(run: &RunData, series: &ModelSeries) -> QualityFigure {
        let curves = raw(series, |i| series.curves[i].quality.clone());
        let values = curves.iter().flat_map(|c| c.v.iter().copied());
        let (lo, hi) = values
            .chain([series.quality_star])
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            });
        let (lo, hi, title, y_desc) = match series.quality {
            Quality::Accuracy => (
                lo.clamp(0.0, 0.5),
                1.0,
                "Training accuracy",
                "fraction of all samples classified correctly",
            ),
            Quality::ResidualNorm => (
                0.0,
                hi * 1.05,
                "Residual norm",
                "‖X z(t) − y‖ over all samples",
            ),
        };
        QualityFigure {
            title: format!("{title} ({})", run.summary.run.scenario),
            y_desc: y_desc.into(),
            t_axis: time_axis(run),
            y_axis: Axis::linear(lo, hi.max(lo + 1e-12), 6),
            curves,
            star: series.quality_star,
            mark: run.prescribed_instant(),
            hold: run.hold_phase(),
            notes: vec![format!("grey: the value at z*, {:.6}", series.quality_star)],
        }
    }
}

impl Picture for QualityFigure {
    fn size(&self) -> (u32, u32) {
        (960, 600)
    }

    fn draw<DB>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), DrawError>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
    {
        let area = style::page(root, &self.title, &self.notes)?;
        let mut chart = style::chart(&area, None, &self.t_axis, TIME, &self.y_axis, &self.y_desc)?;
        let mut curves: Vec<Curve> = self
            .curves
            .iter()
            .map(|c| {
                let pts = c.t.iter().copied().zip(c.v.iter().copied()).collect();
                let curve = Curve::solid(c.label.clone(), pts, c.color);
                if c.dashed {
                    curve.dashed()
                } else {
                    curve
                }
            })
            .collect();
        let (a, b) = (self.t_axis.range.start, self.t_axis.range.end);
        curves.push(Curve::solid("z*", vec![(a, self.star), (b, self.star)], style::GREY).dashed());
        style::shade(&mut chart, self.hold)?;
        style::draw_curves(&mut chart, &curves)?;
        style::vline(&mut chart, self.mark, "t = T")?;
        style::legend(&mut chart, SeriesLabelPosition::LowerRight)?;
        Ok(())
    }
}
