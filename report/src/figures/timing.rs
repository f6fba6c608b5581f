//! The real-time figure: each tick's spacing (its time budget at the run's pace) against
//! `T - t`, next to the tick latency the coordinator measured (`clock.csv`), on log-log axes.
//! Where latency rises above the spacing, the run can no longer keep real time. Each recovery
//! of the run (`summary.json`'s `restarts`) is a vertical line at the tick it resumed.

use super::style::{self, Curve};
use crate::axis::{decades, Axis, Labels, LogAxis};
use crate::error::DrawError;
use crate::render::Picture;
use dptco_wire::pace::TickTiming;
use plotters::coord::Shift;
use plotters::prelude::*;

/// Tick spacing and measured latency against `T + t0 - t`.
pub struct Timing {
    title: String,
    x_axis: Axis,
    y: LogAxis,
    /// `-log10(T + t0 - t_k)` for each tick.
    x: Vec<f64>,
    budget: Vec<f64>,
    latency: Vec<f64>,
    first_late: Option<f64>,
    /// Each recovery: where on the x axis, and its label.
    recoveries: Vec<(f64, String)>,
    notes: Vec<String>,
}

impl Timing {
    /// From the tick log of a run of `scenario` with prescribed time `big_t` from `t0`, paced
    /// at `speed` (1 for a run at full speed: the spacing is then that of real time).
    pub fn new(
        scenario: &str,
        log: &[TickTiming],
        t0: f64,
        big_t: f64,
        speed: f64,
        paced: bool,
    ) -> Timing {
        let rest = |t: f64| t0 + big_t - t;
        let kept: Vec<&TickTiming> = log.iter().filter(|x| rest(x.t) > 0.0).collect();
        let x: Vec<f64> = kept.iter().map(|x| -rest(x.t).log10()).collect();
        let budget: Vec<f64> = kept.iter().map(|x| (x.t_next - x.t) / speed).collect();
        let latency: Vec<f64> = kept.iter().map(|x| x.latency_s()).collect();
        let y = LogAxis::fit(budget.iter().chain(&latency).copied());
        let smallest = kept.last().map_or(big_t, |x| rest(x.t));
        let lo = (-big_t.log10() + 1e-9).floor();
        let hi = (-smallest.log10() - 1e-9).ceil().max(lo + 1.0);
        let first_late = kept
            .iter()
            .find(|x| x.is_late())
            .map(|x| -rest(x.t).log10());
        let mut notes = vec![format!(
            "spacing: (t_(k+1) − t_k) / speed at {}; latency: release to last report, measured",
            if paced {
                format!("speed {speed}")
            } else {
                "speed 1 (the run was not paced)".into()
            }
        )];
        notes.extend(y.note());
        Timing {
            title: format!("Tick spacing and measured tick latency against T − t ({scenario})"),
            x_axis: decades(lo, hi, Labels::NegPower),
            y,
            x,
            budget,
            latency,
            first_late,
            recoveries: Vec::new(),
            notes,
        }
    }

    /// The same figure with a vertical line at each recovery: `(t, process)`, the start of
    /// the tick in progress at the fault and the process at fault.
    pub fn with_recoveries(mut self, t0: f64, big_t: f64, recoveries: &[(f64, String)]) -> Self {
        for (t, process) in recoveries {
            let rest = t0 + big_t - t;
            if rest > 0.0 {
                self.recoveries
                    .push((-rest.log10(), format!("recovery ({process})")));
            }
        }
        self
    }
}

impl Picture for Timing {
    fn size(&self) -> (u32, u32) {
        (960, 600)
    }

    fn draw<DB>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), DrawError>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
    {
        let area = style::page(root, &self.title, &self.notes)?;
        let mut chart = style::chart(
            &area,
            None,
            &self.x_axis,
            "T + t0 − t [s]  (log scale)",
            &self.y.axis,
            "wall seconds  (log scale)",
        )?;
        let pts = |v: &[f64]| {
            self.x
                .iter()
                .zip(v)
                .map(|(x, v)| (*x, self.y.coord(*v).unwrap_or(f64::NAN)))
                .collect::<Vec<_>>()
        };
        style::draw_curves(
            &mut chart,
            &[
                Curve::solid("tick spacing / speed", pts(&self.budget), style::color(0)),
                Curve::solid("measured tick latency", pts(&self.latency), style::color(3)),
            ],
        )?;
        if let Some(x) = self.first_late {
            style::vline(&mut chart, x, "first late tick")?;
        }
        for (x, label) in &self.recoveries {
            style::vline(&mut chart, *x, label)?;
        }
        style::legend(&mut chart, SeriesLabelPosition::LowerLeft)?;
        Ok(())
    }
}
