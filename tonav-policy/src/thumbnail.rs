//! The camera's RGB-D thumbnail: what a policy trained without images sees of the
//! scene, as its `observation.environment_state`
//! ([`ENVIRONMENT_STATE`](crate::features::ENVIRONMENT_STATE)).
//!
//! An ACT on 160x120 images spends most of its training step in the ResNet-18 (about
//! 0.35 s a step at batch 8 on a 2-core CPU, with or without a smaller image: the
//! backbone's cost does not fall below ~0.16 s); on the thumbnail, one more encoder
//! token, the same model trains at ~0.02 s a step. The thumbnail keeps where things
//! are at about 1 cm at the manipulation's distances (a cell is 10x10 px of the 160x120
//! camera, 3 cm at 0.3 m, and the cell means move continuously with an edge inside it)
//! and how far they are (the depth channel).
//!
//! One definition for the recorder (`tonav teleop --thumbnail`) and the mission
//! (`tonav::mission::ActSource`), so that training and inference see the same values.
//!
//! ```
//! use tonav_core::{DepthImage, RgbImage};
//! use tonav_policy::thumbnail::{THUMBNAIL_LEN, rgbd_thumbnail};
//!
//! let (w, h) = (32, 24);
//! let color = vec![255u8; 3 * w * h];
//! let depth = vec![0.5f32; w * h];
//! let mut out = [0.0f32; THUMBNAIL_LEN];
//! rgbd_thumbnail(
//!     &RgbImage::new(w as u32, h as u32, &color)?,
//!     &DepthImage::from_metres(w as u32, h as u32, &depth)?,
//!     &mut out,
//! )?;
//! assert_eq!(out[0], 1.0); // red of the top-left cell, in [0, 1]
//! assert_eq!(out[THUMBNAIL_LEN - 1], 0.5); // depth of the bottom-right cell, m
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use tonav_core::{DepthImage, RgbImage};

/// Cells across.
pub const THUMBNAIL_COLS: usize = 16;
/// Cells down.
pub const THUMBNAIL_ROWS: usize = 12;
/// Channels per cell: red, green, blue (each in [0, 1]) and depth (m).
pub const THUMBNAIL_CHANNELS: usize = 4;
/// Values in a thumbnail: channel-major planes of rows of cells, `[4][12][16]`.
pub const THUMBNAIL_LEN: usize = THUMBNAIL_COLS * THUMBNAIL_ROWS * THUMBNAIL_CHANNELS;

/// Why a frame has no thumbnail.
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ThumbnailError {
    /// The colour image is smaller than the thumbnail's grid.
    TooSmall {
        /// Its width, px.
        width: u32,
        /// Its height, px.
        height: u32,
    },
    /// The depth image's size differs from the colour image's.
    DepthSize {
        /// The colour image's `(width, height)`, px.
        color: (u32, u32),
        /// The depth image's, px.
        depth: (u32, u32),
    },
}

impl core::fmt::Display for ThumbnailError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::TooSmall { width, height } => write!(
                f,
                "a {width}x{height} px image is smaller than the {THUMBNAIL_COLS}x{THUMBNAIL_ROWS} \
                 thumbnail"
            ),
            Self::DepthSize { color, depth } => write!(
                f,
                "the depth image is {}x{} px, the colour image {}x{} px",
                depth.0, depth.1, color.0, color.1
            ),
        }
    }
}

impl core::error::Error for ThumbnailError {}

/// The thumbnail of an aligned colour and depth image into `out`: the image is cut into
/// [`THUMBNAIL_COLS`] x [`THUMBNAIL_ROWS`] cells (cell `c` spans columns
/// `c * w / 16 .. (c + 1) * w / 16`, rows likewise), and each cell holds the mean red,
/// green and blue of its pixels / 255 and the mean of its depth readings, m (0 where it
/// has none), at `out[channel * 192 + row * 16 + col]`.
///
/// # Errors
/// [`ThumbnailError::TooSmall`] for an image under 16x12 px,
/// [`ThumbnailError::DepthSize`] if the depth image is not the colour image's size.
pub fn rgbd_thumbnail(
    color: &RgbImage<'_>,
    depth: &DepthImage<'_>,
    out: &mut [f32; THUMBNAIL_LEN],
) -> Result<(), ThumbnailError> {
    let (w, h) = (color.width() as usize, color.height() as usize);
    if w < THUMBNAIL_COLS || h < THUMBNAIL_ROWS {
        return Err(ThumbnailError::TooSmall {
            width: color.width(),
            height: color.height(),
        });
    }
    if (depth.width(), depth.height()) != (color.width(), color.height()) {
        return Err(ThumbnailError::DepthSize {
            color: (color.width(), color.height()),
            depth: (depth.width(), depth.height()),
        });
    }
    let plane = THUMBNAIL_COLS * THUMBNAIL_ROWS;
    let px = color.data();
    for row in 0..THUMBNAIL_ROWS {
        let (y0, y1) = (row * h / THUMBNAIL_ROWS, (row + 1) * h / THUMBNAIL_ROWS);
        for col in 0..THUMBNAIL_COLS {
            let (x0, x1) = (col * w / THUMBNAIL_COLS, (col + 1) * w / THUMBNAIL_COLS);
            let mut rgb = [0_u64; 3];
            let (mut depth_sum, mut readings) = (0.0_f64, 0_u32);
            for y in y0..y1 {
                for x in x0..x1 {
                    let i = y * w + x;
                    for (sum, v) in rgb.iter_mut().zip(&px[3 * i..3 * i + 3]) {
                        *sum += u64::from(*v);
                    }
                    if let Some(d) = depth.depth_m(i) {
                        depth_sum += d;
                        readings += 1;
                    }
                }
            }
            let n = ((y1 - y0) * (x1 - x0)) as f64;
            let cell = row * THUMBNAIL_COLS + col;
            for (c, sum) in rgb.iter().enumerate() {
                out[c * plane + cell] = (*sum as f64 / (255.0 * n)) as f32;
            }
            out[3 * plane + cell] = if readings == 0 {
                0.0
            } else {
                (depth_sum / f64::from(readings)) as f32
            };
        }
    }
    Ok(())
}

/// The names of the thumbnail's values, as a dataset's `meta/info.json` lists them:
/// `red_r0_c0`, …, `depth_r11_c15` (channel, row, column), in [`rgbd_thumbnail`]'s order.
#[must_use]
pub fn thumbnail_names() -> Vec<String> {
    let mut names = Vec::with_capacity(THUMBNAIL_LEN);
    for channel in ["red", "green", "blue", "depth"] {
        for row in 0..THUMBNAIL_ROWS {
            for col in 0..THUMBNAIL_COLS {
                names.push(format!("{channel}_r{row}_c{col}"));
            }
        }
    }
    names
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn thumb(w: u32, h: u32, color: &[u8], depth: &[f32]) -> [f32; THUMBNAIL_LEN] {
        let mut out = [f32::NAN; THUMBNAIL_LEN];
        rgbd_thumbnail(
            &RgbImage::new(w, h, color).unwrap(),
            &DepthImage::from_metres(w, h, depth).unwrap(),
            &mut out,
        )
        .unwrap();
        out
    }

    #[test]
    fn a_cell_is_the_mean_of_its_pixels_and_of_its_depth_readings() {
        let (w, h) = (32_u32, 24_u32);
        let mut color = vec![0_u8; 3 * 32 * 24];
        let mut depth = vec![1.0_f32; 32 * 24];
        // Cell (row 0, col 1) = pixels x 2..4, y 0..2: one pixel white, one depth hole.
        color[3 * 2..3 * 2 + 3].copy_from_slice(&[255, 255, 255]);
        depth[3] = 0.0;
        depth[2] = 2.0;
        let t = thumb(w, h, &color, &depth);
        let plane = THUMBNAIL_COLS * THUMBNAIL_ROWS;
        assert_eq!(t[1], 0.25);
        assert_eq!(t[plane + 1], 0.25);
        assert!(
            (t[3 * plane + 1] - 4.0 / 3.0).abs() < 1e-6,
            "{}",
            t[3 * plane + 1]
        );
        assert_eq!(t[0], 0.0);
        assert_eq!(t[3 * plane], 1.0);
    }

    #[test]
    fn small_or_mismatched_images_are_refused() {
        let mut out = [0.0; THUMBNAIL_LEN];
        let c = vec![0_u8; 3 * 15 * 12];
        let d = vec![0.0_f32; 15 * 12];
        assert_eq!(
            rgbd_thumbnail(
                &RgbImage::new(15, 12, &c).unwrap(),
                &DepthImage::from_metres(15, 12, &d).unwrap(),
                &mut out
            ),
            Err(ThumbnailError::TooSmall {
                width: 15,
                height: 12
            })
        );
        let c = vec![0_u8; 3 * 16 * 12];
        let d = vec![0.0_f32; 16 * 13];
        assert!(matches!(
            rgbd_thumbnail(
                &RgbImage::new(16, 12, &c).unwrap(),
                &DepthImage::from_metres(16, 13, &d).unwrap(),
                &mut out
            ),
            Err(ThumbnailError::DepthSize { .. })
        ));
    }

    #[test]
    fn names_follow_the_values_order() {
        let n = thumbnail_names();
        assert_eq!(n.len(), THUMBNAIL_LEN);
        assert_eq!(n[1], "red_r0_c1");
        assert_eq!(n[THUMBNAIL_COLS], "red_r1_c0");
        assert_eq!(n[THUMBNAIL_LEN - 1], "depth_r11_c15");
    }

    proptest! {
        /// Every value is finite, colours in [0, 1], depths within the readings' range
        /// (or 0); a uniform image gives a uniform thumbnail, whatever its size.
        #[test]
        fn values_are_bounded_and_uniform_images_stay_uniform(
            w in 16_u32..90, h in 12_u32..70, seed in any::<u64>(), v in any::<u8>(),
            dv in 0.1_f32..5.0,
        ) {
            let n = (w * h) as usize;
            let mut x = seed | 1;
            let mut next = || { x ^= x << 13; x ^= x >> 7; x ^= x << 17; x };
            let color: Vec<u8> = (0..3 * n).map(|_| next() as u8).collect();
            let depth: Vec<f32> = (0..n)
                .map(|_| if next() % 5 == 0 { 0.0 } else { 0.2 + (next() % 1000) as f32 / 250.0 })
                .collect();
            let t = thumb(w, h, &color, &depth);
            let plane = THUMBNAIL_COLS * THUMBNAIL_ROWS;
            for (i, val) in t.iter().enumerate() {
                prop_assert!(val.is_finite());
                if i < 3 * plane {
                    prop_assert!((0.0..=1.0).contains(val));
                } else {
                    prop_assert!(*val == 0.0 || (0.2..=4.2).contains(val), "{val}");
                }
            }
            let t = thumb(w, h, &vec![v; 3 * n], &vec![dv; n]);
            for (i, val) in t.iter().enumerate() {
                let want = if i < 3 * plane { f32::from(v) / 255.0 } else { dv };
                prop_assert!((val - want).abs() <= 1e-6 * want.max(1.0), "{i}: {val} vs {want}");
            }
        }
    }
}
