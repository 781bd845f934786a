//! Image error against a reference, over linear premultiplied RGBA in [0, 1].

use crate::render::Image;
use crate::{Error, Result};

/// Error of an image against a reference, over all four channels of every pixel.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ImageError {
    /// Root mean square of the channel differences (RGBA in 0..1; infinite if any is NaN).
    pub rmse: f64,
    /// Largest absolute channel difference over all pixels.
    pub max_abs: f64,
    /// 20 log10(1 / rmse); capped at 200 dB for identical images.
    pub psnr_db: f64,
    /// Share of pixels whose largest channel difference exceeds 0.03.
    pub frac_pixels_over_3pct: f64,
    /// Pixels either image shows anything in (alpha above 1/255): the fluid's footprint.
    pub covered_pixels: usize,
    /// Share of the covered pixels whose largest channel difference exceeds 0.03. Unlike
    /// `frac_pixels_over_3pct` it does not shrink when the fluid fills less of the image
    /// (a far camera).
    pub frac_covered_pixels_over_3pct: f64,
}

/// The [`ImageError`] of `image` against `reference`; an error if their sizes differ.
///
/// ```
/// use topocast::render::{metrics::compare, Image};
/// let a = Image { width: 2, height: 1, pixels: vec![[0.5; 4], [0.0; 4]] };
/// let b = Image { width: 2, height: 1, pixels: vec![[0.5; 4], [0.1, 0.0, 0.0, 0.1]] };
/// let e = compare(&a, &b)?;
/// assert!(e.max_abs > 0.09 && e.rmse > 0.0);
/// # Ok::<(), topocast::Error>(())
/// ```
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
    let (mut covered, mut covered_over) = (0usize, 0usize);
    for (a, b) in image.pixels.iter().zip(&reference.pixels) {
        let mut pixel_max = 0.0f64;
        for k in 0..4 {
            let d = (a[k] as f64 - b[k] as f64).abs();
            let d = if d.is_finite() { d } else { f64::INFINITY };
            sum_sq += d * d;
            pixel_max = pixel_max.max(d);
        }
        max_abs = max_abs.max(pixel_max);
        let is_covered = a[3].max(b[3]) > 1.0 / 255.0;
        covered += is_covered as usize;
        if pixel_max > 0.03 {
            over += 1;
            covered_over += is_covered as usize;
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
        covered_pixels: covered,
        frac_covered_pixels_over_3pct: covered_over as f64 / covered.max(1) as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(pixels: Vec<[f32; 4]>) -> Image {
        Image {
            width: pixels.len() as u32,
            height: 1,
            pixels,
        }
    }

    #[test]
    fn covered_share_counts_only_pixels_either_image_shows() {
        let empty = [0.0; 4];
        let fluid = [0.5, 0.2, 0.1, 0.8];
        let off = [0.6, 0.2, 0.1, 0.8];
        // Reference: two fluid pixels, two empty. The image misses one fluid pixel by 0.1,
        // and shows fluid in one pixel the reference leaves empty.
        let reference = image(vec![fluid, fluid, empty, empty]);
        let rendered = image(vec![fluid, off, fluid, empty]);
        let e = compare(&rendered, &reference).unwrap();
        assert_eq!(e.covered_pixels, 3);
        assert!((e.frac_pixels_over_3pct - 0.5).abs() < 1e-12);
        assert!((e.frac_covered_pixels_over_3pct - 2.0 / 3.0).abs() < 1e-12);
    }
}
