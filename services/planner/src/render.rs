//! PNG picture of a plan: the map, the configuration space, the potential and the path.
//!
//! Obstacles are black, the dilation zone dark grey, unknown cells mid grey, cells the goal
//! cannot reach light grey; reachable cells are coloured by ln ψ (blue near the goal, towards
//! red far away) with an iso-line every nat, so the field's shape is visible even hundreds of
//! nats down. The path is drawn in white over a black outline, the start green, the goal blue.

use crate::cspace::ConfigSpace;
use crate::harmonic::Potential;
use shared_types::map::GridMap;
use std::path::Path;

/// Writing the PNG failed.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {reason}")]
pub struct RenderError {
    /// The output file.
    pub path: String,
    /// What went wrong.
    pub reason: String,
}

/// Draws `map`, `cs`, `potential` (if any) and `path` into an RGB PNG at `out`, `scale`
/// pixels per cell. Row 0 of the image is the top of the map.
pub fn write_png(
    out: &Path,
    map: &GridMap,
    cs: &ConfigSpace,
    potential: Option<&Potential>,
    path: &[[f64; 2]],
    scale: u32,
) -> Result<(), RenderError> {
    let err = |reason: String| RenderError {
        path: out.display().to_string(),
        reason,
    };
    let s = scale.max(1) as usize;
    let (w, h) = (map.width as usize, map.height as usize);
    let (iw, ih) = (w * s, h * s);
    let mut img = vec![0u8; iw * ih * 3];
    let lowest = potential
        .map(|p| {
            p.log_psi
                .iter()
                .copied()
                .filter(|u| u.is_finite())
                .fold(0.0, f64::min)
        })
        .unwrap_or(0.0)
        .min(-1e-9);
    for j in 0..h {
        for i in 0..w {
            let k = j * w + i;
            let v = map.cells[k];
            let rgb = if cs.obstacle[k] != 0 || GridMap::is_occupied_value(v) {
                [0, 0, 0]
            } else if !GridMap::is_free_value(v) && cs.grid.cells[k] != 0 {
                [128, 128, 128]
            } else if cs.grid.cells[k] != 0 {
                [70, 70, 70]
            } else {
                match potential.map(|p| p.log_psi[k]) {
                    Some(u) if u.is_finite() => {
                        let t = (u / lowest).clamp(0.0, 1.0).sqrt();
                        let iso = (u.fract().abs() < 0.06) as u8;
                        let base = [
                            (60.0 + 195.0 * t) as u8,
                            (120.0 + 80.0 * (1.0 - (2.0 * t - 1.0).abs())) as u8,
                            (255.0 - 195.0 * t) as u8,
                        ];
                        if iso == 1 {
                            base.map(|c| c / 2)
                        } else {
                            base
                        }
                    }
                    Some(_) => [200, 200, 200],
                    None => [235, 235, 235],
                }
            };
            for dy in 0..s {
                let row = (h - 1 - j) * s + dy;
                for dx in 0..s {
                    let p = (row * iw + i * s + dx) * 3;
                    img[p..p + 3].copy_from_slice(&rgb);
                }
            }
        }
    }
    let mut dot = |x: f64, y: f64, r: i64, rgb: [u8; 3]| {
        let px = ((x - map.origin_x) / map.resolution * s as f64) as i64;
        let py = ih as i64 - 1 - ((y - map.origin_y) / map.resolution * s as f64) as i64;
        for dy in -r..=r {
            for dx in -r..=r {
                let (qx, qy) = (px + dx, py + dy);
                if qx >= 0 && qy >= 0 && (qx as usize) < iw && (qy as usize) < ih {
                    let p = (qy as usize * iw + qx as usize) * 3;
                    img[p..p + 3].copy_from_slice(&rgb);
                }
            }
        }
    };
    let r = (s as i64 / 2).max(1);
    for (layer, colour) in [(r, [0u8, 0, 0]), ((r - 1).max(0), [255u8, 255, 255])] {
        for wnd in path.windows(2) {
            let (a, b) = (wnd[0], wnd[1]);
            let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
            let n = (len / map.resolution * s as f64 * 2.0).ceil().max(1.0) as usize;
            for t in 0..=n {
                let f = t as f64 / n as f64;
                dot(
                    a[0] + f * (b[0] - a[0]),
                    a[1] + f * (b[1] - a[1]),
                    layer,
                    colour,
                );
            }
        }
    }
    if let (Some(first), Some(last)) = (path.first(), path.last()) {
        dot(first[0], first[1], 3 * r, [0, 200, 0]);
        dot(last[0], last[1], 3 * r, [0, 60, 255]);
    }
    let file = std::fs::File::create(out).map_err(|e| err(e.to_string()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), iw as u32, ih as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(|e| err(e.to_string()))?;
    writer
        .write_image_data(&img)
        .map_err(|e| err(e.to_string()))?;
    writer.finish().map_err(|e| err(e.to_string()))
}
