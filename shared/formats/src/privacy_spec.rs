//! `[privacy]` of the public scenario file: which privacy mode a run uses. The masks themselves
//! are computed by the `dptco-privacy` crate.

use serde::{Deserialize, Serialize};

/// Privacy mode of a run (`[privacy] mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum PrivacyMode {
    /// `p_i(t0)` from the private files (zero in every shipped scenario); no key exchange.
    #[default]
    Plain,
    /// `p_i(t0)` hides a pairwise zero-sum mask agreed with the neighbours at start-up.
    Masked,
}

/// `[privacy]` of the public scenario file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PrivacySpec {
    /// `plain` (default) or `masked`.
    #[serde(default)]
    pub mode: PrivacyMode,
    /// Every entry of a pairwise mask lies in `[-mask_scale, mask_scale]` (masked mode only).
    #[serde(default = "default_mask_scale")]
    pub mask_scale: f64,
}

fn default_mask_scale() -> f64 {
    1.0
}

impl Default for PrivacySpec {
    fn default() -> Self {
        PrivacySpec {
            mode: PrivacyMode::Plain,
            mask_scale: default_mask_scale(),
        }
    }
}

impl PrivacySpec {
    /// Whether the run exchanges keys and masks `p_i(t0)`.
    pub fn is_masked(&self) -> bool {
        self.mode == PrivacyMode::Masked
    }
}
