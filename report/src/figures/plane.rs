//! Fig. 2: the agents' outputs as positions in the plane over the run, with equal scales on
//! both axes. Initial positions are diamonds, final positions dots, the heat source (Example
//! 1's `d*`) a triangle, and the formation's target `z* + omega_i` hollow circles joined by a
//! dashed outline.

use super::style::{self, Chart, Curve};
use crate::axis::Axis;
use crate::data::RunData;
use crate::error::DrawError;
use crate::error::NotApplicable;
use crate::render::Picture;
use crate::series;
use dptco_engine::objective::Objective;
use plotters::coord::Shift;
use plotters::prelude::*;

/// The positions figure.
pub struct Positions {
    title: String,
    paths: Vec<(u32, Vec<(f64, f64)>)>,
    targets: Vec<(f64, f64)>,
    formation: bool,
    source: Option<(f64, f64)>,
    notes: Vec<String>,
}

const SIZE: (u32, u32) = (900, 780);

impl Positions {
    /// Prepare from a run; `Err` says why the figure does not apply.
    pub fn new(run: &RunData) -> Result<Positions, NotApplicable> {
        let m = run.summary.z_star.len();
        if m < 2 {
            return Err(NotApplicable(format!(
                "the outputs are {m}-dimensional: positions in the plane need 2 components"
            )));
        }
        let paths: Vec<(u32, Vec<(f64, f64)>)> =
            run.ids().into_iter().zip(series::positions(run)).collect();
        let targets = run
            .summary
            .per_agent
            .iter()
            .map(|a| (a.target[0], a.target[1]))
            .collect();
        let sources: Vec<(f64, f64)> = run
            .privates
            .iter()
            .filter_map(|p| match &p.objective {
                Objective::Formation { source, .. } => Some((source[0], source[1])),
                _ => None,
            })
            .collect();
        let source = sources
            .first()
            .copied()
            .filter(|s| sources.iter().all(|o| o == s));
        let formation = run
            .privates
            .iter()
            .any(|p| p.objective.output_offset().iter().any(|w| *w != 0.0));
        let mut notes = Vec::new();
        if paths.len() > 12 {
            notes.push(format!(
                "{} agents: the legend names the first 11; colours repeat after 10 (dashed)",
                paths.len()
            ));
        }
        if m > 2 {
            notes.push(format!(
                "the outputs are {m}-dimensional: the figure shows their first two components"
            ));
        }
        Ok(Positions {
            title: format!(
                "Fig. 2 — positions y_i(t), t0 ≤ t ≤ t_end ({})",
                run.summary.run.scenario
            ),
            paths,
            targets,
            formation,
            source,
            notes,
        })
    }

    /// Notes shown under the chart (also part of the caption).
    pub fn notes(&self) -> &[String] {
        &self.notes
    }

    /// Whether the targets form a formation (offsets `omega_i`) rather than one point `z*`.
    pub fn is_formation(&self) -> bool {
        self.formation
    }

    /// Whether a heat source is drawn.
    pub fn has_source(&self) -> bool {
        self.source.is_some()
    }

    fn points(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.paths
            .iter()
            .flat_map(|(_, p)| p.iter().copied())
            .chain(self.targets.iter().copied())
            .chain(self.source)
            .filter(|(x, y)| x.is_finite() && y.is_finite())
    }

    /// Ranges with equal units per pixel on a plotting area of `w` x `h` pixels.
    fn ranges(&self, w: f64, h: f64) -> ((f64, f64), (f64, f64)) {
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for (x, y) in self.points() {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if x0 > x1 {
            (x0, x1, y0, y1) = (-1.0, 1.0, -1.0, 1.0);
        }
        let pad = 0.08 * (x1 - x0).max(y1 - y0).max(1e-9);
        let (x0, x1, y0, y1) = (x0 - pad, x1 + pad, y0 - pad, y1 + pad);
        let unit = ((x1 - x0) / w).max((y1 - y0) / h);
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        (
            (cx - unit * w / 2.0, cx + unit * w / 2.0),
            (cy - unit * h / 2.0, cy + unit * h / 2.0),
        )
    }

    /// The chart corner with the fewest points, for the legend.
    fn emptiest_corner(&self, x: (f64, f64), y: (f64, f64)) -> SeriesLabelPosition {
        let corners = [
            (SeriesLabelPosition::UpperLeft, false, true),
            (SeriesLabelPosition::UpperRight, true, true),
            (SeriesLabelPosition::LowerLeft, false, false),
            (SeriesLabelPosition::LowerRight, true, false),
        ];
        let (cw, ch) = (0.4 * (x.1 - x.0), 0.5 * (y.1 - y.0));
        corners
            .into_iter()
            .min_by_key(|(_, right, upper)| {
                self.points()
                    .filter(|(px, py)| {
                        let in_x = if *right {
                            *px > x.1 - cw
                        } else {
                            *px < x.0 + cw
                        };
                        let in_y = if *upper {
                            *py > y.1 - ch
                        } else {
                            *py < y.0 + ch
                        };
                        in_x && in_y
                    })
                    .count()
            })
            .map(|(p, _, _)| p)
            .expect("four corners")
    }
}

/// The legend's mark of a target, a hollow circle, at `(x, y)`: a closure written out at each
/// use, so that its element takes the backend type and lifetime of the legend it goes to.
macro_rules! ring_legend {
    () => {
        |(x, y): (i32, i32)| {
            EmptyElement::at((x + 11, y)) + Circle::new((0, 0), 7, BLACK.mix(0.75).stroke_width(2))
        }
    };
}

impl Picture for Positions {
    fn size(&self) -> (u32, u32) {
        SIZE
    }

    fn draw<DB>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), DrawError>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static,
    {
        let area = style::page(root, &self.title, &self.notes)?;
        let (w, h) = area.dim_in_pixel();
        let plot_w = w
            .saturating_sub(2 * style::MARGIN + style::Y_LABEL_AREA)
            .max(1);
        let plot_h = h
            .saturating_sub(2 * style::MARGIN + style::X_LABEL_AREA)
            .max(1);
        let (xr, yr) = self.ranges(plot_w as f64, plot_h as f64);
        let x = Axis::linear(xr.0, xr.1, 8);
        let y = Axis::linear(yr.0, yr.1, 8);
        let mut chart = style::chart(
            &area,
            None,
            &x,
            "y_i,1  (first output component)",
            &y,
            "y_i,2  (second output component)",
        )?;

        self.draw_landmarks(&mut chart)?;
        self.draw_paths(&mut chart)?;
        self.draw_targets(&mut chart)?;
        style::legend(&mut chart, self.emptiest_corner(xr, yr))?;
        Ok(())
    }
}

impl Positions {
    /// The target formation's dashed outline and the heat source, under the paths.
    fn draw_landmarks<'a, DB>(&self, chart: &mut Chart<'a, DB>) -> Result<(), DrawError>
    where
        DB: DrawingBackend + 'a,
        DB::ErrorType: 'static,
    {
        if self.formation && self.targets.len() >= 3 {
            let mut outline = self.targets.clone();
            outline.push(self.targets[0]);
            chart
                .draw_series(DashedLineSeries::new(
                    outline,
                    6,
                    4,
                    style::GREY.stroke_width(1),
                ))?
                .label("target formation z* + ω_i")
                .legend(ring_legend!());
        }
        if let Some(s) = self.source {
            chart
                .draw_series(std::iter::once(TriangleMarker::new(s, 13, BLACK.filled())))?
                .label("heat source d*")
                .legend(|(x, y)| TriangleMarker::new((x + 11, y), 9, BLACK.filled()));
        }
        Ok(())
    }

    /// Every agent's path (the first 11 named in the legend when there are more than 12,
    /// dashed from the eleventh), its initial diamond and its final dot.
    fn draw_paths<'a, DB>(&self, chart: &mut Chart<'a, DB>) -> Result<(), DrawError>
    where
        DB: DrawingBackend + 'a,
        DB::ErrorType: 'static,
    {
        let many = self.paths.len() > 12;
        let curves: Vec<Curve> = self
            .paths
            .iter()
            .enumerate()
            .map(|(i, (id, p))| {
                let label = if many && i >= 11 {
                    String::new()
                } else {
                    format!("agent {id}")
                };
                let curve = Curve::solid(label, p.clone(), style::color(i));
                if i >= 10 {
                    curve.dashed()
                } else {
                    curve
                }
            })
            .collect();
        style::draw_curves(chart, &curves)?;
        for (i, (_, p)) in self.paths.iter().enumerate() {
            let c = style::color(i);
            if let Some(first) = p.first() {
                let mut outline = diamond_points(8);
                outline.push(outline[0]);
                chart.draw_series(std::iter::once(
                    EmptyElement::at(*first) + Polygon::new(diamond_points(8), c.filled()),
                ))?;
                chart.draw_series(std::iter::once(
                    EmptyElement::at(*first) + PathElement::new(outline, BLACK.stroke_width(1)),
                ))?;
            }
            if let Some(last) = p.last() {
                chart.draw_series(std::iter::once(Circle::new(*last, 5, c.filled())))?;
            }
        }
        Ok(())
    }

    /// The targets, on top (hollow, so the final dots show inside them), and the legend's
    /// entries of the markers.
    fn draw_targets<'a, DB>(&self, chart: &mut Chart<'a, DB>) -> Result<(), DrawError>
    where
        DB: DrawingBackend + 'a,
        DB::ErrorType: 'static,
    {
        let ring = |at: (f64, f64)| Circle::new(at, 9, BLACK.mix(0.75).stroke_width(2));
        let rings = chart.draw_series(self.targets.iter().map(|t| ring(*t)))?;
        if !self.formation {
            rings.label("optimum z*").legend(ring_legend!());
        }
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
            .label("initial position")
            .legend(|(x, y)| {
                EmptyElement::at((x + 11, y)) + Polygon::new(diamond_points(7), BLACK.filled())
            });
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
            .label("final position")
            .legend(|(x, y)| Circle::new((x + 11, y), 5, BLACK.filled()));
        Ok(())
    }
}

/// A diamond of half-diagonal `r` pixels around the origin.
fn diamond_points(r: i32) -> Vec<(i32, i32)> {
    vec![(0, -r), (r, 0), (0, r), (-r, 0)]
}
