//! Image error against a reference, over linear premultiplied RGBA in [0, 1].

use crate::render::Image;
use crate::{Error, Result};

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ImageError {
    pub rmse: f64,
    pub max_abs: f64,
    /// 20 log10(1 / rmse); capped at 200 dB for identical images.
    pub psnr_db: f64,
    /// Share of pixels whose largest channel difference exceeds 0.03.
    pub frac_pixels_over_3pct: f64,
}

pub fn compare(image: &Image, reference: &Image) -> Result<ImageError> {
    if image.width != reference.width || image.height != reference.height {
        return Err(Error::Invalid(format!(
            "cannot compare a {}x{} image with a {}x{} reference",
            image.width, image.height, reference.width, reference.height
        )));
    }
    let mut sum_sq = 0.0f64;
    let mut max_abs = 0.0f64;
    let mut over = 0usize;
    for (a, b) in image.pixels.iter().zip(&reference.pixels) {
        let mut pixel_max = 0.0f64;
        for k in 0..4 {
            let d = (a[k] as f64 - b[k] as f64).abs();
            let d = if d.is_finite() { d } else { f64::INFINITY };
            sum_sq += d * d;
            pixel_max = pixel_max.max(d);
        }
        max_abs = max_abs.max(pixel_max);
        if pixel_max > 0.03 {
            over += 1;
        }
    }
    let n = image.pixels.len().max(1) as f64;
    let rmse = (sum_sq / (4.0 * n)).sqrt();
    let psnr_db = if rmse > 0.0 {
        (20.0 * (1.0 / rmse).log10()).min(200.0)
    } else {
        200.0
    };
    Ok(ImageError {
        rmse,
        max_abs,
        psnr_db,
        frac_pixels_over_3pct: over as f64 / n,
    })
}
