//! Height maps with Golombek-Rapp rocks, the wheel-footprint dilation and
//! bilinear interpolation.
//!
//! # Rock model
//!
//! Golombek & Rapp (1997): the fraction of area covered by rocks of diameter
//! at least `D` is `F_k(D) = k exp(-q(k) D)` with `q(k) = 1.79 + 0.152 / k`
//! and `k` the cumulative fractional area (CFA). Dividing the area density
//! `-dF/dD = k q e^{-qD}` by a rock's area `pi D^2 / 4` gives the number
//! density `dN/dD = k q e^{-qD} / (pi D^2 / 4)` (rocks per m^2 per m of
//! diameter), which [`rock_number_density`] evaluates and [`expected_rocks`]
//! integrates. A map draws `Poisson(area * N[d_min, d_max])` rocks, each with
//! a diameter from that density, a uniform position, a random aspect and
//! yaw, and the shape of a half-ellipsoid cap of height `height_ratio * D`.
//! Overlapping rocks combine by max.

// Index loops are the clearest form of these small dense kernels.
#![allow(clippy::needless_range_loop)]

use rand::RngExt;
use rand_distr::{Distribution, Poisson};
use serde::{Deserialize, Serialize};

use crate::config::TerrainConfig;
use crate::error::{ObksError, Result};

/// `q(k) = 1.79 + 0.152 / k` of Golombek & Rapp.
pub fn gr_q(k: f64) -> f64 {
    1.79 + 0.152 / k
}

/// `F_k(D)`: the area fraction covered by rocks of diameter >= `d`.
pub fn gr_cumulative_area(k: f64, d: f64) -> f64 {
    if k <= 0.0 {
        return 0.0;
    }
    k * (-gr_q(k) * d).exp()
}

/// `dN/dD = k q e^{-qD} / (pi D^2 / 4)`: rocks per m^2 per m of diameter.
pub fn rock_number_density(k: f64, d: f64) -> f64 {
    if k <= 0.0 {
        return 0.0;
    }
    let q = gr_q(k);
    k * q * (-q * d).exp() / (std::f64::consts::PI * d * d / 4.0)
}

/// Expected rocks per m^2 with diameter in `[d1, d2]` (Simpson's rule on the
/// continuous density; `d2` may be large, e.g. 10 m, for "all rocks >= d1").
pub fn expected_rocks(k: f64, d1: f64, d2: f64) -> f64 {
    if k <= 0.0 || d2 <= d1 {
        return 0.0;
    }
    // The density falls like 1/D^2 e^{-qD}: integrate in log D for accuracy.
    let n = 2000;
    let (a, b) = (d1.ln(), d2.ln());
    let h = (b - a) / n as f64;
    let f = |t: f64| {
        let d = t.exp();
        rock_number_density(k, d) * d
    };
    let mut s = f(a) + f(b);
    for i in 1..n {
        let w = if i % 2 == 1 { 4.0 } else { 2.0 };
        s += w * f(a + i as f64 * h);
    }
    s * h / 3.0
}

/// A regular grid of heights. Cell `(ix, iy)` sits at
/// `(ix * resolution, iy * resolution)`; the map covers
/// `[0, (nx-1) res] x [0, (ny-1) res]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeightMap {
    nx: usize,
    ny: usize,
    resolution: f64,
    data: Vec<f64>,
}

impl HeightMap {
    /// A map from row-major data (`data[iy * nx + ix]`); every value must be
    /// finite.
    pub fn new(nx: usize, ny: usize, resolution: f64, data: Vec<f64>) -> Result<Self> {
        caaps_core::config::positive("terrain.resolution", resolution)?;
        if nx < 2 || ny < 2 || data.len() != nx * ny {
            return Err(ObksError::HeightMapShape {
                nx,
                ny,
                len: data.len(),
            });
        }
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(ObksError::NonFiniteHeight {
                ix: i % nx,
                iy: i / nx,
                value: data[i],
            });
        }
        Ok(Self {
            nx,
            ny,
            resolution,
            data,
        })
    }

    /// A flat map at height `h`.
    pub fn flat(nx: usize, ny: usize, resolution: f64, h: f64) -> Result<Self> {
        Self::new(nx, ny, resolution, vec![h; nx * ny])
    }

    /// A map whose height at `(x, y)` is `f(x, y)`.
    pub fn from_fn(
        nx: usize,
        ny: usize,
        resolution: f64,
        f: impl Fn(f64, f64) -> f64,
    ) -> Result<Self> {
        let mut data = Vec::with_capacity(nx * ny);
        for iy in 0..ny {
            for ix in 0..nx {
                data.push(f(ix as f64 * resolution, iy as f64 * resolution));
            }
        }
        Self::new(nx, ny, resolution, data)
    }

    /// Columns.
    pub fn nx(&self) -> usize {
        self.nx
    }
    /// Rows.
    pub fn ny(&self) -> usize {
        self.ny
    }
    /// Grid spacing (m).
    pub fn resolution(&self) -> f64 {
        self.resolution
    }
    /// Row-major heights.
    pub fn data(&self) -> &[f64] {
        &self.data
    }
    /// Width along x (m).
    pub fn width(&self) -> f64 {
        (self.nx - 1) as f64 * self.resolution
    }
    /// Height along y (m).
    pub fn height(&self) -> f64 {
        (self.ny - 1) as f64 * self.resolution
    }

    /// Height of cell `(ix, iy)` (panics when out of range).
    #[inline]
    pub fn get(&self, ix: usize, iy: usize) -> f64 {
        self.data[iy * self.nx + ix]
    }

    fn off_map(&self, x: f64, y: f64) -> ObksError {
        ObksError::OffMap {
            x,
            y,
            x0: 0.0,
            x1: self.width(),
            y0: 0.0,
            y1: self.height(),
        }
    }

    /// Whether `(x, y)` lies on the map.
    #[inline]
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= 0.0 && y >= 0.0 && x <= self.width() && y <= self.height()
    }

    #[inline]
    fn cell(&self, x: f64, y: f64) -> Result<(usize, usize, f64, f64)> {
        if !self.contains(x, y) {
            return Err(self.off_map(x, y));
        }
        let fx = x / self.resolution;
        let fy = y / self.resolution;
        let ix = (fx.floor() as usize).min(self.nx - 2);
        let iy = (fy.floor() as usize).min(self.ny - 2);
        Ok((ix, iy, fx - ix as f64, fy - iy as f64))
    }

    /// Bilinear interpolation at `(x, y)`.
    #[inline]
    pub fn interpolate(&self, x: f64, y: f64) -> Result<f64> {
        let (ix, iy, tx, ty) = self.cell(x, y)?;
        let i = iy * self.nx + ix;
        let (h00, h10) = (self.data[i], self.data[i + 1]);
        let (h01, h11) = (self.data[i + self.nx], self.data[i + self.nx + 1]);
        let a = h00 + tx * (h10 - h00);
        let b = h01 + tx * (h11 - h01);
        Ok(a + ty * (b - a))
    }

    /// Bilinear interpolation and its gradient `(h, dh/dx, dh/dy)`.
    #[inline]
    pub fn interpolate_grad(&self, x: f64, y: f64) -> Result<(f64, f64, f64)> {
        let (ix, iy, tx, ty) = self.cell(x, y)?;
        let i = iy * self.nx + ix;
        let (h00, h10) = (self.data[i], self.data[i + 1]);
        let (h01, h11) = (self.data[i + self.nx], self.data[i + self.nx + 1]);
        let a = h00 + tx * (h10 - h00);
        let b = h01 + tx * (h11 - h01);
        let h = a + ty * (b - a);
        let inv = 1.0 / self.resolution;
        let dx = ((h10 - h00) + ty * ((h11 - h01) - (h10 - h00))) * inv;
        let dy = (b - a) * inv;
        Ok((h, dx, dy))
    }

    /// `(min, max)` of the cells within `radius` of `(x, y)` (at least the
    /// nearest cell).
    pub fn disk_range(&self, x: f64, y: f64, radius: f64) -> Result<(f64, f64)> {
        if !self.contains(x, y) {
            return Err(self.off_map(x, y));
        }
        let r = self.resolution;
        let i0 = ((x - radius) / r - 1e-9).ceil().max(0.0) as usize;
        let i1 = (((x + radius) / r + 1e-9).floor() as usize).min(self.nx - 1);
        let j0 = ((y - radius) / r - 1e-9).ceil().max(0.0) as usize;
        let j1 = (((y + radius) / r + 1e-9).floor() as usize).min(self.ny - 1);
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let r2 = radius * radius * (1.0 + 1e-9);
        for j in j0..=j1 {
            let dy = j as f64 * r - y;
            for i in i0..=i1 {
                let dx = i as f64 * r - x;
                if dx * dx + dy * dy <= r2 {
                    let h = self.get(i, j);
                    lo = lo.min(h);
                    hi = hi.max(h);
                }
            }
        }
        if lo > hi {
            let h = self.get(
                ((x / r).round() as usize).min(self.nx - 1),
                ((y / r).round() as usize).min(self.ny - 1),
            );
            return Ok((h, h));
        }
        Ok((lo, hi))
    }

    /// Max over a disc of radius `radius`: the height a wheel of that contact
    /// patch rests on.
    pub fn dilate_disk(&self, radius: f64) -> HeightMap {
        // The small epsilon keeps a radius that is an exact multiple of the
        // resolution from losing its last cell to rounding.
        let rc = (radius / self.resolution + 1e-9).floor() as isize;
        let r2 = (radius / self.resolution + 1e-9).powi(2);
        // Per row offset, the half-width of the disc: max over a disc is the
        // max over its rows of 1-D window maxima.
        let mut out = self.data.clone();
        if rc <= 0 {
            return self.clone();
        }
        let (nx, ny) = (self.nx as isize, self.ny as isize);
        for dj in -rc..=rc {
            let w = ((r2 - (dj * dj) as f64).max(0.0)).sqrt().floor() as usize;
            let row_max = self.row_window(w, false);
            for iy in 0..ny {
                let sy = iy + dj;
                if sy < 0 || sy >= ny {
                    continue;
                }
                let (dst, src) = ((iy * nx) as usize, (sy * nx) as usize);
                for ix in 0..self.nx {
                    let v = row_max[src + ix];
                    if v > out[dst + ix] {
                        out[dst + ix] = v;
                    }
                }
            }
        }
        HeightMap {
            nx: self.nx,
            ny: self.ny,
            resolution: self.resolution,
            data: out,
        }
    }

    /// 1-D max (or min) over `[ix - w, ix + w]` along each row.
    fn row_window(&self, w: usize, min: bool) -> Vec<f64> {
        let mut out = vec![0.0; self.data.len()];
        let mut scratch = Vec::new();
        for (row, dst) in self
            .data
            .chunks_exact(self.nx)
            .zip(out.chunks_exact_mut(self.nx))
        {
            sliding(row, dst, w, min, &mut scratch);
        }
        out
    }

    /// Max (or min) over the square `[ix - w, ix + w] x [iy - w, iy + w]`,
    /// clipped at the edges.
    pub fn square_filter(&self, w: usize, min: bool) -> HeightMap {
        HeightMap {
            nx: self.nx,
            ny: self.ny,
            resolution: self.resolution,
            data: self.square_filter_strided(w, min, 1),
        }
    }

    /// [`square_filter`](Self::square_filter) at the cells whose indices
    /// are both multiples of `stride` (> 0), row-major over that coarse
    /// grid of `(nx - 1) / stride + 1` by `(ny - 1) / stride + 1` points:
    /// the vertical pass runs on those columns only.
    pub fn square_filter_strided(&self, w: usize, min: bool, stride: usize) -> Vec<f64> {
        assert!(stride > 0, "stride must be positive");
        let rows = self.row_window(w, min);
        let (nx, ny) = (self.nx, self.ny);
        let (bnx, bny) = ((nx - 1) / stride + 1, (ny - 1) / stride + 1);
        let mut out = vec![0.0; bnx * bny];
        // Columns are gathered eight at a time, so that each row's read
        // brings one cache line, not one per column.
        const LANES: usize = 8;
        let mut cols = vec![0.0; LANES * ny];
        let mut dst = vec![0.0; ny];
        let mut scratch = Vec::new();
        let coarse: Vec<usize> = (0..bnx).collect();
        for group in coarse.chunks(LANES) {
            for iy in 0..ny {
                let row = &rows[iy * nx..(iy + 1) * nx];
                for (l, &bx) in group.iter().enumerate() {
                    cols[l * ny + iy] = row[bx * stride];
                }
            }
            for (l, &bx) in group.iter().enumerate() {
                sliding(&cols[l * ny..(l + 1) * ny], &mut dst, w, min, &mut scratch);
                for by in 0..bny {
                    out[by * bnx + bx] = dst[by * stride];
                }
            }
        }
        out
    }

    /// Value of the cell nearest `(x, y)`, clamped to the map.
    #[inline]
    pub fn nearest(&self, x: f64, y: f64) -> f64 {
        let ix = ((x / self.resolution).round().max(0.0) as usize).min(self.nx - 1);
        let iy = ((y / self.resolution).round().max(0.0) as usize).min(self.ny - 1);
        self.get(ix, iy)
    }

    /// Smallest and largest height.
    pub fn range(&self) -> (f64, f64) {
        self.data
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            })
    }
}

/// Sliding-window max (or min) of half-width `w` along `src`, clipped at
/// the ends, into `dst`; `scratch` is reused between calls. Van Herk and
/// Gil-Werman's scheme: the array, padded by `w` on each side, is cut into
/// blocks of the window's length; a running max from each block's start and
/// one from its end give any window as the larger of two values, three
/// comparisons an element whatever `w`.
fn sliding(src: &[f64], dst: &mut [f64], w: usize, min: bool, scratch: &mut Vec<f64>) {
    // Plain comparisons (one instruction each), not `f64::max`'s NaN
    // handling: heights are finite (`HeightMap::new` checks).
    if min {
        let op = |a: f64, b: f64| if b < a { b } else { a };
        slide_with(src, dst, w, f64::INFINITY, op, scratch);
    } else {
        let op = |a: f64, b: f64| if b > a { b } else { a };
        slide_with(src, dst, w, f64::NEG_INFINITY, op, scratch);
    }
}

#[inline(always)]
fn slide_with(
    src: &[f64],
    dst: &mut [f64],
    w: usize,
    pad: f64,
    op: impl Fn(f64, f64) -> f64 + Copy,
    scratch: &mut Vec<f64>,
) {
    let n = src.len();
    debug_assert_eq!(dst.len(), n);
    if n == 0 {
        return;
    }
    // A window wider than the array covers all of it wherever it sits.
    let w = w.min(n - 1);
    if w == 0 {
        dst.copy_from_slice(src);
        return;
    }
    let k = 2 * w + 1;
    let len = (n + 2 * w).div_ceil(k) * k;
    // Every element of the three buffers is written below: no clearing.
    scratch.resize(3 * len, pad);
    let (ext, rest) = scratch[..3 * len].split_at_mut(len);
    let (g, h) = rest.split_at_mut(len);
    ext[..w].fill(pad);
    ext[w..w + n].copy_from_slice(src);
    ext[w + n..].fill(pad);
    for ((e, g), h) in ext
        .chunks_exact(k)
        .zip(g.chunks_exact_mut(k))
        .zip(h.chunks_exact_mut(k))
    {
        let mut acc = pad;
        for (&v, g) in e.iter().zip(g.iter_mut()) {
            acc = op(acc, v);
            *g = acc;
        }
        let mut acc = pad;
        for (&v, h) in e.iter().zip(h.iter_mut()).rev() {
            acc = op(acc, v);
            *h = acc;
        }
    }
    // The window of dst[i] is ext[i ..= i + 2w].
    for ((d, &a), &b) in dst.iter_mut().zip(&h[..n]).zip(&g[k - 1..k - 1 + n]) {
        *d = op(a, b);
    }
}

/// One rock: a half-ellipsoid cap.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rock {
    /// Centre x (m).
    pub x: f64,
    /// Centre y (m).
    pub y: f64,
    /// Nominal diameter `D` (m): the footprint has area `pi D^2 / 4`.
    pub diameter: f64,
    /// Height above the base terrain (m).
    pub height: f64,
    /// Footprint semi-axis along the rock's own x (m).
    pub semi_a: f64,
    /// Footprint semi-axis along the rock's own y (m).
    pub semi_b: f64,
    /// Yaw of the rock's x axis (rad).
    pub yaw: f64,
}

/// A terrain: the raw height map, the contact map (raw dilated by the wheel
/// contact patch) and the rocks that made it.
#[derive(Clone, Debug)]
pub struct Terrain {
    raw: HeightMap,
    contact: HeightMap,
    patch_radius: f64,
    rocks: Vec<Rock>,
    cfa: f64,
}

impl Terrain {
    /// A terrain from an existing raw map (e.g. a test block or a DEM).
    pub fn from_height_map(raw: HeightMap, patch_radius: f64) -> Result<Self> {
        caaps_core::config::non_negative("rover.contact_patch_radius", patch_radius)?;
        let contact = raw.dilate_disk(patch_radius);
        Ok(Self {
            raw,
            contact,
            patch_radius,
            rocks: Vec::new(),
            cfa: 0.0,
        })
    }

    /// A random Golombek-Rapp rock field, seeded.
    pub fn generate(cfg: &TerrainConfig, patch_radius: f64, seed: u64) -> Result<Self> {
        cfg.validate()?;
        let mut rng = caaps_core::rng::rng(seed);
        let res = cfg.resolution;
        let nx = (cfg.size_x / res).round() as usize + 1;
        let ny = (cfg.size_y / res).round() as usize + 1;
        let (sx, sy) = ((nx - 1) as f64 * res, (ny - 1) as f64 * res);
        let tan = cfg.slope_deg.to_radians().tan();
        let (dc, ds) = (
            cfg.slope_dir_deg.to_radians().cos(),
            cfg.slope_dir_deg.to_radians().sin(),
        );
        let (cx, cy) = (sx / 2.0, sy / 2.0);
        let base = |x: f64, y: f64| -tan * ((x - cx) * dc + (y - cy) * ds);
        let mut data = Vec::with_capacity(nx * ny);
        for iy in 0..ny {
            for ix in 0..nx {
                data.push(base(ix as f64 * res, iy as f64 * res));
            }
        }
        let rocks = sample_rocks(cfg, sx, sy, &mut rng);
        for rock in &rocks {
            let reach = rock.semi_a.max(rock.semi_b);
            let i0 = ((rock.x - reach) / res).ceil().max(0.0) as usize;
            let j0 = ((rock.y - reach) / res).ceil().max(0.0) as usize;
            let i1 = ((rock.x + reach) / res).floor().min((nx - 1) as f64);
            let j1 = ((rock.y + reach) / res).floor().min((ny - 1) as f64);
            if i1 < 0.0 || j1 < 0.0 {
                continue;
            }
            let (c, s) = (rock.yaw.cos(), rock.yaw.sin());
            for j in j0..=j1 as usize {
                for i in i0..=i1 as usize {
                    let (dx, dy) = (i as f64 * res - rock.x, j as f64 * res - rock.y);
                    let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
                    let e = (u / rock.semi_a).powi(2) + (v / rock.semi_b).powi(2);
                    if e < 1.0 {
                        let h =
                            base(i as f64 * res, j as f64 * res) + rock.height * (1.0 - e).sqrt();
                        let cell = &mut data[j * nx + i];
                        if h > *cell {
                            *cell = h;
                        }
                    }
                }
            }
        }
        let raw = HeightMap::new(nx, ny, res, data)?;
        let mut t = Self::from_height_map(raw, patch_radius)?;
        t.rocks = rocks;
        t.cfa = cfg.cfa;
        Ok(t)
    }

    /// Level the raw cells inside `[x0, x1] x [y0, y1]` to their lowest
    /// height (removes rocks there) and rebuild the contact map.
    pub fn level_box(&mut self, x0: f64, x1: f64, y0: f64, y1: f64) {
        let res = self.raw.resolution;
        let nx = self.raw.nx;
        let cells: Vec<usize> = (0..self.raw.data.len())
            .filter(|&i| {
                let (x, y) = ((i % nx) as f64 * res, (i / nx) as f64 * res);
                x >= x0 && x <= x1 && y >= y0 && y <= y1
            })
            .collect();
        let lo = cells
            .iter()
            .map(|&i| self.raw.data[i])
            .fold(f64::INFINITY, f64::min);
        for &i in &cells {
            self.raw.data[i] = lo;
        }
        self.contact = self.raw.dilate_disk(self.patch_radius);
    }

    /// The raw height map.
    pub fn raw(&self) -> &HeightMap {
        &self.raw
    }
    /// The contact map: raw max-dilated over the wheel contact patch.
    pub fn contact(&self) -> &HeightMap {
        &self.contact
    }
    /// Contact-patch radius the contact map was built with (m).
    pub fn patch_radius(&self) -> f64 {
        self.patch_radius
    }
    /// The rocks (empty for a terrain built from a height map).
    pub fn rocks(&self) -> &[Rock] {
        &self.rocks
    }
    /// The CFA the terrain was generated with (0 for a given height map).
    pub fn cfa(&self) -> f64 {
        self.cfa
    }
}

/// Draw the rock list of a map of `sx x sy` m.
fn sample_rocks(cfg: &TerrainConfig, sx: f64, sy: f64, rng: &mut caaps_core::Rng) -> Vec<Rock> {
    let k = cfg.cfa;
    if k <= 0.0 {
        return Vec::new();
    }
    let area = sx * sy;
    let lambda = area * expected_rocks(k, cfg.d_min, cfg.d_max);
    let count = if lambda > 0.0 {
        Poisson::new(lambda).map(|p| p.sample(rng)).unwrap_or(0.0) as usize
    } else {
        0
    };
    // Inverse-CDF table of the diameter density on a log grid.
    let m = 1024;
    let (a, b) = (cfg.d_min.ln(), cfg.d_max.ln());
    let ds: Vec<f64> = (0..=m)
        .map(|i| (a + (b - a) * i as f64 / m as f64).exp())
        .collect();
    let mut cdf = vec![0.0; m + 1];
    for i in 1..=m {
        let (d0, d1) = (ds[i - 1], ds[i]);
        let f0 = rock_number_density(k, d0);
        let f1 = rock_number_density(k, d1);
        cdf[i] = cdf[i - 1] + 0.5 * (f0 + f1) * (d1 - d0);
    }
    let total = cdf[m];
    let mut rocks = Vec::with_capacity(count);
    for _ in 0..count {
        let t = rng.random::<f64>() * total;
        let i = cdf.partition_point(|&c| c < t).clamp(1, m);
        let w = (t - cdf[i - 1]) / (cdf[i] - cdf[i - 1]).max(f64::MIN_POSITIVE);
        let d = ds[i - 1] + w * (ds[i] - ds[i - 1]);
        let aspect: f64 = 1.0 + rng.random::<f64>() * (cfg.aspect_max - 1.0);
        let r = d / 2.0;
        rocks.push(Rock {
            x: rng.random::<f64>() * sx,
            y: rng.random::<f64>() * sy,
            diameter: d,
            height: cfg.height_ratio * d,
            semi_a: r * aspect.sqrt(),
            semi_b: r / aspect.sqrt(),
            yaw: rng.random::<f64>() * std::f64::consts::PI,
        });
    }
    rocks
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sanity_figures_of_rover_md() {
        // Per 100 m^2: 10 % CFA ~ 21 rocks >= 0.3 m, 5 >= 0.5 m;
        // 20 % ~ 46 and 13.
        let n = |k: f64, d: f64| 100.0 * expected_rocks(k, d, 20.0);
        let close = |a: f64, b: f64| (a - b).abs() / b < 0.2;
        assert!(close(n(0.10, 0.3), 21.0), "{}", n(0.10, 0.3));
        assert!(close(n(0.10, 0.5), 5.0), "{}", n(0.10, 0.5));
        assert!(close(n(0.20, 0.3), 46.0), "{}", n(0.20, 0.3));
        assert!(close(n(0.20, 0.5), 13.0), "{}", n(0.20, 0.5));
        assert!(n(0.01, 0.3) < 1.0);
    }

    #[test]
    fn rock_counts_match_model_per_size_class() {
        for (k, seed) in [(0.07, 3u64), (0.2, 4)] {
            let cfg = TerrainConfig {
                cfa: k,
                size_x: 30.0,
                size_y: 30.0,
                resolution: 0.1,
                ..TerrainConfig::default()
            };
            let t = Terrain::generate(&cfg, 0.0, seed).unwrap();
            let area = 30.0 * 30.0;
            let edges = [0.1, 0.2, 0.3, 0.5, 0.8, 2.0];
            for w in edges.windows(2) {
                let got = t
                    .rocks()
                    .iter()
                    .filter(|r| r.diameter >= w[0] && r.diameter < w[1])
                    .count() as f64;
                let want = area * expected_rocks(k, w[0], w[1]);
                // Poisson: 4 sigma, plus one rock of slack for tiny classes.
                assert!(
                    (got - want).abs() <= 4.0 * want.sqrt() + 1.0,
                    "k={k} [{}, {}): got {got}, want {want:.1}",
                    w[0],
                    w[1]
                );
            }
        }
    }

    #[test]
    fn bilinear_is_exact_on_planes_and_errors_off_map() {
        let m = HeightMap::from_fn(11, 11, 0.1, |x, y| 0.3 * x - 0.2 * y + 1.0).unwrap();
        let (h, gx, gy) = m.interpolate_grad(0.537, 0.281).unwrap();
        assert!((h - (0.3 * 0.537 - 0.2 * 0.281 + 1.0)).abs() < 1e-12);
        assert!((gx - 0.3).abs() < 1e-12 && (gy + 0.2).abs() < 1e-12);
        assert!(matches!(
            m.interpolate(1.01, 0.5),
            Err(ObksError::OffMap { .. })
        ));
        assert!(matches!(
            m.interpolate(-0.01, 0.5),
            Err(ObksError::OffMap { .. })
        ));
        assert!(m.interpolate(1.0, 1.0).is_ok());
    }

    #[test]
    fn nan_heights_are_rejected() {
        let mut d = vec![0.0; 16];
        d[6] = f64::NAN;
        let e = HeightMap::new(4, 4, 0.1, d).unwrap_err();
        assert!(matches!(e, ObksError::NonFiniteHeight { ix: 2, iy: 1, .. }));
    }

    proptest::proptest! {
        /// The block scheme gives every clipped window's max and min, for
        /// any length and any half-width (wider than the array included).
        #[test]
        fn sliding_windows_match_brute_force(
            src in proptest::collection::vec(-5.0f64..5.0, 1..60),
            w in 0usize..70,
        ) {
            let n = src.len();
            let (mut hi, mut lo, mut scratch) = (vec![0.0; n], vec![0.0; n], Vec::new());
            sliding(&src, &mut hi, w, false, &mut scratch);
            sliding(&src, &mut lo, w, true, &mut scratch);
            for i in 0..n {
                let win = &src[i.saturating_sub(w)..=(i + w).min(n - 1)];
                proptest::prop_assert_eq!(hi[i], win.iter().copied().fold(f64::NEG_INFINITY, f64::max));
                proptest::prop_assert_eq!(lo[i], win.iter().copied().fold(f64::INFINITY, f64::min));
            }
        }
    }

    #[test]
    fn dilation_and_square_filters_agree_with_brute_force() {
        let cfg = TerrainConfig {
            cfa: 0.15,
            size_x: 4.0,
            size_y: 3.0,
            ..TerrainConfig::default()
        };
        let t = Terrain::generate(&cfg, 0.2, 9).unwrap();
        let raw = t.raw();
        let (nx, ny) = (raw.nx(), raw.ny());
        let sq = raw.square_filter(3, false);
        let sqmin = raw.square_filter(3, true);
        for iy in (0..ny).step_by(7) {
            for ix in (0..nx).step_by(5) {
                let (x, y) = (ix as f64 * 0.05, iy as f64 * 0.05);
                let (_, hi) = raw.disk_range(x, y, 0.2 + 1e-9).unwrap();
                assert!((t.contact().get(ix, iy) - hi).abs() < 1e-12);
                let (mut a, mut b) = (f64::INFINITY, f64::NEG_INFINITY);
                for j in iy.saturating_sub(3)..=(iy + 3).min(ny - 1) {
                    for i in ix.saturating_sub(3)..=(ix + 3).min(nx - 1) {
                        a = a.min(raw.get(i, j));
                        b = b.max(raw.get(i, j));
                    }
                }
                assert_eq!(sq.get(ix, iy), b);
                assert_eq!(sqmin.get(ix, iy), a);
            }
        }
        // The strided filter is the full one at the coarse grid's points.
        for stride in [1, 3, 4] {
            let coarse = raw.square_filter_strided(3, false, stride);
            let bnx = (nx - 1) / stride + 1;
            assert_eq!(coarse.len(), bnx * ((ny - 1) / stride + 1));
            for (k, &v) in coarse.iter().enumerate() {
                assert_eq!(v, sq.get((k % bnx) * stride, (k / bnx) * stride));
            }
        }
    }
}
