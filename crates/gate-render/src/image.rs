//! Batches of RGB images, `[N, H, W, 3]` `u8`, and PNG export.

use std::path::Path;

use crate::error::{RenderError, Result};

/// A contiguous batch of RGB images, row-major `[n, height, width, 3]`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ImageBatch {
    /// Number of images.
    pub n: usize,
    /// Image height (pixels).
    pub height: usize,
    /// Image width (pixels).
    pub width: usize,
    /// The pixels, `n · height · width · 3` bytes.
    pub data: Vec<u8>,
}

impl ImageBatch {
    /// A batch of black images.
    pub fn zeros(n: usize, height: usize, width: usize) -> Self {
        Self {
            n,
            height,
            width,
            data: vec![0; n * height * width * 3],
        }
    }

    /// Wraps existing pixels; errors if the length does not match.
    pub fn from_raw(n: usize, height: usize, width: usize, data: Vec<u8>) -> Result<Self> {
        let expected = n * height * width * 3;
        if data.len() != expected {
            return Err(RenderError::BufferSize {
                what: format!("[{n}, {height}, {width}, 3]"),
                expected,
                got: data.len(),
            });
        }
        Ok(Self {
            n,
            height,
            width,
            data,
        })
    }

    /// Bytes of one image.
    pub fn image_len(&self) -> usize {
        self.height * self.width * 3
    }

    /// The pixels of image `i` (`[height, width, 3]`).
    pub fn view(&self, i: usize) -> &[u8] {
        let l = self.image_len();
        &self.data[i * l..(i + 1) * l]
    }

    /// The RGB value of pixel `(x, y)` of image `i`.
    pub fn pixel(&self, i: usize, x: usize, y: usize) -> [u8; 3] {
        let o = i * self.image_len() + (y * self.width + x) * 3;
        [self.data[o], self.data[o + 1], self.data[o + 2]]
    }

    /// Mean of all channels of image `i`, in [0, 255].
    pub fn mean_intensity(&self, i: usize) -> f64 {
        let v = self.view(i);
        v.iter().map(|&b| b as f64).sum::<f64>() / v.len().max(1) as f64
    }

    /// A copy with every image enlarged `factor` times (nearest neighbour),
    /// for figures.
    pub fn upscaled(&self, factor: usize) -> Self {
        let f = factor.max(1);
        let (w, h) = (self.width * f, self.height * f);
        let mut data = Vec::with_capacity(self.n * w * h * 3);
        for i in 0..self.n {
            for y in 0..h {
                for x in 0..w {
                    data.extend_from_slice(&self.pixel(i, x / f, y / f));
                }
            }
        }
        Self {
            n: self.n,
            height: h,
            width: w,
            data,
        }
    }

    /// Writes image `i` as an RGB PNG.
    pub fn save_png(&self, i: usize, path: impl AsRef<Path>) -> Result<()> {
        write_png(
            path.as_ref(),
            self.width as u32,
            self.height as u32,
            self.view(i),
        )
    }

    /// Writes images `indices` as a grid with `cols` columns, separated by
    /// a 2-pixel white border.
    pub fn save_grid_png(
        &self,
        indices: &[usize],
        cols: usize,
        path: impl AsRef<Path>,
    ) -> Result<()> {
        let (w, h) = (self.width, self.height);
        let cols = cols.max(1).min(indices.len().max(1));
        let rows = indices.len().div_ceil(cols);
        let b = 2;
        let (gw, gh) = (cols * (w + b) + b, rows * (h + b) + b);
        let mut grid = vec![255u8; gw * gh * 3];
        for (k, &i) in indices.iter().enumerate() {
            let (c, r) = (k % cols, k / cols);
            let img = self.view(i);
            for y in 0..h {
                let dst = ((r * (h + b) + b + y) * gw + c * (w + b) + b) * 3;
                grid[dst..dst + w * 3].copy_from_slice(&img[y * w * 3..(y + 1) * w * 3]);
            }
        }
        write_png(path.as_ref(), gw as u32, gh as u32, &grid)
    }
}

/// Writes RGB8 pixels as a PNG file (creating parent directories).
pub fn write_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<()> {
    let io_err = |e: std::io::Error| RenderError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let png_err = |e: png::EncodingError| RenderError::Png {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    if rgb.len() != (width * height * 3) as usize {
        return Err(RenderError::BufferSize {
            what: format!("{width}x{height} RGB"),
            expected: (width * height * 3) as usize,
            got: rgb.len(),
        });
    }
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io_err)?;
    }
    let file = std::fs::File::create(path).map_err(io_err)?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(png_err)?;
    writer.write_image_data(rgb).map_err(png_err)?;
    writer.finish().map_err(png_err)?;
    Ok(())
}

/// Reads an 8-bit RGB PNG: `(width, height, pixels)`.
pub fn read_png(path: &Path) -> Result<(u32, u32, Vec<u8>)> {
    let io_err = |e: std::io::Error| RenderError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let png_err = |e: png::DecodingError| RenderError::Png {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let file = std::fs::File::open(path).map_err(io_err)?;
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .map_err(png_err)?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| RenderError::Png {
            path: path.display().to_string(),
            message: "image too large".into(),
        })?;
    let mut buf = vec![0; size];
    let info = reader.next_frame(&mut buf).map_err(png_err)?;
    if info.color_type != png::ColorType::Rgb || info.bit_depth != png::BitDepth::Eight {
        return Err(RenderError::Png {
            path: path.display().to_string(),
            message: format!(
                "expected 8-bit RGB, got {:?} {:?}",
                info.color_type, info.bit_depth
            ),
        });
    }
    buf.truncate(info.buffer_size());
    Ok((info.width, info.height, buf))
}
