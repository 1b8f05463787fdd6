//! Camera frames: raw RGB and the PNG bytes stored in the table.

use super::DatasetError;

/// An 8-bit RGB image, row-major, 3 bytes per pixel.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RgbFrame {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// `width * height * 3` bytes.
    pub data: Vec<u8>,
}

impl RgbFrame {
    /// An image from its pixels.
    ///
    /// # Errors
    /// [`DatasetError::InvalidInput`] if `data` is not `width * height * 3` bytes or a
    /// side is zero.
    pub fn new(width: u32, height: u32, data: Vec<u8>) -> Result<Self, DatasetError> {
        let expected = (width as usize)
            .checked_mul(height as usize)
            .and_then(|n| n.checked_mul(3));
        if width == 0 || height == 0 || expected != Some(data.len()) {
            return Err(DatasetError::InvalidInput {
                field: "image",
                what: format!(
                    "{width}x{height} RGB needs 3 bytes per pixel, got {}",
                    data.len()
                ),
            });
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// Encodes the image as PNG (lossless).
    ///
    /// # Errors
    /// [`DatasetError::Png`] from the encoder.
    pub fn to_png(&self) -> Result<EncodedImage, DatasetError> {
        let png_err = |e: png::EncodingError| DatasetError::Png {
            what: "frame".to_owned(),
            message: e.to_string(),
        };
        let mut bytes = Vec::new();
        let mut encoder = png::Encoder::new(&mut bytes, self.width, self.height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_compression(png::Compression::Fast);
        let mut writer = encoder.write_header().map_err(png_err)?;
        writer.write_image_data(&self.data).map_err(png_err)?;
        writer.finish().map_err(png_err)?;
        Ok(EncodedImage { bytes, path: None })
    }
}

/// An image as the table stores it: encoded bytes (PNG, JPEG, ...) and/or a path
/// relative to the dataset root (HF `datasets.Image` storage).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EncodedImage {
    /// The encoded file content (empty when only a path is stored).
    pub bytes: Vec<u8>,
    /// A file path, when the image lives outside the table.
    pub path: Option<String>,
}

impl EncodedImage {
    /// Decodes PNG bytes into 8-bit RGB (grey and RGBA images are converted).
    ///
    /// # Errors
    /// [`DatasetError::Png`] if the bytes are not an 8-bit PNG.
    pub fn decode_png(&self) -> Result<RgbFrame, DatasetError> {
        let err = |m: String| DatasetError::Png {
            what: self
                .path
                .clone()
                .unwrap_or_else(|| "image bytes".to_owned()),
            message: m,
        };
        let mut decoder = png::Decoder::new(std::io::Cursor::new(&self.bytes));
        decoder.set_transformations(png::Transformations::EXPAND);
        let mut reader = decoder.read_info().map_err(|e| err(e.to_string()))?;
        let size = reader
            .output_buffer_size()
            .ok_or_else(|| err("image too large".to_owned()))?;
        let mut buf = vec![0; size];
        let info = reader
            .next_frame(&mut buf)
            .map_err(|e| err(e.to_string()))?;
        if info.bit_depth != png::BitDepth::Eight {
            return Err(err(format!("bit depth {:?} is not 8", info.bit_depth)));
        }
        buf.truncate(info.buffer_size());
        let channels = info.color_type.samples();
        let data = match channels {
            3 => buf,
            4 => buf
                .chunks_exact(4)
                .flat_map(|p| [p[0], p[1], p[2]])
                .collect(),
            1 => buf.iter().flat_map(|&g| [g, g, g]).collect(),
            2 => buf
                .chunks_exact(2)
                .flat_map(|p| [p[0], p[0], p[0]])
                .collect(),
            n => return Err(err(format!("{n} channels"))),
        };
        RgbFrame::new(info.width, info.height, data)
    }
}
