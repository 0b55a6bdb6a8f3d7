//! Map images: Netpbm greymaps and pixmaps (PGM `P5`/`P2`, PPM `P6`/`P3`) and PNG (grey, grey
//! with alpha, RGB, RGBA, palette; 8 or 16 bits), told apart by their first bytes, not by the
//! file name, since drawing programs and map savers name files freely.
//!
//! Decoding keeps each pixel's channels as map_server sees them (a grey value stands for equal
//! red, green and blue) on a 0..=255 scale; what a pixel means for the map (mode, negate,
//! thresholds) is the YAML's business.

use super::MapError;
use std::path::Path;

/// The most pixels a PNG may declare. A PNG of a few kilobytes can claim a size whose pixels
/// would not fit in memory; 2^28 pixels (16384 x 16384) is far past any map a message carries.
const MAX_PNG_PIXELS: u64 = 1 << 28;

/// The longest side a map image may have.
const MAX_SIDE: u32 = 65536;

const PNG_SIGNATURE: &[u8] = b"\x89PNG\r\n\x1a\n";

/// One pixel as map_server reads it, on a 0..=255 scale whatever the file's bit depth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Pixel {
    /// Red + green + blue; a grey pixel counts its value three times.
    pub rgb_sum: f32,
    /// Opacity (255 opaque, 0 transparent), `None` when the image has no alpha channel.
    pub alpha: Option<f32>,
}

/// Sample storage: 8-bit values as they are, deeper ones with the value that means white.
#[derive(Debug)]
enum Samples {
    Eight(Vec<u8>),
    Deep { values: Vec<u16>, max: u16 },
}

/// A decoded image, row 0 at the top, channels interleaved.
#[derive(Debug)]
pub(crate) struct Image {
    pub width: u32,
    pub height: u32,
    /// 1 grey, 2 grey + alpha, 3 RGB, 4 RGBA.
    channels: usize,
    samples: Samples,
}

impl Image {
    /// The pixel at column `x`, row `y` (row 0 at the top).
    pub fn pixel(&self, x: u32, y: u32) -> Pixel {
        let base = (y as usize * self.width as usize + x as usize) * self.channels;
        let s = |k: usize| -> f32 {
            match &self.samples {
                Samples::Eight(v) => v[base + k] as f32,
                Samples::Deep { values, max } => values[base + k] as f32 * 255.0 / *max as f32,
            }
        };
        match self.channels {
            1 => Pixel {
                rgb_sum: 3.0 * s(0),
                alpha: None,
            },
            2 => Pixel {
                rgb_sum: 3.0 * s(0),
                alpha: Some(s(1)),
            },
            3 => Pixel {
                rgb_sum: s(0) + s(1) + s(2),
                alpha: None,
            },
            _ => Pixel {
                rgb_sum: s(0) + s(1) + s(2),
                alpha: Some(s(3)),
            },
        }
    }
}

/// Decodes a map image, recognising the format by its first bytes.
pub(crate) fn decode(path: &Path, bytes: &[u8]) -> Result<Image, MapError> {
    if bytes.starts_with(PNG_SIGNATURE) {
        parse_png(path, bytes)
    } else {
        parse_netpbm(path, bytes)
    }
}

fn image_err(path: &Path, reason: impl Into<String>) -> MapError {
    MapError::Image {
        path: path.to_owned(),
        reason: reason.into(),
    }
}

/// Parses a binary (P5, P6) or ASCII (P2, P3) Netpbm greymap or pixmap with a maximum value
/// up to 65535 (two big-endian bytes per sample in the binary forms when above 255).
pub(crate) fn parse_netpbm(path: &Path, bytes: &[u8]) -> Result<Image, MapError> {
    let bad = |reason: &str| image_err(path, reason);
    let mut pos = 0usize;
    let mut tokens = Vec::new();
    // Magic, width, height, maxval: whitespace-separated, `#` comments to end of line.
    while tokens.len() < 4 {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if pos < bytes.len() && bytes[pos] == b'#' {
            while pos < bytes.len() && bytes[pos] != b'\n' {
                pos += 1;
            }
            continue;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if start == pos {
            return Err(bad("truncated header"));
        }
        tokens.push(String::from_utf8_lossy(&bytes[start..pos]).into_owned());
        if tokens.len() == 1 && !matches!(tokens[0].as_str(), "P2" | "P3" | "P5" | "P6") {
            return Err(bad(&format!(
                "magic {:?} is not P5, P2 (PGM), P6, P3 (PPM) or PNG",
                tokens[0]
            )));
        }
    }
    let magic = tokens[0].as_str();
    let channels = if matches!(magic, "P3" | "P6") { 3 } else { 1 };
    let num = |s: &str, what: &str| {
        s.parse::<u32>()
            .map_err(|_| bad(&format!("{what} {s:?} is not a number")))
    };
    let (w, h, maxval) = (
        num(&tokens[1], "width")?,
        num(&tokens[2], "height")?,
        num(&tokens[3], "maxval")?,
    );
    if w == 0 || h == 0 || maxval == 0 || maxval > 65535 {
        return Err(bad(
            "width and height must be at least 1 and maxval in 1..=65535",
        ));
    }
    if w > MAX_SIDE || h > MAX_SIDE {
        return Err(bad("image larger than 65536 pixels on a side"));
    }
    let n = w as usize * h as usize * channels;
    // A sample above maxval is a broken file, not a bright pixel: clamping it to white would
    // turn a wall drawn that way into free floor.
    let check = |v: u32| -> Result<u32, String> {
        if v > maxval {
            Err(format!("pixel value {v} above maxval {maxval}"))
        } else {
            Ok(v)
        }
    };
    let raw: Vec<u32> = match magic {
        "P5" | "P6" => {
            pos += 1; // the single whitespace after maxval
            let width = if maxval > 255 { 2 } else { 1 };
            let data = pos
                .checked_add(n * width)
                .and_then(|end| bytes.get(pos..end))
                .ok_or_else(|| bad("pixel data shorter than width x height"))?;
            data.chunks_exact(width)
                .map(|c| check(c.iter().fold(0u32, |acc, &b| acc << 8 | b as u32)))
                .collect::<Result<_, _>>()
                .map_err(|e| bad(&e))?
        }
        _ => {
            let text = String::from_utf8_lossy(&bytes[pos..]);
            let vals: Vec<u32> = text
                .split_ascii_whitespace()
                .take(n)
                .map(|t| {
                    t.parse::<u32>()
                        .map_err(|_| format!("non-numeric pixel {t:?}"))
                        .and_then(check)
                })
                .collect::<Result<_, _>>()
                .map_err(|e| bad(&e))?;
            if vals.len() != n {
                return Err(bad("pixel data shorter than width x height"));
            }
            vals
        }
    };
    // Up to 255 levels the samples are rescaled to 0..=255 in integers (rounding down); deeper
    // files keep their values and are scaled per pixel.
    let samples = if maxval <= 255 {
        Samples::Eight(raw.iter().map(|&v| ((v * 255) / maxval) as u8).collect())
    } else {
        Samples::Deep {
            values: raw.iter().map(|&v| v as u16).collect(),
            max: maxval as u16,
        }
    };
    Ok(Image {
        width: w,
        height: h,
        channels,
        samples,
    })
}

/// Parses a PNG of any colour type: palettes expand to RGB, a `tRNS` chunk to an alpha
/// channel, bit depths below 8 to 8 bits; 16-bit samples keep their depth.
pub(crate) fn parse_png(path: &Path, bytes: &[u8]) -> Result<Image, MapError> {
    let bad = |reason: String| image_err(path, reason);
    let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder
        .read_info()
        .map_err(|e| bad(format!("PNG header: {e}")))?;
    let (w, h) = (reader.info().width, reader.info().height);
    if w > MAX_SIDE || h > MAX_SIDE || w as u64 * h as u64 > MAX_PNG_PIXELS {
        return Err(bad(format!(
            "PNG of {w} x {h} pixels is larger than a map image may be \
             ({MAX_PNG_PIXELS} pixels, 65536 on a side)"
        )));
    }
    let (colour, depth) = reader.output_color_type();
    let channels = match colour {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Indexed => return Err(bad("PNG palette was not expanded".into())),
    };
    let mut buf = vec![0u8; reader.output_buffer_size()];
    let frame = reader
        .next_frame(&mut buf)
        .map_err(|e| bad(format!("PNG data: {e}")))?;
    buf.truncate(frame.buffer_size());
    let row_len = w as usize * channels;
    let samples = match depth {
        png::BitDepth::Sixteen => {
            let stride = frame.line_size;
            let mut values = Vec::with_capacity(row_len * h as usize);
            for row in buf.chunks(stride).take(h as usize) {
                values.extend(
                    row[..row_len * 2]
                        .chunks_exact(2)
                        .map(|b| u16::from_be_bytes([b[0], b[1]])),
                );
            }
            Samples::Deep {
                values,
                max: u16::MAX,
            }
        }
        png::BitDepth::Eight => {
            let stride = frame.line_size;
            let mut values = Vec::with_capacity(row_len * h as usize);
            for row in buf.chunks(stride).take(h as usize) {
                values.extend_from_slice(&row[..row_len]);
            }
            Samples::Eight(values)
        }
        d => return Err(bad(format!("PNG bit depth {d:?} was not expanded to 8"))),
    };
    Ok(Image {
        width: w,
        height: h,
        channels,
        samples,
    })
}
