//! The report's figures, each written as PNG and SVG: positions (Fig. 2), the generator
//! residual `e_r` and its rate (Fig. 3), tracking errors (Fig. 4), the adaptive states of a
//! Section VI agent (Fig. 5), the generator error against `t` and `T - t`, and for the data
//! objectives the training loss and the accuracy or residual norm against `t`, and, where the
//! coordinator's tick log is present, tick spacing against measured tick latency.
//!
//! A figure that does not apply to a run (Fig. 5 without a Section VI agent, positions of
//! one-dimensional outputs) is skipped with the reason, never drawn empty.

mod adaptive;
mod curves;
mod fit;
mod plane;
mod style;
mod timing;

use crate::data::RunData;
use crate::error::{NotApplicable, ReportError};
use crate::model;
use crate::render::{self, Picture};
use crate::series;
use std::path::{Path, PathBuf};

/// The kinds of figure, in report order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Fig. 2: positions in the plane.
    Positions,
    /// Fig. 3: `||e_r||` and `||d e_r/dt||`.
    Residual,
    /// Fig. 4: tracking errors.
    Tracking,
    /// Fig. 5: `theta_hat`, `||x2||`, `||x3||` of a Section VI agent.
    Adaptive,
    /// `||varpi - 1 z*||` against `t` and `T - t`.
    GeneratorError,
    /// The pooled training loss of each agent's model and of the consensus against `t`.
    TrainingLoss,
    /// Their accuracy (logistic regression) or residual norm (least squares) against `t`.
    ModelQuality,
    /// Tick spacing against `T - t` next to the measured tick latency (`clock.csv`).
    TickTiming,
}

impl Kind {
    /// Whether the figure has a time axis on which a hold phase is shaded.
    pub fn shades_hold(self) -> bool {
        matches!(
            self,
            Kind::Residual
                | Kind::Tracking
                | Kind::Adaptive
                | Kind::GeneratorError
                | Kind::TrainingLoss
                | Kind::ModelQuality
        )
    }

    /// Every kind, in report order.
    pub const ALL: [Kind; 8] = [
        Kind::Positions,
        Kind::Residual,
        Kind::Tracking,
        Kind::Adaptive,
        Kind::GeneratorError,
        Kind::TrainingLoss,
        Kind::ModelQuality,
        Kind::TickTiming,
    ];

    /// File name without extension.
    pub fn stem(self) -> &'static str {
        match self {
            Kind::Positions => "fig2-positions",
            Kind::Residual => "fig3-generator-residual",
            Kind::Tracking => "fig4-tracking-errors",
            Kind::Adaptive => "fig5-adaptive-states",
            Kind::GeneratorError => "generator-error",
            Kind::TrainingLoss => "training-loss",
            Kind::ModelQuality => "model-quality",
            Kind::TickTiming => "tick-timing",
        }
    }

    /// Short heading.
    pub fn heading(self) -> &'static str {
        match self {
            Kind::Positions => "Fig. 2 — positions in the plane",
            Kind::Residual => "Fig. 3 — generator error e_r and its rate",
            Kind::Tracking => "Fig. 4 — tracking errors",
            Kind::Adaptive => "Fig. 5 — adaptive states (Section VI)",
            Kind::GeneratorError => "Generator error against t and T − t",
            Kind::TrainingLoss => "Training loss against t",
            Kind::ModelQuality => "Accuracy or residual norm against t",
            Kind::TickTiming => "Tick spacing and measured tick latency against T − t",
        }
    }
}

/// A figure written to disk.
#[derive(Debug, Clone, PartialEq)]
pub struct Rendered {
    /// Which figure.
    pub kind: Kind,
    /// The PNG file.
    pub png: PathBuf,
    /// The SVG file.
    pub svg: PathBuf,
    /// Width and height in pixels.
    pub size: (u32, u32),
    /// Caption for the report (Markdown).
    pub caption: String,
}

/// What became of one kind of figure.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Written.
    Rendered(Rendered),
    /// Not applicable to this run.
    Skipped {
        /// Which figure.
        kind: Kind,
        /// Why.
        reason: String,
    },
}

fn write(
    kind: Kind,
    picture: &impl Picture,
    dir: &Path,
    caption: String,
    notes: &[String],
) -> Result<Outcome, ReportError> {
    let (png, svg) = render::save(picture, &dir.join(kind.stem()))?;
    let mut caption = caption;
    for n in notes {
        caption.push_str(&format!(" Note: {n}."));
    }
    Ok(Outcome::Rendered(Rendered {
        kind,
        png,
        svg,
        size: picture.size(),
        caption,
    }))
}

/// Render every figure that applies to `run` into `dir`.
pub fn render_all(run: &RunData, dir: &Path) -> Result<Vec<Outcome>, ReportError> {
    let generator = series::generator(run);
    Ok(vec![
        positions(run, dir)?,
        match &generator {
            Ok(g) => residual(run, g, dir)?,
            Err(why) => skipped(Kind::Residual, why),
        },
        tracking(run, dir)?,
        adaptive(run, dir)?,
        match &generator {
            Ok(g) => generator_error(run, g, dir)?,
            Err(why) => skipped(Kind::GeneratorError, why),
        },
    ]
    .into_iter()
    .chain(model_figures(run, dir)?)
    .chain(tick_timing(run, dir)?)
    .map(|outcome| with_hold_caption(outcome, run.hold_phase()))
    .collect())
}

/// A figure against `t` of a run that held after `t_end` says what its shaded band is.
fn with_hold_caption(outcome: Outcome, hold: Option<(f64, f64)>) -> Outcome {
    match (outcome, hold) {
        (Outcome::Rendered(mut r), Some((t_end, until))) if r.kind.shades_hold() => {
            r.caption.push_str(&format!(
                " The shaded band from t_end = {t_end} to hold_until = {until} is the hold \
                 phase: the generator stands still, the reference and the gains stay at their \
                 values at t_end."
            ));
            Outcome::Rendered(r)
        }
        (outcome, _) => outcome,
    }
}

/// Tick spacing and measured latency, from the coordinator's `clock.csv`; nothing for an
/// in-process run, which has no wall-clock rounds and no such log.
fn tick_timing(run: &RunData, dir: &Path) -> Result<Option<Outcome>, ReportError> {
    use dptco_formats::clock_log;
    let path = run.dir.join(clock_log::CLOCK_LOG_FILE);
    if !path.exists() {
        return Ok(None);
    }
    let log = match clock_log::read_clock_log(&path) {
        Ok(log) if !log.is_empty() => log,
        Ok(_) => {
            return Ok(Some(skipped(
                Kind::TickTiming,
                &NotApplicable(format!("{} has no tick", path.display())),
            )))
        }
        Err(e) => {
            return Ok(Some(skipped(
                Kind::TickTiming,
                &NotApplicable(e.to_string()),
            )))
        }
    };
    let r = &run.summary.run;
    let speed = r.pace.as_ref().map(|p| p.speed);
    let fig = timing::Timing::new(
        &r.scenario,
        &log,
        r.t0,
        r.big_t,
        speed.unwrap_or(1.0),
        speed.is_some(),
    );
    let recoveries: Vec<(f64, String)> = r
        .restarts
        .iter()
        .map(|x| (x.t, x.process.clone()))
        .collect();
    let fig = fig.with_recoveries(r.t0, r.big_t, &recoveries);
    let recovered = match recoveries.len() {
        0 => String::new(),
        n => format!(
            " The run recovered from {n} fault{} (summary.json's restarts): a dashed vertical \
             line at the tick in progress at each, where the lateness of the recovery starts.",
            if n == 1 { "" } else { "s" }
        ),
    };
    let kept = match &r.pace {
        Some(p) => format!(
            " Paced at speed {}: every tick was on time up to t_kept = {} (eps_kept = {:.3e}); \
             the largest lateness was {:.3} ms{}.",
            p.speed,
            p.t_kept,
            p.eps_kept,
            1e3 * p.max_lateness_s,
            match p.first_late_tick {
                Some(k) => format!(", the first late tick {k} (vertical line)"),
                None => String::new(),
            }
        ),
        None => String::new(),
    };
    let caption = format!(
        "Each tick's spacing t_(k+1) − t_k over the pace's speed (the wall time it may take) \
         and its measured latency (release to last report, from clock.csv), against \
         T + t0 − t on log-log axes. With ticks uniform in the natural clock the spacing \
         shrinks like T − t, so for a given latency there is a last instant the system keeps \
         up with: where the curves cross.{kept}{recovered}"
    );
    write(Kind::TickTiming, &fig, dir, caption, &[]).map(Some)
}

/// The training loss and the accuracy or residual norm of a data run; nothing for a run
/// without data objectives.
fn model_figures(run: &RunData, dir: &Path) -> Result<Vec<Outcome>, ReportError> {
    if run.privates.iter().all(|p| p.objective.data().is_none()) {
        return Ok(Vec::new());
    }
    let series = match model::series(run) {
        Ok(s) => s,
        Err(why) => {
            return Ok(vec![
                skipped(Kind::TrainingLoss, &why),
                skipped(Kind::ModelQuality, &why),
            ])
        }
    };
    let loss = fit::loss(run, &series);
    let caption = format!(
        "Training loss F(z(t)) − F(z*) against t, log scale, for each agent's estimate \
         z = ϖ_i(t) and for the consensus z = mean_i ϖ_i(t) (dashed), where F = Σ_j f_j is the \
         pooled objective over all agents' samples (ridge term included) and F(z*) = {:.6e}. \
         The dashed vertical line marks t = T.",
        series.loss_star
    );
    let loss = write(Kind::TrainingLoss, &loss, dir, caption, loss.clamping())?;
    let quality = fit::QualityFigure::new(run, &series);
    let what = match series.quality {
        model::Quality::Accuracy => {
            "the fraction of all agents' samples that the classifier \
             sign(x'z) labels correctly"
        }
        model::Quality::ResidualNorm => "the residual norm ‖X z − y‖ over all agents' samples",
    };
    let caption = format!(
        "{what}, against t, for each agent's estimate and for the consensus (dashed); grey: \
         the value at z*, {:.6}. The dashed vertical line marks t = T.",
        series.quality_star
    );
    let quality = write(Kind::ModelQuality, &quality, dir, caption, &[])?;
    Ok(vec![loss, quality])
}

fn skipped(kind: Kind, reason: &NotApplicable) -> Outcome {
    Outcome::Skipped {
        kind,
        reason: reason.to_string(),
    }
}

fn positions(run: &RunData, dir: &Path) -> Result<Outcome, ReportError> {
    let fig = match plane::Positions::new(run) {
        Ok(fig) => fig,
        Err(why) => return Ok(skipped(Kind::Positions, &why)),
    };
    let r = &run.summary.run;
    let caption = format!(
        "Outputs y_i(t) of the {} agents in the plane for {} ≤ t ≤ {} (T = {}): ◆ initial and \
         ● final positions{}, ○ the target{}.",
        r.agents,
        r.t0,
        r.t_end,
        r.big_t,
        if fig.has_source() {
            ", ▲ the heat source d*"
        } else {
            ""
        },
        if fig.is_formation() {
            " formation z* + ω_i (dashed outline)"
        } else {
            " z*"
        },
    );
    write(Kind::Positions, &fig, dir, caption, fig.notes())
}

fn residual(
    run: &RunData,
    g: &series::GeneratorSeries,
    dir: &Path,
) -> Result<Outcome, ReportError> {
    let fig = curves::residual(run, g);
    let caption = "‖e_r(t)‖ and ‖de_r/dt(t)‖ against t, log scale, where \
         e_r = [ϖ − 1⊗z*; p + ∇F(1⊗z*)] is stacked over all agents and de_r/dt is the \
         generator's right-hand side α(μ)[−(Lϖ + ∇F(ϖ) + p); Lϖ] evaluated at the logged \
         states; once e_r is at roundoff level, the rate shows α(μ) times that roundoff. The \
         dashed vertical line marks t = T."
        .to_string();
    write(Kind::Residual, &fig, dir, caption, fig.clamping())
}

fn tracking(run: &RunData, dir: &Path) -> Result<Outcome, ReportError> {
    let fig = curves::tracking(run, &series::tracking(run));
    let formation = run
        .privates
        .iter()
        .any(|p| p.objective.output_offset().iter().any(|w| *w != 0.0));
    let target = if formation { "z* + ω_i" } else { "z*" };
    let caption = format!(
        "Tracking error ‖y_i(t) − ({target})‖ of every agent against t, log scale. The dashed \
         vertical line marks t = T."
    );
    write(Kind::Tracking, &fig, dir, caption, fig.clamping())
}

fn adaptive(run: &RunData, dir: &Path) -> Result<Outcome, ReportError> {
    let fig = match adaptive::Adaptive::new(run, series::adaptive(run)) {
        Ok(fig) => fig,
        Err(why) => return Ok(skipped(Kind::Adaptive, &why)),
    };
    let caption = format!(
        "θ̂(t) (theta_hat), ‖x2(t)‖ and ‖x3(t)‖ of agent {}, the first agent with a Section VI \
         adaptive controller: values (top) and magnitudes on a log axis (bottom). The dashed \
         vertical lines mark t = T.",
        fig.agent()
    );
    write(Kind::Adaptive, &fig, dir, caption, fig.clamping())
}

fn generator_error(
    run: &RunData,
    g: &series::GeneratorSeries,
    dir: &Path,
) -> Result<Outcome, ReportError> {
    let fig = curves::GeneratorError::new(run, g);
    let caption = "Generator error ‖ϖ(t) − 1⊗z*‖ (all agents stacked) against t (left, log \
         scale) and against T − t on log-log axes (right, time running left to right). The \
         dashed line ∝ (T − t) through the initial error gives the scale: convergence within \
         the prescribed time shows as the error falling away from it as T − t shrinks."
        .to_string();
    write(Kind::GeneratorError, &fig, dir, caption, fig.clamping())
}
