//! Cameras: RGB and depth images of the simulated scene by ray casting (rapier3d's query
//! pipeline over the same colliders the physics uses), saved as PNG; animated GIFs of runs.
//!
//! Pinhole model in OpenCV convention: the camera looks along its +z axis, x to the right, y
//! down; a pixel `(u, v)` (centre of pixel at `u + 0.5`) looks along `((u − cx)/fx, (v − cy)/fy,
//! 1)`. Depth is the distance along the optical axis (m), infinite where nothing is hit.
//! Shading is Lambertian from a fixed light above and in front of the robot plus ambient.

use std::path::Path;

use nalgebra::{IsometryMatrix3, Point3, Rotation3, Translation3, Vector3};
use rapier3d::prelude::Ray;

use crate::Sim;
use crate::convert::vec3;

/// A pinhole camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Focal lengths (px).
    pub fx: f64,
    /// Focal lengths (px).
    pub fy: f64,
    /// Principal point (px).
    pub cx: f64,
    /// Principal point (px).
    pub cy: f64,
    /// `X_WC`: the camera in the world.
    pub pose: IsometryMatrix3<f64>,
}

impl Camera {
    /// A camera at `eye` looking at `target` with `up` roughly up, vertical field of view
    /// `fov_y` (rad).
    pub fn looking_at(
        eye: Point3<f64>,
        target: Point3<f64>,
        up: Vector3<f64>,
        width: u32,
        height: u32,
        fov_y: f64,
    ) -> Self {
        let z = (target - eye).normalize();
        let x = z.cross(&up).normalize();
        let y = z.cross(&x);
        let r = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
        let fy = height as f64 / 2.0 / (fov_y / 2.0).tan();
        Self {
            width,
            height,
            fx: fy,
            fy,
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
            pose: IsometryMatrix3::from_parts(Translation3::from(eye.coords), r),
        }
    }

    /// The default view of the tabletop: from the front right, above the table.
    pub fn tabletop(width: u32, height: u32) -> Self {
        Self::looking_at(
            Point3::new(1.6, -1.0, 1.0),
            Point3::new(0.35, 0.0, 0.25),
            Vector3::z(),
            width,
            height,
            50f64.to_radians(),
        )
    }
}

/// A rendered RGB-D frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Row-major RGB, 3 bytes per pixel.
    pub rgb: Vec<u8>,
    /// Row-major depth along the optical axis (m), `f32::INFINITY` for background.
    pub depth: Vec<f32>,
}

/// Errors writing images.
#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    /// The file could not be written.
    #[error("writing {path}: {reason}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
}

fn io_error(path: &Path, e: impl std::fmt::Display) -> ImageError {
    ImageError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

impl Frame {
    /// The RGB value at pixel `(u, v)`.
    pub fn pixel(&self, u: u32, v: u32) -> [u8; 3] {
        let i = 3 * (v * self.width + u) as usize;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// Saves the RGB image as an 8-bit PNG.
    pub fn save_png(&self, path: &Path) -> Result<(), ImageError> {
        let mut bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut bytes, self.width, self.height);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header().map_err(|e| io_error(path, e))?;
            w.write_image_data(&self.rgb)
                .map_err(|e| io_error(path, e))?;
        }
        astra_fs::write_atomic(path, &bytes).map_err(|e| io_error(path, e))
    }

    /// Saves the depth image as a 16-bit grey PNG in millimetres (0: nothing hit).
    pub fn save_depth_png(&self, path: &Path) -> Result<(), ImageError> {
        let mut bytes = Vec::new();
        let mut enc = png::Encoder::new(&mut bytes, self.width, self.height);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Sixteen);
        let mut w = enc.write_header().map_err(|e| io_error(path, e))?;
        let data: Vec<u8> = self
            .depth
            .iter()
            .flat_map(|d| {
                let mm = if d.is_finite() {
                    (d * 1000.0).round().clamp(0.0, 65535.0) as u16
                } else {
                    0
                };
                mm.to_be_bytes()
            })
            .collect();
        w.write_image_data(&data).map_err(|e| io_error(path, e))?;
        w.finish().map_err(|e| io_error(path, e))?;
        astra_fs::write_atomic(path, &bytes).map_err(|e| io_error(path, e))
    }
}

/// Writes frames as an animated GIF (looping, `delay_cs` hundredths of a second each).
///
/// One palette serves every frame (no colour flicker between frames): the frames' colours
/// exactly when there are at most 256 distinct ones, else 256 by median cut over the distinct
/// colours, each counted once whatever its area (the box with the widest channel range is
/// split at its median until there are 256, each pixel then takes the nearest box mean), so a
/// small object keeps its colour beside the table and the sky (`tests/camera.rs` checks the
/// red cube's pixel). Frames of
/// different sizes, or larger than a GIF can hold (65,535 px), are an error.
pub fn save_gif(frames: &[Frame], delay_cs: u16, path: &Path) -> Result<(), ImageError> {
    let Some(first) = frames.first() else {
        return Err(io_error(path, "no frames"));
    };
    let (Ok(w), Ok(h)) = (u16::try_from(first.width), u16::try_from(first.height)) else {
        return Err(io_error(
            path,
            format!(
                "{} x {} px is larger than a GIF can hold",
                first.width, first.height
            ),
        ));
    };
    let n = usize::from(w) * usize::from(h);
    if let Some((i, f)) = frames
        .iter()
        .enumerate()
        .find(|(_, f)| (f.width, f.height) != (first.width, first.height) || f.rgb.len() != 3 * n)
    {
        return Err(io_error(
            path,
            format!(
                "frame {i} is {} x {} px ({} bytes), frame 0 {w} x {h}",
                f.width,
                f.height,
                f.rgb.len()
            ),
        ));
    }
    // The distinct colours of all frames, in order of first appearance: a bit per 24-bit
    // colour (2 MiB).
    let key = |p: &[u8]| (usize::from(p[0]) << 16) | (usize::from(p[1]) << 8) | usize::from(p[2]);
    let mut seen = vec![0u64; (1 << 24) / 64];
    let mut distinct: Vec<[u8; 3]> = Vec::new();
    for f in frames {
        for p in f.rgb.chunks_exact(3) {
            let k = key(p);
            if seen[k / 64] >> (k % 64) & 1 == 0 {
                seen[k / 64] |= 1 << (k % 64);
                distinct.push([p[0], p[1], p[2]]);
            }
        }
    }
    // Each colour's palette entry, by its 24-bit key (16 MiB: no hashing per pixel).
    let mut index = vec![0u8; 1 << 24];
    let palette: Vec<u8> = if distinct.len() <= 256 {
        for (i, c) in distinct.iter().enumerate() {
            index[key(c)] = i as u8;
        }
        distinct.iter().flatten().copied().collect()
    } else {
        let palette = median_cut(distinct.clone(), 256);
        for c in &distinct {
            index[key(c)] = nearest(&palette, *c);
        }
        palette.iter().flatten().copied().collect()
    };
    let mut bytes = Vec::new();
    {
        let mut enc =
            gif::Encoder::new(&mut bytes, w, h, &palette).map_err(|e| io_error(path, e))?;
        enc.set_repeat(gif::Repeat::Infinite)
            .map_err(|e| io_error(path, e))?;
        for f in frames {
            let pixels: Vec<u8> = f.rgb.chunks_exact(3).map(|p| index[key(p)]).collect();
            let mut frame = gif::Frame::from_indexed_pixels(w, h, pixels, None);
            frame.delay = delay_cs;
            enc.write_frame(&frame).map_err(|e| io_error(path, e))?;
        }
    }
    astra_fs::write_atomic(path, &bytes).map_err(|e| io_error(path, e))
}

/// Median cut: `colors` split into at most `n` boxes, the box whose widest channel range is
/// largest split at the median of that channel each time; the boxes' means.
fn median_cut(colors: Vec<[u8; 3]>, n: usize) -> Vec<[u8; 3]> {
    let range = |b: &[[u8; 3]]| -> (u8, usize) {
        (0..3)
            .map(|c| {
                let (lo, hi) = b.iter().fold((u8::MAX, u8::MIN), |(lo, hi), p| {
                    (lo.min(p[c]), hi.max(p[c]))
                });
                (hi.saturating_sub(lo), c)
            })
            .max()
            .unwrap_or((0, 0))
    };
    let mut boxes: Vec<Vec<[u8; 3]>> = vec![colors];
    while boxes.len() < n {
        let Some((i, (width, channel))) = boxes
            .iter()
            .enumerate()
            .filter(|(_, b)| b.len() > 1)
            .map(|(i, b)| (i, range(b)))
            .max_by_key(|&(_, (w, _))| w)
        else {
            break;
        };
        if width == 0 {
            break;
        }
        let mut b = boxes.swap_remove(i);
        b.sort_unstable_by_key(|p| p[channel]);
        let upper = b.split_off(b.len() / 2);
        boxes.push(b);
        boxes.push(upper);
    }
    boxes
        .iter()
        .filter(|b| !b.is_empty())
        .map(|b| {
            let mut sum = [0u64; 3];
            for p in b {
                for c in 0..3 {
                    sum[c] += u64::from(p[c]);
                }
            }
            let k = b.len() as u64;
            [0, 1, 2].map(|c| ((sum[c] + k / 2) / k) as u8)
        })
        .collect()
}

/// The index of the palette entry nearest to `c` (squared RGB distance).
fn nearest(palette: &[[u8; 3]], c: [u8; 3]) -> u8 {
    let d = |p: &[u8; 3]| -> i32 {
        (0..3)
            .map(|i| (i32::from(p[i]) - i32::from(c[i])).pow(2))
            .sum()
    };
    palette
        .iter()
        .enumerate()
        .min_by_key(|(_, p)| d(p))
        .map_or(0, |(i, _)| i as u8)
}

impl Sim {
    /// Renders an RGB-D frame by casting one ray per pixel through the current colliders.
    /// Rendering changes nothing in the simulation: a frame before the first step casts
    /// through every collider itself, since the broad phase is empty until then and filling
    /// it (collision detection) would take the bodies' pending changes from the first step,
    /// which then leaves every body where it is.
    pub fn render(&self, camera: &Camera) -> Frame {
        let (w, h) = (camera.width, camera.height);
        let mut rgb = vec![0u8; 3 * (w * h) as usize];
        let mut depth = vec![f32::INFINITY; (w * h) as usize];
        let r = camera.pose.rotation;
        let origin = camera.pose.translation.vector;
        let light = Vector3::new(0.4, -0.3, 1.0).normalize();
        let optical = r * Vector3::z();
        let query = self.world.query_pipeline();
        for v in 0..h {
            for u in 0..w {
                let dc = Vector3::new(
                    (u as f64 + 0.5 - camera.cx) / camera.fx,
                    (v as f64 + 0.5 - camera.cy) / camera.fy,
                    1.0,
                )
                .normalize();
                let dw = r * dc;
                let ray = Ray::new(vec3(&origin), vec3(&dw));
                let i = (v * w + u) as usize;
                let hit = if self.steps == 0 {
                    self.world
                        .colliders
                        .iter()
                        .filter(|(_, c)| c.is_enabled())
                        .filter_map(|(handle, c)| {
                            c.shape()
                                .cast_ray_and_get_normal(c.position(), &ray, 20.0, true)
                                .map(|hit| (handle, hit))
                        })
                        .min_by(|a, b| a.1.time_of_impact.total_cmp(&b.1.time_of_impact))
                } else {
                    query.cast_ray_and_get_normal(&ray, 20.0, true)
                };
                let color = match hit {
                    Some((handle, hit)) => {
                        let toi = hit.time_of_impact as f64;
                        depth[i] = (toi * dw.dot(&optical)) as f32;
                        let n = Vector3::new(
                            hit.normal.x as f64,
                            hit.normal.y as f64,
                            hit.normal.z as f64,
                        );
                        let lambert = n.dot(&light).abs();
                        let base = self.colors.get(&handle).copied().unwrap_or([0.7, 0.7, 0.7]);
                        let k = 0.35 + 0.65 * lambert;
                        [base[0] as f64 * k, base[1] as f64 * k, base[2] as f64 * k]
                    }
                    None => {
                        // Sky: lighter towards the top.
                        let t = 0.5 + 0.5 * dw.z;
                        [0.75 + 0.2 * t, 0.82 + 0.15 * t, 0.9 + 0.1 * t]
                    }
                };
                for c in 0..3 {
                    rgb[3 * i + c] = (color[c].clamp(0.0, 1.0) * 255.0).round() as u8;
                }
            }
        }
        Frame {
            width: w,
            height: h,
            rgb,
            depth,
        }
    }
}
