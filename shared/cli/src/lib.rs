//! Command-line flags shared by every binary that loads a scenario (`coordinator run`,
//! `launch`, `simulate` and `agent`), so that all processes of a run see the same scenario.

pub mod placement;
pub mod transport;

use clap::{Args, ValueEnum};
use dptco_engine::clock::Spacing;
use dptco_engine::generator::Scheme;
use dptco_formats::privacy_spec::PrivacyMode;
use dptco_formats::scenario::Overrides;
use std::ffi::OsString;
use std::path::PathBuf;

/// Scenario selection and overrides shared by every command that runs a scenario.
#[derive(Debug, Clone, Args)]
pub struct ScenarioArgs {
    /// Scenario directory (holds scenario.toml and private/).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Use this topology file instead of the scenario's (no rebuild needed).
    #[arg(long)]
    pub topology: Option<PathBuf>,
    /// End at t0 + T (1 - eps).
    #[arg(long)]
    pub eps: Option<f64>,
    /// Or end where mu reaches this value, whichever is first.
    #[arg(long)]
    pub mu_max: Option<f64>,
    /// Override the prescribed time T.
    #[arg(long = "prescribed-time")]
    pub big_t: Option<f64>,
    /// Override the largest step (in s for uniform-s spacing).
    #[arg(long)]
    pub max_step: Option<f64>,
    /// Override the generator's Runge-Kutta scheme.
    #[arg(long, value_enum)]
    pub scheme: Option<SchemeArg>,
    /// Override the tick spacing.
    #[arg(long, value_enum)]
    pub spacing: Option<SpacingArg>,
    /// Override the relative tolerance of an adaptive schedule (`schedule.rtol`).
    #[arg(long)]
    pub rtol: Option<f64>,
    /// Override the privacy mode (`masked`: pairwise zero-sum masks of p_i(t0), see PRIVACY.md).
    #[arg(long, value_enum)]
    pub privacy: Option<PrivacyArg>,
    /// Override the public mask scale of the masked mode.
    #[arg(long)]
    pub mask_scale: Option<f64>,
}

/// `--privacy` values.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum PrivacyArg {
    /// `p_i(t0)` as in the private files; no key exchange.
    Plain,
    /// Pairwise zero-sum masks of `p_i(t0)` from an X25519 key exchange between neighbours.
    Masked,
}

/// `--scheme` values.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum SchemeArg {
    /// Forward Euler.
    Euler,
    /// Heun.
    Heun,
    /// Classic RK4.
    Rk4,
    /// Bogacki-Shampine 3(2), with an error estimate.
    Bs32,
    /// Dormand-Prince 5(4), with an error estimate.
    Dp54,
}

/// `--spacing` values.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum SpacingArg {
    /// Uniform in the natural clock s.
    UniformS,
    /// Uniform in t.
    UniformT,
    /// Error-controlled steps in s (needs bs32 or dp54).
    Adaptive,
}

impl ScenarioArgs {
    /// The overrides these flags ask for.
    pub fn overrides(&self) -> Overrides {
        Overrides {
            topology: self.topology.clone(),
            eps: self.eps,
            mu_max: self.mu_max,
            big_t: self.big_t,
            max_step: self.max_step,
            scheme: self.scheme.map(|s| match s {
                SchemeArg::Euler => Scheme::Euler,
                SchemeArg::Heun => Scheme::Heun,
                SchemeArg::Rk4 => Scheme::Rk4,
                SchemeArg::Bs32 => Scheme::Bs32,
                SchemeArg::Dp54 => Scheme::Dp54,
            }),
            spacing: self.spacing.map(|s| match s {
                SpacingArg::UniformS => Spacing::UniformS,
                SpacingArg::UniformT => Spacing::UniformT,
                SpacingArg::Adaptive => Spacing::Adaptive,
            }),
            rtol: self.rtol,
            privacy: self.privacy.map(|p| match p {
                PrivacyArg::Plain => PrivacyMode::Plain,
                PrivacyArg::Masked => PrivacyMode::Masked,
            }),
            mask_scale: self.mask_scale,
        }
    }
}

impl ScenarioArgs {
    /// The same flags as command-line arguments, to start another process on this scenario.
    pub fn to_args(&self) -> Vec<OsString> {
        let mut out: Vec<OsString> = vec!["--scenario".into(), self.scenario.clone().into()];
        if let Some(t) = &self.topology {
            out.extend(["--topology".into(), t.clone().into()]);
        }
        let mut num = |flag: &str, v: Option<f64>| {
            if let Some(v) = v {
                out.extend([flag.into(), format!("{v:?}").into()]);
            }
        };
        num("--eps", self.eps);
        num("--mu-max", self.mu_max);
        num("--prescribed-time", self.big_t);
        num("--max-step", self.max_step);
        num("--rtol", self.rtol);
        num("--mask-scale", self.mask_scale);
        if let Some(s) = self.scheme {
            out.extend([
                "--scheme".into(),
                s.to_possible_value().expect("named").get_name().into(),
            ]);
        }
        if let Some(s) = self.spacing {
            out.extend([
                "--spacing".into(),
                s.to_possible_value().expect("named").get_name().into(),
            ]);
        }
        if let Some(p) = self.privacy {
            out.extend([
                "--privacy".into(),
                p.to_possible_value().expect("named").get_name().into(),
            ]);
        }
        out
    }
}

/// The log filter without `RUST_LOG`: `info`, except zenoh's own chatter (session ids,
/// listening addresses), and its warnings, which the error that follows them repeats; only its errors show.
pub const DEFAULT_FILTER: &str =
    "info,zenoh=error,zenoh_transport=error,zenoh_link_tcp=error,zenoh_config=error,zenoh_util=error";

/// Log output format on stderr.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    Text,
    /// One JSON object per line, for machine reading.
    Json,
}

impl LogFormat {
    /// Start `tracing` on stderr in this format; `RUST_LOG` sets the filter (default [`DEFAULT_FILTER`]).
    pub fn init(self) {
        let filter = tracing_subscriber::EnvFilter::try_from_default_env()
            .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT_FILTER));
        let builder = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr);
        match self {
            LogFormat::Text => builder.init(),
            LogFormat::Json => builder.json().init(),
        }
    }

    /// The flag that selects this format in another dptco process.
    pub fn to_args(self) -> [OsString; 2] {
        let name = match self {
            LogFormat::Text => "text",
            LogFormat::Json => "json",
        };
        ["--log-format".into(), name.into()]
    }
}
