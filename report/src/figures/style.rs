//! The look shared by every figure: palette, text sizes, the page (title on top, notes at the
//! bottom), charts on [`Axis`] pairs with their mesh, curves with breaks, legends.

use crate::axis::Axis;
use crate::error::DrawError;
use crate::font::FAMILY;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::ops::Range;

/// A linear coordinate with the tick positions of an [`Axis`].
#[derive(Clone)]
pub struct Ticks {
    inner: RangedCoordf64,
    bold: Vec<f64>,
    light: Vec<f64>,
}

impl From<&Axis> for Ticks {
    fn from(a: &Axis) -> Ticks {
        Ticks {
            inner: a.range.clone().into(),
            bold: a.bold.clone(),
            light: a.light.clone(),
        }
    }
}

impl Ranged for Ticks {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(value, limit)
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            self.light.clone()
        } else {
            self.bold.clone()
        }
    }

    fn range(&self) -> Range<f64> {
        self.inner.range()
    }
}

/// A chart whose two axes have explicit tick positions.
pub type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<Ticks, Ticks>>;

/// Title size in pixels.
pub const TITLE: u32 = 24;
/// Panel-title size.
pub const SUBTITLE: u32 = 19;
/// Axis-description size.
pub const DESC: u32 = 18;
/// Tick-label and legend size.
pub const LABEL: u32 = 15;
/// Note size.
pub const NOTE: u32 = 14;

/// Space around a chart, in pixels.
pub const MARGIN: u32 = 14;
/// Height reserved under a chart for the x labels and description.
pub const X_LABEL_AREA: u32 = 56;
/// Width reserved left of a chart for the y labels and description.
pub const Y_LABEL_AREA: u32 = 78;

const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// The colour of the `i`-th curve (agents in topology order).
pub fn color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// Grey of reference lines and markers of the prescribed time.
pub const GREY: RGBColor = RGBColor(90, 90, 90);

/// A text style of the embedded font.
pub fn text(size: u32) -> TextStyle<'static> {
    (FAMILY, size).into_font().color(&BLACK)
}

/// Split a page into its title line, its chart area and its notes (one line each, at the
/// bottom, in grey); returns the chart area.
pub fn page<DB>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    notes: &[String],
) -> Result<DrawingArea<DB, Shift>, DrawError>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let body = root.titled(title, text(TITLE))?;
    if notes.is_empty() {
        return Ok(body);
    }
    let line = NOTE as i32 + 6;
    let (_, h) = body.dim_in_pixel();
    let (chart, foot) = body.split_vertically(h as i32 - line * notes.len() as i32 - 6);
    let style = text(NOTE).color(&GREY);
    for (k, n) in notes.iter().enumerate() {
        foot.draw_text(n, &style, (MARGIN as i32 + 4, line * k as i32))?;
    }
    Ok(chart)
}

/// Build a chart on `area` over two axes and draw its mesh, tick labels and descriptions.
pub fn chart<'a, DB>(
    area: &'a DrawingArea<DB, Shift>,
    caption: Option<&str>,
    x: &Axis,
    x_desc: &str,
    y: &Axis,
    y_desc: &str,
) -> Result<Chart<'a, DB>, DrawError>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let mut builder = ChartBuilder::on(area);
    builder
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA);
    if let Some(c) = caption {
        builder.caption(c, text(SUBTITLE));
    }
    let mut chart = builder.build_cartesian_2d(Ticks::from(x), Ticks::from(y))?;
    let xl = |v: &f64| x.label(*v);
    let yl = |v: &f64| y.label(*v);
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .axis_desc_style(text(DESC))
        .label_style(text(LABEL))
        .x_label_formatter(&xl)
        .y_label_formatter(&yl)
        .bold_line_style(BLACK.mix(0.16))
        .light_line_style(BLACK.mix(0.06))
        .axis_style(BLACK.mix(0.8))
        .draw()?;
    Ok(chart)
}

/// How a curve is stroked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stroke {
    /// Continuous.
    Solid,
    /// Dashes.
    Dashed,
}

/// One curve in plot coordinates; non-finite points break it.
#[derive(Debug, Clone)]
pub struct Curve {
    /// Legend entry.
    pub label: String,
    /// Points.
    pub points: Vec<(f64, f64)>,
    /// Colour.
    pub color: RGBColor,
    /// Stroke.
    pub stroke: Stroke,
}

impl Curve {
    /// A solid curve.
    pub fn solid(label: impl Into<String>, points: Vec<(f64, f64)>, color: RGBColor) -> Curve {
        Curve {
            label: label.into(),
            points,
            color,
            stroke: Stroke::Solid,
        }
    }

    /// The same curve dashed.
    pub fn dashed(mut self) -> Curve {
        self.stroke = Stroke::Dashed;
        self
    }
}

/// The finite stretches of a curve.
pub fn segments(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    points
        .split(|(x, y)| !(x.is_finite() && y.is_finite()))
        .filter(|s| !s.is_empty())
        .map(<[_]>::to_vec)
        .collect()
}

/// Drop points closer than 1.5 pixels to the last kept one (the first and last are kept):
/// runs log thousands of rows where a curve moves by less than a pixel, and stroking them
/// all only roughens the line.
fn thin<DB: DrawingBackend>(chart: &Chart<'_, DB>, seg: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(seg.len());
    let mut last_px: Option<(i32, i32)> = None;
    for (k, p) in seg.iter().enumerate() {
        let px = chart.backend_coord(p);
        let far = last_px.is_none_or(|(x, y)| {
            let (dx, dy) = ((px.0 - x) as f64, (px.1 - y) as f64);
            dx * dx + dy * dy >= 2.25
        });
        if far || k + 1 == seg.len() {
            out.push(*p);
            last_px = Some(px);
        }
    }
    out
}

/// Draw curves (each with a legend entry, if labelled).
pub fn draw_curves<DB>(chart: &mut Chart<'_, DB>, curves: &[Curve]) -> Result<(), DrawError>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    for c in curves {
        let style = c.color.stroke_width(2);
        for (k, seg) in segments(&c.points).into_iter().enumerate() {
            let seg = thin(chart, seg);
            let anno = match c.stroke {
                Stroke::Solid => chart.draw_series(LineSeries::new(seg, style))?,
                Stroke::Dashed => chart.draw_series(DashedLineSeries::new(seg, 8, 5, style))?,
            };
            if k == 0 && !c.label.is_empty() {
                let (color, stroke) = (c.color, c.stroke);
                anno.label(c.label.clone()).legend(move |(x, y)| {
                    let style = color.stroke_width(2);
                    match stroke {
                        Stroke::Solid => PathElement::new(vec![(x, y), (x + 22, y)], style),
                        Stroke::Dashed => PathElement::new(vec![(x, y), (x + 8, y)], style),
                    }
                });
            }
        }
    }
    Ok(())
}

/// A dashed vertical line at `x` across the chart, labelled at the top.
/// Shade the hold phase `[t_end, hold_until]` of a run (light grey, labelled "hold"), under
/// the curves; nothing for a run that stops at `t_end`.
pub fn shade<DB>(chart: &mut Chart<'_, DB>, hold: Option<(f64, f64)>) -> Result<(), DrawError>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let Some((from, until)) = hold else {
        return Ok(());
    };
    let (lo, hi) = {
        let r = chart.y_range();
        (r.start, r.end)
    };
    chart.draw_series(std::iter::once(Rectangle::new(
        [(from, lo), (until, hi)],
        RGBColor(232, 232, 232).filled(),
    )))?;
    chart.draw_series(std::iter::once(
        EmptyElement::at((until, hi))
            + Text::new(
                "hold".to_string(),
                (-6, 22),
                text(LABEL)
                    .color(&GREY)
                    .pos(plotters::style::text_anchor::Pos::new(
                        plotters::style::text_anchor::HPos::Right,
                        plotters::style::text_anchor::VPos::Top,
                    )),
            ),
    ))?;
    Ok(())
}

/// A dashed vertical line at `x` with a label at its top.
pub fn vline<DB>(chart: &mut Chart<'_, DB>, x: f64, label: &str) -> Result<(), DrawError>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let (lo, hi) = {
        let r = chart.y_range();
        (r.start, r.end)
    };
    let style = GREY.stroke_width(1);
    chart.draw_series(DashedLineSeries::new([(x, lo), (x, hi)], 6, 4, style))?;
    chart.draw_series(std::iter::once(
        EmptyElement::at((x, hi))
            + Text::new(
                label.to_string(),
                (-6, 4),
                text(LABEL)
                    .color(&GREY)
                    .pos(plotters::style::text_anchor::Pos::new(
                        plotters::style::text_anchor::HPos::Right,
                        plotters::style::text_anchor::VPos::Top,
                    )),
            ),
    ))?;
    Ok(())
}

/// Draw the legend box of the labelled series.
pub fn legend<'a, DB>(
    chart: &mut Chart<'a, DB>,
    position: SeriesLabelPosition,
) -> Result<(), DrawError>
where
    DB: DrawingBackend + 'a,
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .position(position)
        .margin(12)
        .legend_area_size(30)
        .label_font(text(LABEL))
        .background_style(WHITE.mix(0.92))
        .border_style(BLACK.mix(0.4))
        .draw()?;
    Ok(())
}
