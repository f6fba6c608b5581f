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

/// The log filter without `RUST_LOG`: `info`, and nothing of zenoh's own (the targets `zenoh`,
/// `zenoh_transport`, `zenoh_link_tcp`, ...: a directive matches every target it begins). zenoh's
/// internal lines speak of its internals (session ids, routing tables, `Received Data for unknown
/// key_expr` while a session winds down) and end with the path of zenoh's source where it was
/// built; what a run needs to say about zenoh it says itself, in the error of the call that failed
/// (`dptco_zenoh::ZenohError`, without those paths). `RUST_LOG` replaces this filter, so
/// `RUST_LOG=info,zenoh=warn` (or `debug`) shows them again.
pub const DEFAULT_FILTER: &str = "info,zenoh=off";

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
            .unwrap_or_else(|_| default_filter());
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

/// [`DEFAULT_FILTER`] as a filter.
fn default_filter() -> tracing_subscriber::EnvFilter {
    tracing_subscriber::EnvFilter::new(DEFAULT_FILTER)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Mutex};

    /// A writer that keeps what the subscriber writes.
    #[derive(Clone, Default)]
    struct Captured(Arc<Mutex<Vec<u8>>>);

    impl std::io::Write for Captured {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    /// What the events of `emit` print under `filter`.
    fn printed(filter: tracing_subscriber::EnvFilter, emit: impl FnOnce()) -> String {
        let out = Captured::default();
        let writer = out.clone();
        let subscriber = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_ansi(false)
            .with_writer(move || writer.clone())
            .finish();
        tracing::subscriber::with_default(subscriber, emit);
        let bytes = out.0.lock().unwrap().clone();
        String::from_utf8(bytes).unwrap()
    }

    /// zenoh's events, at any level and from any of its crates, as zenoh writes them.
    fn zenoh_events() {
        tracing::error!(
            target: "zenoh::api::session",
            "Received Data for unknown key_expr: Remote resource 1 not found at src/api/session.rs:299."
        );
        tracing::warn!(target: "zenoh_transport::unicast", "link expired");
        tracing::info!(target: "zenoh_link_tcp", "listening");
        tracing::info!(target: "dptco_zenoh::coordinator", "our own line");
        tracing::info!(target: "coordinator::clock", "the coordinator's line");
    }

    #[test]
    fn the_default_filter_keeps_zenoh_s_own_lines_out_and_ours_in() {
        let text = printed(default_filter(), zenoh_events);
        assert!(text.contains("our own line"), "{text}");
        assert!(text.contains("the coordinator's line"), "{text}");
        for gone in ["unknown key_expr", ".rs:", "link expired", "listening"] {
            assert!(!text.contains(gone), "`{gone}` printed: {text}");
        }
    }

    #[test]
    fn a_filter_that_asks_for_zenoh_s_lines_shows_them() {
        let filter = tracing_subscriber::EnvFilter::new("info,zenoh=warn");
        let text = printed(filter, zenoh_events);
        assert!(text.contains("unknown key_expr"), "{text}");
        assert!(text.contains("link expired"), "{text}");
        assert!(!text.contains("listening"), "{text}");
    }
}
