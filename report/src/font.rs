//! The figures' one font, embedded in the binary so that no system font file is needed:
//! DejaVu Sans (`assets/DejaVuSans.ttf`, licence in `assets/DejaVuSans-LICENSE.txt`). It has
//! the Greek letters, superscripts and symbols the labels use.

use crate::error::ReportError;
use plotters::style::{register_font, FontStyle};
use std::sync::OnceLock;

/// The family name every text style of the figures uses.
pub const FAMILY: &str = "sans-serif";

static DEJAVU_SANS: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Register the embedded font with `plotters` (once per process).
pub fn register() -> Result<(), ReportError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok =
        *REGISTERED.get_or_init(|| register_font(FAMILY, FontStyle::Normal, DEJAVU_SANS).is_ok());
    if ok {
        Ok(())
    } else {
        Err(ReportError::Font)
    }
}
