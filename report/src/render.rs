//! Writing one picture twice: as a PNG (drawn into an RGB buffer by the bitmap backend, then
//! encoded with `png`) and as an SVG (text left to the viewer's sans-serif font).

use crate::error::{DrawError, ReportError};
use crate::font;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Something drawable on any `plotters` backend.
pub trait Picture {
    /// Width and height in pixels.
    fn size(&self) -> (u32, u32);

    /// Draw onto a white area of [`Picture::size`].
    fn draw<DB>(&self, area: &DrawingArea<DB, Shift>) -> Result<(), DrawError>
    where
        DB: DrawingBackend,
        DB::ErrorType: 'static;
}

/// Write `<stem>.png` and `<stem>.svg`; returns both paths.
pub fn save(picture: &impl Picture, stem: &Path) -> Result<(PathBuf, PathBuf), ReportError> {
    font::register()?;
    let (w, h) = picture.size();
    let png_path = stem.with_extension("png");
    let svg_path = stem.with_extension("svg");
    let draw_error = |path: &Path| {
        let path = path.to_path_buf();
        move |cause| ReportError::Draw { path, cause }
    };

    let mut rgb = vec![0u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        paint(picture, &root).map_err(draw_error(&png_path))?;
    }
    write_png(&png_path, w, h, &rgb)?;

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        paint(picture, &root).map_err(draw_error(&svg_path))?;
    }
    if let Err(cause) = std::fs::write(&svg_path, svg) {
        return Err(ReportError::Write {
            path: svg_path,
            cause,
        });
    }
    Ok((png_path, svg_path))
}

/// Draw `picture` on a white `root` and finish the drawing.
fn paint<DB>(picture: &impl Picture, root: &DrawingArea<DB, Shift>) -> Result<(), DrawError>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    picture.draw(root)?;
    root.present()?;
    Ok(())
}

/// Encode an 8-bit RGB buffer as a PNG file.
pub fn write_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<(), ReportError> {
    let file = File::create(path).map_err(|cause| ReportError::Write {
        path: path.to_path_buf(),
        cause,
    })?;
    let png_error = |cause| ReportError::Png {
        path: path.to_path_buf(),
        cause,
    };
    let mut encoder = png::Encoder::new(BufWriter::new(file), width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_compression(png::Compression::High);
    let mut writer = encoder.write_header().map_err(png_error)?;
    writer.write_image_data(rgb).map_err(png_error)?;
    writer.finish().map_err(png_error)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_errors_name_the_file() {
        let path = std::env::temp_dir()
            .join(format!("dptco-render-{}-none", std::process::id()))
            .join("fig.png");
        let err = write_png(&path, 1, 1, &[0, 0, 0]).unwrap_err();
        assert!(matches!(err, ReportError::Write { .. }), "{err:?}");
        let message = err.to_string();
        assert!(
            message.starts_with(&format!("cannot write {}: ", path.display())),
            "{message}"
        );
    }
}
