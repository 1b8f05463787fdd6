//! A camera image as the ACT input wants it: [`ImageResize`] turns an 8-bit
//! interleaved RGB image of one size into the checkpoint camera's CHW values in `[0, 1]`
//! at its size, bilinearly.

use tonav_core::RgbImage;

use super::{ActError, CameraFeature};

/// One axis of a bilinear resize: for each output index, the two input indices and the
/// weight of the second.
#[derive(Clone, Debug, PartialEq)]
struct Axis {
    taps: Vec<(usize, usize, f32)>,
}

impl Axis {
    /// Half-pixel-centre sampling of `from` input pixels onto `to` output pixels.
    fn new(from: usize, to: usize) -> Self {
        let scale = from as f64 / to as f64;
        let last = from - 1;
        let taps = (0..to)
            .map(|i| {
                let x = ((i as f64 + 0.5) * scale - 0.5).clamp(0.0, last as f64);
                let lo = (x.floor() as usize).min(last);
                let hi = (lo + 1).min(last);
                (lo, hi, (x - lo as f64) as f32)
            })
            .collect();
        Self { taps }
    }
}

/// A planned resize from `width_px` x `height_px` RGB images to one camera input of a
/// checkpoint: bilinear with half-pixel centres (no antialiasing, so shrinking by more than
/// 2x skips pixels), the weights computed once, no allocation per image.
///
/// ```
/// use tonav_core::RgbImage;
/// use tonav_policy::act::{CameraFeature, ImageResize};
/// let camera = CameraFeature { key: "observation.images.front".into(), height: 1, width: 2 };
/// let resize = ImageResize::new(4, 2, &camera)?;
/// // Red 0, 10, 20, 30 along the row: averaged in pairs to 5 and 25.
/// let px: Vec<u8> = (0..2).flat_map(|_| (0..4u8).flat_map(|x| [10 * x, 0, 255])).collect();
/// let mut chw = vec![0.0; resize.output_len()];
/// resize.fill(&RgbImage::new(4, 2, &px)?, &mut chw)?;
/// assert!((chw[0] * 255.0 - 5.0).abs() < 1e-4 && (chw[1] * 255.0 - 25.0).abs() < 1e-4);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct ImageResize {
    width_px: u32,
    height_px: u32,
    xs: Axis,
    ys: Axis,
}

impl ImageResize {
    /// The resize of `width_px` x `height_px` images to `camera`'s size.
    ///
    /// # Errors
    /// [`ActError::ConfigValue`] (naming the camera's key) for an empty input or output
    /// size.
    pub fn new(width_px: u32, height_px: u32, camera: &CameraFeature) -> Result<Self, ActError> {
        if width_px == 0 || height_px == 0 || camera.width == 0 || camera.height == 0 {
            return Err(ActError::ConfigValue {
                key: camera.key.clone(),
                value: format!(
                    "cannot resize {width_px}x{height_px} px images to {}x{}",
                    camera.width, camera.height
                ),
            });
        }
        Ok(Self {
            width_px,
            height_px,
            xs: Axis::new(width_px as usize, camera.width),
            ys: Axis::new(height_px as usize, camera.height),
        })
    }

    /// The input size, `(width, height)` px.
    #[must_use]
    pub fn input_size(&self) -> (u32, u32) {
        (self.width_px, self.height_px)
    }

    /// Values in the output, `3 * height * width` of the camera input.
    #[must_use]
    pub fn output_len(&self) -> usize {
        3 * self.xs.taps.len() * self.ys.taps.len()
    }

    /// Writes `image` as CHW values in `[0, 1]` at the camera input's size into `out`.
    ///
    /// # Errors
    /// [`ActError::Observation`] if `image` is not of the input size or `out` does not
    /// hold [`ImageResize::output_len`] values.
    pub fn fill(&self, image: &RgbImage<'_>, out: &mut [f32]) -> Result<(), ActError> {
        if (image.width(), image.height()) != (self.width_px, self.height_px) {
            return Err(ActError::Observation {
                what: format!(
                    "camera image ({}x{} px, resized from {}x{})",
                    image.width(),
                    image.height(),
                    self.width_px,
                    self.height_px
                ),
                expected: 3 * self.width_px as usize * self.height_px as usize,
                actual: image.data().len(),
            });
        }
        if out.len() != self.output_len() {
            return Err(ActError::Observation {
                what: "resized image buffer".into(),
                expected: self.output_len(),
                actual: out.len(),
            });
        }
        let data = image.data();
        let w_in = self.width_px as usize;
        let (w, h) = (self.xs.taps.len(), self.ys.taps.len());
        let plane = w * h;
        let px = |x: usize, y: usize, c: usize| f32::from(data[3 * (y * w_in + x) + c]);
        for (v, &(y0, y1, fy)) in self.ys.taps.iter().enumerate() {
            for (u, &(x0, x1, fx)) in self.xs.taps.iter().enumerate() {
                for c in 0..3 {
                    let top = px(x0, y0, c) * (1.0 - fx) + px(x1, y0, c) * fx;
                    let bottom = px(x0, y1, c) * (1.0 - fx) + px(x1, y1, c) * fx;
                    out[c * plane + v * w + u] = (top * (1.0 - fy) + bottom * fy) / 255.0;
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera(height: usize, width: usize) -> CameraFeature {
        CameraFeature {
            key: "k".into(),
            height,
            width,
        }
    }

    #[test]
    fn resize_halves_by_averaging_and_keeps_the_same_size_exact() {
        // 4x2 image, red = 10 * column, green = 100 * row, blue = 255.
        let mut px = Vec::new();
        for y in 0..2u8 {
            for x in 0..4u8 {
                px.extend_from_slice(&[10 * x, 100 * y, 255]);
            }
        }
        let img = RgbImage::new(4, 2, &px).unwrap();
        let same = ImageResize::new(4, 2, &camera(2, 4)).unwrap();
        let mut out = vec![0.0; 3 * 8];
        same.fill(&img, &mut out).unwrap();
        for y in 0..2 {
            for x in 0..4 {
                let i = y * 4 + x;
                assert!((out[i] - (10 * x) as f32 / 255.0).abs() < 1e-6);
                assert!((out[8 + i] - (100 * y) as f32 / 255.0).abs() < 1e-6);
                assert!((out[16 + i] - 1.0).abs() < 1e-6);
            }
        }
        let half = ImageResize::new(4, 2, &camera(1, 2)).unwrap();
        let mut out = vec![0.0; 3 * 2];
        half.fill(&img, &mut out).unwrap();
        // Columns (0, 1) and (2, 3) averaged: red 5 and 25; rows averaged: green 50.
        assert!((out[0] - 5.0 / 255.0).abs() < 1e-6, "{out:?}");
        assert!((out[1] - 25.0 / 255.0).abs() < 1e-6, "{out:?}");
        assert!((out[2] - 50.0 / 255.0).abs() < 1e-6, "{out:?}");
        assert!((out[4] - 1.0).abs() < 1e-6);
        // Wrong sizes are errors, not panics.
        assert!(half.fill(&img, &mut [0.0; 5]).is_err());
        let other = RgbImage::new(2, 2, &px[..12]).unwrap();
        assert!(half.fill(&other, &mut out).is_err());
        assert!(ImageResize::new(0, 2, &camera(1, 2)).is_err());
    }

    proptest::proptest! {
        /// Any resize keeps a uniform image uniform and every value in [0, 1] (up to
        /// rounding), and the taps stay inside the source image.
        #[test]
        fn resize_keeps_uniform_images_uniform_and_in_range(
            src_w in 1usize..40, src_h in 1usize..40, dst_w in 1usize..40, dst_h in 1usize..40,
            rgb in proptest::array::uniform3(0u8..=255), noise_seed in 0u64..1000,
        ) {
            let n = src_w * src_h;
            let uniform: Vec<u8> = (0..n).flat_map(|_| rgb).collect();
            let mut noisy = uniform.clone();
            let mut h = noise_seed;
            for b in &mut noisy {
                h = h.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
                *b = (h >> 56) as u8;
            }
            let fit = ImageResize::new(src_w as u32, src_h as u32, &camera(dst_h, dst_w)).unwrap();
            for &(lo, hi, w) in fit.xs.taps.iter().chain(&fit.ys.taps) {
                proptest::prop_assert!(lo <= hi && (0.0..=1.0).contains(&w));
            }
            proptest::prop_assert!(fit.xs.taps.iter().all(|t| t.1 < src_w));
            proptest::prop_assert!(fit.ys.taps.iter().all(|t| t.1 < src_h));
            let mut out = vec![0.0; fit.output_len()];
            let img = RgbImage::new(src_w as u32, src_h as u32, &uniform).unwrap();
            fit.fill(&img, &mut out).unwrap();
            for c in 0..3 {
                let want = f32::from(rgb[c]) / 255.0;
                for v in &out[c * dst_w * dst_h..(c + 1) * dst_w * dst_h] {
                    proptest::prop_assert!((v - want).abs() < 1e-5, "{} vs {}", v, want);
                }
            }
            let img = RgbImage::new(src_w as u32, src_h as u32, &noisy).unwrap();
            fit.fill(&img, &mut out).unwrap();
            // (up to f32 rounding of the interpolation)
            proptest::prop_assert!(out.iter().all(|v| (-1e-6..=1.0 + 1e-6).contains(v)));
        }
    }
}
