//! ACE: Approximate Clearance Evaluation (after Otsu et al., arXiv
//! 1808.00031): non-iterative, conservative bounds on the settled state.
//!
//! # The bounds
//!
//! 1. **Wheel boxes.** The wheel centres of any state in the envelope (by
//!    default the safety limits: tilt, differential, bogie) lie within a
//!    horizontal distance `margin` of their nominal positions; `margin` is
//!    computed once by sampling the envelope. Per map, square min/max
//!    filters of the contact map with that half-width give, for any query,
//!    an interval `[z_min, z_max]` that contains every height a wheel can
//!    rest on. The wheel-drop bound is the largest height range of one
//!    contact patch anywhere in the box (a range filter of the raw map,
//!    then a max filter; `ace.wheel_drop = "box"` takes the range over the
//!    whole box instead, which also counts a rock beside the patch).
//! 2. **Side chains.** Along one side the bogie (rear, middle wheel, bogie
//!    pivot) and the rocker (bogie pivot, front wheel, rocker pivot) are
//!    rigid links. In the plane of the side a link with nominal offset
//!    `d = (L cos phi, L sin phi)` from point `a` to point `b` and world
//!    inclination `kappa` obeys `z_b - z_a = L sin(phi - kappa)`, so
//!    `kappa = phi - asin((z_b - z_a) / L)` and a third point `c` sits at
//!    `z_c = z_a - sin(kappa) c_x + cos(kappa) c_z`. Each is monotonic in
//!    the heights within the limits, so the bound of each quantity is its
//!    value at one known corner of the height box. Roll couples the side
//!    plane to the lateral offsets of the wheels: that is covered exactly by
//!    widening each wheel's interval by `sin(roll_max) |y_i - y_ref| +
//!    (1 - cos(roll_max)) |z_i|`, and `roll_max` is tightened by a few passes
//!    (each pass's bound holds for every state the previous pass admitted).
//! 3. **Body.** Rocker inclinations are `pitch +- delta`, bogie inclinations
//!    `pitch +- delta + bogie`; the rocker pivots' height difference is
//!    `2 y_ref cos(pitch) sin(roll)`; the body height follows. The lowest
//!    belly point comes from interval arithmetic over those bounds; the
//!    highest terrain under the belly from a max filter read at discs that
//!    cover the belly for every attitude in the envelope.
//!
//! Unsafe if any bound crosses a safety limit, or if a link cannot close
//! (`|z_b - z_a| > L` over the whole box). ACE is conservative: whenever it
//! says safe, the OBKS settled pose is safe too (a property test checks it
//! over random terrains).

use serde::{Deserialize, Serialize};

use crate::config::{AceConfig, AceEnvelope, RoverConfig, SafetyLimits, SolverBounds};
use crate::error::{ObksError, Result};
use crate::rover::{PlanarPose, Rover, SafetyQuantities, UnsafeReason, Verdict};
use crate::terrain::Terrain;

/// One rigid planar link: `a` -> `b` measured, `c` derived.
#[derive(Clone, Copy, Debug)]
struct Link {
    len: f64,
    phi: f64,
    sin_phi: f64,
    cos_phi: f64,
    c: [f64; 2],
}

impl Link {
    fn new(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> Self {
        let d = [b[0] - a[0], b[2] - a[2]];
        let phi = d[1].atan2(d[0]);
        Self {
            len: d[0].hypot(d[1]),
            phi,
            sin_phi: phi.sin(),
            cos_phi: phi.cos(),
            c: [c[0] - a[0], c[2] - a[2]],
        }
    }

    /// Inclination from the two measured heights (argument clamped: only
    /// closable combinations exist, so the clamp keeps the bound sound).
    #[inline]
    fn kappa(&self, za: f64, zb: f64) -> f64 {
        self.phi - ((zb - za) / self.len).clamp(-1.0, 1.0).asin()
    }

    /// `cos(kappa(za, zb))` without a trigonometric call.
    #[inline]
    fn cos_of(&self, za: f64, zb: f64) -> f64 {
        let t = ((zb - za) / self.len).clamp(-1.0, 1.0);
        self.cos_phi * (1.0 - t * t).sqrt() + self.sin_phi * t
    }

    /// [`Link::third`] at `kappa(za, zb)` without any trigonometric call:
    /// with `sin a = t = (zb - za) / L` and `kappa = phi - a`,
    /// `sin kappa = sin phi cos a - cos phi t`, `cos kappa = cos phi cos a + sin phi t`.
    #[inline]
    fn third_of(&self, za: f64, zb: f64) -> f64 {
        let t = ((zb - za) / self.len).clamp(-1.0, 1.0);
        let ca = (1.0 - t * t).sqrt();
        let (s, c) = (
            self.sin_phi * ca - self.cos_phi * t,
            self.cos_phi * ca + self.sin_phi * t,
        );
        za - s * self.c[0] + c * self.c[1]
    }

    fn infeasible(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        b[0] - a[1] > self.len || a[0] - b[1] > self.len
    }
}

/// A closed interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

impl Interval {
    fn new(lo: f64, hi: f64) -> Self {
        Self { lo, hi }
    }
    fn abs_max(&self) -> f64 {
        self.lo.abs().max(self.hi.abs())
    }
    fn add(self, o: Self) -> Self {
        Self::new(self.lo + o.lo, self.hi + o.hi)
    }
    fn mul(self, o: Self) -> Self {
        let p = [
            self.lo * o.lo,
            self.lo * o.hi,
            self.hi * o.lo,
            self.hi * o.hi,
        ];
        Self::new(
            p.iter().copied().fold(f64::INFINITY, f64::min),
            p.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        )
    }
    fn scale(self, k: f64) -> Self {
        if k >= 0.0 {
            Self::new(self.lo * k, self.hi * k)
        } else {
            Self::new(self.hi * k, self.lo * k)
        }
    }
    /// `(sin, cos)` over an angle interval within (-pi/2, pi/2), where sin is
    /// monotone and cos peaks at 0.
    fn sin_cos(self) -> (Self, Self) {
        let (sl, cl) = self.lo.sin_cos();
        let (sh, ch) = self.hi.sin_cos();
        let top = if self.lo <= 0.0 && self.hi >= 0.0 {
            1.0
        } else {
            cl.max(ch)
        };
        (Self::new(sl, sh), Self::new(cl.min(ch), top))
    }
}

/// The bounds ACE derived for one query.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AceBounds {
    /// Roll (rad).
    pub roll: Interval,
    /// Pitch (rad).
    pub pitch: Interval,
    /// Differential angle (rad).
    pub delta: Interval,
    /// Left bogie angle (rad).
    pub bogie_left: Interval,
    /// Right bogie angle (rad).
    pub bogie_right: Interval,
    /// Body height (m).
    pub z: Interval,
    /// Worst-case values handed to the safety criteria.
    pub worst: SafetyQuantities,
}

/// An ACE answer.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AceReport {
    /// Bounds (absent when a link cannot close).
    pub bounds: Option<AceBounds>,
    /// Verdict.
    pub verdict: Verdict,
    /// Whether the square boxes' bounds rejected the pose, so that it was
    /// bounded again over the oriented boxes (the costlier path; the
    /// planner's cost models price it apart).
    pub scanned: bool,
}

/// The bound terms ACE judges a pose by, in [`Ace::crossed_terms`] order.
pub const ACE_TERMS: [&str; 6] = [
    "tilt",
    "rocker",
    "bogie",
    "clearance",
    "wheel_drop",
    "triangle",
];

/// Per-map filtered height maps ACE reads.
///
/// The four per-wheel filters are interleaved per cell so a wheel costs one
/// cache miss, not four; the belly filter is stored every
/// [`BELLY_STRIDE`]-th cell (its window is widened to cover the coarser
/// lookup), so it stays in cache. Both choices were measured: on a 12 m map
/// with random queries, cache misses dominated ACE's time.
#[derive(Clone, Debug)]
pub struct AceMaps {
    /// Per cell, over the envelope's square wheel box around it: the
    /// smallest and largest contact height and the terrain height range
    /// (the range over the whole box, which bounds the drop under a patch
    /// anywhere in it); `f32`, rounded outwards by [`F32_SLACK`].
    square: Vec<[f32; 3]>,
    /// `[contact height, wheel-drop range]` per cell, in `f32` (half the
    /// cache lines a query touches; a scan widens what it reads by
    /// [`F32_SLACK`], far above `f32`'s rounding at these magnitudes).
    cells: Vec<[f32; 2]>,
    /// The belly max filter of each attitude level, every
    /// [`BELLY_STRIDE`]-th cell.
    belly: Vec<Vec<f64>>,
    nx: usize,
    ny: usize,
    res: f64,
    bnx: usize,
    bny: usize,
}

/// What a scan widens its `f32` reads by (m): terrain heights here are
/// below 1e3 m, where `f32` rounds by less than 1e-4 m.
pub const F32_SLACK: f64 = 1e-4;

/// Subsampling stride of the belly max filter.
pub const BELLY_STRIDE: usize = 4;

impl AceMaps {
    /// Over the grid points within `res` (along each axis) of the convex
    /// quadrilateral `q` (world frame, vertices in order): the smallest and
    /// largest contact height and the largest wheel-drop range.
    ///
    /// Why this bounds a wheel whose centre c lies in `q`: OBKS reads the
    /// contact map at c by bilinear interpolation, a convex combination of
    /// the four grid points of the cell holding c, each within `res` of c
    /// along each axis; and the wheel-drop range at c is at most the one
    /// stored at the grid point nearest c (within `res / 2`). Rows are
    /// scanned from the band of `q` within `res` of the row, so no grid
    /// point within `res` of `q` is missed (a small tolerance widens every
    /// edge).
    #[inline]
    fn scan(&self, q: &[[f64; 2]; 4]) -> [f64; 3] {
        let r = self.res;
        let eps = 1e-9;
        let (ymin, ymax) = q
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v[1]), b.max(v[1]))
            });
        let j0 = ((ymin - r) / r - eps).ceil().max(0.0) as usize;
        let j1 = (((ymax + r) / r + eps).floor().max(0.0) as usize).min(self.ny - 1);
        let (mut lo, mut hi, mut drop) = (f32::INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY);
        // Per edge: its y-span, start and dx/dy (none for a flat edge).
        let edges: [(f64, f64, f64, f64, f64); 4] = std::array::from_fn(|k| {
            let (a, b) = (q[k], q[(k + 1) % 4]);
            let slope = if a[1] != b[1] {
                (b[0] - a[0]) / (b[1] - a[1])
            } else {
                f64::NAN
            };
            (a[1].min(b[1]), a[1].max(b[1]), a[0], a[1], slope)
        });
        for j in j0..=j1 {
            let y = j as f64 * r;
            let (b0, b1) = (y - r - eps, y + r + eps);
            // The x-extent of q within the band [b0, b1]: at the vertices
            // inside it and where the edges cross its two lines.
            let (mut xa, mut xb) = (f64::INFINITY, f64::NEG_INFINITY);
            for v in q {
                if v[1] >= b0 && v[1] <= b1 {
                    xa = xa.min(v[0]);
                    xb = xb.max(v[0]);
                }
            }
            for &(e0, e1, ax, ay, slope) in &edges {
                for line in [b0, b1] {
                    if line >= e0 && line <= e1 && !slope.is_nan() {
                        let x = ax + (line - ay) * slope;
                        xa = xa.min(x);
                        xb = xb.max(x);
                    }
                }
            }
            if xa > xb {
                continue;
            }
            let i0 = ((xa - r) / r - eps).ceil().max(0.0) as usize;
            let i1 = (((xb + r) / r + eps).floor().max(0.0) as usize).min(self.nx - 1);
            let row = &self.cells[j * self.nx..(j + 1) * self.nx];
            for c in &row[i0.min(i1 + 1)..=i1] {
                lo = lo.min(c[0]);
                hi = hi.max(c[0]);
                drop = drop.max(c[1]);
            }
        }
        [
            lo as f64 - F32_SLACK,
            hi as f64 + F32_SLACK,
            drop as f64 + 2.0 * F32_SLACK,
        ]
    }

    /// The square filters at the cell nearest `(x, y)`, widened by
    /// [`F32_SLACK`].
    #[inline]
    fn square_at(&self, x: f64, y: f64) -> [f64; 3] {
        // `(v + 0.5) as usize` rounds (and saturates at 0): libm's round is
        // an out-of-line call and showed up in profiles.
        let ix = ((x / self.res + 0.5) as usize).min(self.nx - 1);
        let iy = ((y / self.res + 0.5) as usize).min(self.ny - 1);
        let w = self.square[iy * self.nx + ix];
        [
            w[0] as f64 - F32_SLACK,
            w[1] as f64 + F32_SLACK,
            w[2] as f64 + 2.0 * F32_SLACK,
        ]
    }

    #[inline]
    fn belly_at(&self, level: usize, x: f64, y: f64) -> f64 {
        let step = self.res * BELLY_STRIDE as f64;
        let ix = ((x / step + 0.5) as usize).min(self.bnx - 1);
        let iy = ((y / step + 0.5) as usize).min(self.bny - 1);
        self.belly[level][iy * self.bnx + ix]
    }
}

/// The ACE checker: rover constants computed once.
#[derive(Clone, Debug)]
pub struct Ace {
    rover: Rover,
    cfg: AceConfig,
    limits: SafetyLimits,
    bogie: Link,
    rocker: Link,
    /// The envelope (level 0) and its tighter attitude levels, loosest
    /// first.
    levels: Vec<Level>,
    /// |y| of each side wheel.
    ywheel: [f64; 3],
    y_ref: f64,
    pivot: [f64; 3],
    cover: Vec<[f64; 2]>,
}

/// One attitude level: roll and pitch ranges inside the envelope (the
/// differential and bogie ranges are the envelope's), and what bounds the
/// wheels and belly of every state in it.
#[derive(Clone, Debug)]
struct Level {
    /// |roll| bound (rad).
    roll: f64,
    /// |pitch| bound (rad).
    pitch: f64,
    /// Per wheel (left front, middle, rear, then right), the body-frame
    /// rectangle `[x_lo, x_hi, y_lo, y_hi]` that holds its centre's
    /// horizontal position at every state of the level (padded).
    boxes: [[f64; 4]; 6],
    /// Largest horizontal wheel shift over the level (m, padded).
    margin: f64,
    /// Largest horizontal belly-corner shift over the level (m, padded).
    belly_shift: f64,
    /// |z| bound of each side wheel (front, middle, rear) in the body frame.
    zmax: [f64; 3],
    /// Radius of the discs that cover the belly at any state of the level.
    cover_radius: f64,
}

/// Samples the states with |roll|, |pitch|, |delta|, |bogie| within
/// `ranges` (and tilt within `tilt_m`): per wheel the body-frame rectangle
/// its centre's horizontal position stays in, the largest horizontal wheel
/// shift, the largest horizontal belly-corner shift and the |z| bound of
/// each side wheel in the body frame, each padded for what sampling can
/// miss between samples (3 % of the extreme plus 5 mm; 5 % plus 1 cm for
/// the per-wheel boxes, which no other wheel's larger shift covers).
fn extent(
    rover: &Rover,
    safety: &SafetyLimits,
    ranges: [f64; 4],
    tilt_m: f64,
) -> ([[f64; 4]; 6], f64, f64, [f64; 3]) {
    let [roll_m, pitch_m, delta_m, bogie_m] = ranges;
    let w = rover.wheels_body();
    let n = 13;
    let mut disp = [[0.0f64; 4]; 6];
    let mut margin: f64 = 0.0;
    let mut zmax = [0.0f64; 3];
    let mut belly_shift: f64 = 0.0;
    let zb = safety.belly_height - rover.geometry().middle_wheel[2];
    let corners = [
        [safety.belly_x_min, safety.belly_half_width],
        [safety.belly_x_min, -safety.belly_half_width],
        [safety.belly_x_max, safety.belly_half_width],
        [safety.belly_x_max, -safety.belly_half_width],
    ];
    let pose = PlanarPose::new(0.0, 0.0, 0.0);
    // Attitudes: a grid inside the tilt limit, and points on its boundary
    // (where a grid alone misses the extremes of the wheel shifts).
    let mut attitudes: Vec<(f64, f64)> = Vec::new();
    for roll in lin(n, roll_m) {
        for pitch in lin(n, pitch_m) {
            if crate::rover::tilt(roll, pitch) <= tilt_m + 1e-12 {
                attitudes.push((roll, pitch));
            }
        }
    }
    if tilt_m.is_finite() {
        for roll in lin(4 * n, roll_m) {
            let c = tilt_m.cos() / roll.cos();
            if c <= 1.0 {
                let p = c.acos().min(pitch_m);
                attitudes.push((roll, p));
                attitudes.push((roll, -p));
            }
        }
    }
    for (roll, pitch) in attitudes {
        {
            let (sr, cr) = roll.sin_cos();
            let (sp, cp) = pitch.sin_cos();
            for c in corners {
                // Horizontal part of Ry(pitch) Rx(roll) (bx, by, zb).
                let y1 = cr * c[1] - sr * zb;
                let z1 = sr * c[1] + cr * zb;
                let x2 = cp * c[0] + sp * z1;
                belly_shift = belly_shift.max((x2 - c[0]).hypot(y1 - c[1]));
            }
            for delta in lin(5, delta_m) {
                for bl in lin(5, bogie_m) {
                    for br in lin(5, bogie_m) {
                        let u = [0.0, roll, pitch, delta, bl, br];
                        let wc = rover.wheel_centres(&pose, &u);
                        for i in 0..6 {
                            let nom = w[i % 3];
                            let ny = if i < 3 { nom[1] } else { -nom[1] };
                            let (dx, dy) = (wc[i][0] - nom[0], wc[i][1] - ny);
                            let d = &mut disp[i];
                            d[0] = d[0].min(dx);
                            d[1] = d[1].max(dx);
                            d[2] = d[2].min(dy);
                            d[3] = d[3].max(dy);
                            margin = margin.max(dx.hypot(dy));
                            let q = rover.wheel_body(i, delta, bl, br);
                            zmax[i % 3] = zmax[i % 3].max(q[2].abs());
                        }
                    }
                }
            }
        }
    }
    // Sampling can miss the exact extreme between grid points: pad. The
    // nominal state is sampled (odd grids through 0), so lo <= 0 <= hi.
    let boxes = std::array::from_fn(|i| {
        let nom = w[i % 3];
        let ny = if i < 3 { nom[1] } else { -nom[1] };
        let d = disp[i];
        [
            nom[0] + d[0] * 1.05 - 0.01,
            nom[0] + d[1] * 1.05 + 0.01,
            ny + d[2] * 1.05 - 0.01,
            ny + d[3] * 1.05 + 0.01,
        ]
    });
    (
        boxes,
        margin * 1.03 + 0.005,
        belly_shift * 1.03 + 0.005,
        zmax.map(|z| z * 1.05 + 0.005),
    )
}

fn envelope_ranges(
    env: AceEnvelope,
    l: &SafetyLimits,
    b: &SolverBounds,
) -> (f64, f64, f64, f64, f64) {
    match env {
        AceEnvelope::SafetyLimits => (
            l.max_tilt_deg.to_radians(),
            l.max_tilt_deg.to_radians(),
            l.max_delta_deg.to_radians(),
            l.max_bogie_deg.to_radians(),
            l.max_tilt_deg.to_radians(),
        ),
        AceEnvelope::SolverBox => (
            b.roll_deg.to_radians(),
            b.pitch_deg.to_radians(),
            b.delta_deg.to_radians(),
            b.bogie_deg.to_radians(),
            f64::INFINITY,
        ),
    }
}

fn lin(n: usize, a: f64) -> impl Iterator<Item = f64> {
    (0..n).map(move |i| -a + 2.0 * a * i as f64 / (n - 1) as f64)
}

impl Ace {
    /// Build from a rover config (validated here).
    pub fn new(cfg: &RoverConfig) -> Result<Self> {
        cfg.validate()?;
        let rover = Rover::new(cfg.geometry.clone())?;
        let p = rover.rocker_pivot_body();
        let b = rover.bogie_pivot_body();
        let w = rover.wheels_body();
        let bogie = Link::new(w[2], w[1], b);
        let rocker = Link::new(b, w[0], p);
        let (roll_m, pitch_m, delta_m, bogie_m, tilt_m) =
            envelope_ranges(cfg.ace.envelope, &cfg.safety, &cfg.obks.bounds);
        // Level 0 is the whole envelope; each further level covers the
        // envelope's ranges scaled by one of `attitude_levels` (loosest
        // first), with its own wheel boxes and belly cover.
        let mut fracs = vec![1.0];
        let mut extra: Vec<f64> = cfg.ace.attitude_levels.clone();
        extra.sort_by(|x, y| y.total_cmp(x));
        extra.dedup();
        fracs.extend(extra.into_iter().filter(|&f| f < 1.0));
        let extra_margin = cfg.ace.extra_margin;
        let mut levels: Vec<Level> = fracs
            .iter()
            .map(|&f| {
                let (boxes, margin, belly_shift, zmax) = extent(
                    &rover,
                    &cfg.safety,
                    [f * roll_m, f * pitch_m, delta_m, bogie_m],
                    tilt_m,
                );
                Level {
                    roll: f * roll_m,
                    pitch: f * pitch_m,
                    boxes: boxes.map(|b| {
                        [
                            b[0] - extra_margin,
                            b[1] + extra_margin,
                            b[2] - extra_margin,
                            b[3] + extra_margin,
                        ]
                    }),
                    margin: margin + extra_margin,
                    belly_shift,
                    zmax,
                    cover_radius: 0.0,
                }
            })
            .collect();
        let ywheel = [w[0][1], w[1][1], w[2][1]];
        let (ymin, ymax) = ywheel
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &y| {
                (a.min(y), b.max(y))
            });
        let sp = cfg.ace.belly_cover_spacing;
        let (bx0, bx1, hw) = (
            cfg.safety.belly_x_min,
            cfg.safety.belly_x_max,
            cfg.safety.belly_half_width,
        );
        let nxc = ((bx1 - bx0) / sp).ceil().max(1.0) as usize;
        let nyc = ((2.0 * hw) / sp).ceil().max(1.0) as usize;
        let (dx, dy) = ((bx1 - bx0) / nxc as f64, 2.0 * hw / nyc as f64);
        let mut cover = Vec::with_capacity(nxc * nyc);
        for i in 0..nxc {
            for j in 0..nyc {
                cover.push([bx0 + (i as f64 + 0.5) * dx, -hw + (j as f64 + 0.5) * dy]);
            }
        }
        for l in &mut levels {
            l.cover_radius = 0.5 * dx.hypot(dy) + l.belly_shift;
        }
        Ok(Self {
            rover,
            cfg: cfg.ace.clone(),
            limits: cfg.safety.clone(),
            bogie,
            rocker,
            levels,
            ywheel,
            y_ref: 0.5 * (ymin + ymax),
            pivot: p,
            cover,
        })
    }

    /// Which of the [`ACE_TERMS`] cross their safety limit in `rep`, each on
    /// its own (a pose is rejected when any does): tilt, differential,
    /// bogie, belly clearance, wheel drop, and a suspension link that
    /// cannot close (then the other terms have no bound and are `false`).
    pub fn crossed_terms(&self, rep: &AceReport) -> [bool; 6] {
        let l = &self.limits;
        match &rep.bounds {
            None => [false, false, false, false, false, true],
            Some(b) => {
                let w = &b.worst;
                [
                    w.tilt > l.max_tilt_deg.to_radians(),
                    w.delta > l.max_delta_deg.to_radians(),
                    w.bogie > l.max_bogie_deg.to_radians(),
                    w.clearance < l.min_clearance,
                    w.wheel_drop > l.max_wheel_drop,
                    false,
                ]
            }
        }
    }

    /// Largest horizontal wheel shift over the envelope, with padding (m).
    pub fn margin(&self) -> f64 {
        self.levels[0].margin
    }

    /// Per attitude level (the envelope first): its roll and pitch bounds
    /// (rad) and each wheel's body-frame box `[x_lo, x_hi, y_lo, y_hi]`.
    pub fn level_boxes(&self) -> Vec<(f64, f64, [[f64; 4]; 6])> {
        self.levels
            .iter()
            .map(|l| (l.roll, l.pitch, l.boxes))
            .collect()
    }

    /// Largest horizontal shift of a belly corner over the envelope (m).
    pub fn belly_shift(&self) -> f64 {
        self.levels[0].belly_shift
    }

    /// The rover.
    pub fn rover(&self) -> &Rover {
        &self.rover
    }

    fn cells(&self, res: f64, reach: f64) -> usize {
        (reach / res + 1.5).ceil() as usize + 1
    }

    /// The per-map filters (done once per map; its cost is not per query):
    /// the contact map and the wheel-drop map side by side, and one belly
    /// filter per attitude level.
    pub fn prepare(&self, terrain: &Terrain) -> AceMaps {
        let res = terrain.raw().resolution();
        let patch = terrain.patch_radius().max(res);
        // Wheel drop. OBKS measures the height range over the cells within
        // `patch` of the settled wheel centre c. The grid point p nearest c
        // is within res/2 of it along each axis, so every such cell lies
        // within `patch + res/2` of p along each axis: the range over the
        // square of half-width `wd` cells around p is at least the range
        // OBKS measures at c. A query scans every grid point within `res`
        // of the wheel's box (see `AceMaps::scan`), p among them, so the
        // largest of these ranges over the scan bounds the drop at any
        // reachable c: the range of one patch, not of the whole box (which
        // the earlier bound took, and which counts a rock beside the patch
        // as a drop under it).
        let wd = (patch / res + 0.5 + 1e-9).ceil() as usize;
        let hi = terrain.raw().square_filter(wd, false);
        let lo = terrain.raw().square_filter(wd, true);
        let contact = terrain.contact().data();
        let cells = (0..contact.len())
            .map(|i| [contact[i] as f32, (hi.data()[i] - lo.data()[i]) as f32])
            .collect();
        // The square filters: the envelope's wheel shift `margin` around the
        // cell the nominal centre snaps to, and the raw range over that
        // square widened by the patch (every cell any reachable patch
        // covers).
        let wc = self.cells(res, self.levels[0].margin);
        let wp = self.cells(res, self.levels[0].margin + patch);
        let (cmin, cmax) = (
            terrain.contact().square_filter(wc, true),
            terrain.contact().square_filter(wc, false),
        );
        let (rmin, rmax) = (
            terrain.raw().square_filter(wp, true),
            terrain.raw().square_filter(wp, false),
        );
        let square = (0..contact.len())
            .map(|i| {
                [
                    cmin.data()[i] as f32,
                    cmax.data()[i] as f32,
                    (rmax.data()[i] - rmin.data()[i]) as f32,
                ]
            })
            .collect();
        let (nx, ny) = (terrain.raw().nx(), terrain.raw().ny());
        let (bnx, bny) = ((nx - 1) / BELLY_STRIDE + 1, (ny - 1) / BELLY_STRIDE + 1);
        let belly = self
            .levels
            .iter()
            .map(|level| {
                // The coarse lookup snaps to a point up to STRIDE/2 cells away.
                let wb = self.cells(res, level.cover_radius) + BELLY_STRIDE.div_ceil(2);
                terrain.raw().square_filter_strided(wb, false, BELLY_STRIDE)
            })
            .collect();
        AceMaps {
            square,
            cells,
            belly,
            nx,
            ny,
            res,
            bnx,
            bny,
        }
    }

    fn map_check(&self, terrain: &Terrain, pose: &PlanarPose) -> Result<()> {
        pose.check_finite()?;
        let m = terrain.raw();
        let needed = 2.0 * (self.rover.reach() + self.levels[0].margin + terrain.patch_radius());
        if m.width() < needed || m.height() < needed {
            return Err(ObksError::MapTooSmall {
                width: m.width(),
                height: m.height(),
                needed,
            });
        }
        let reach = self.rover.reach() + self.levels[0].margin;
        for (x, y) in [
            (pose.x - reach, pose.y - reach),
            (pose.x + reach, pose.y + reach),
        ] {
            if !m.contains(x, y) {
                return Err(ObksError::OffMap {
                    x,
                    y,
                    x0: 0.0,
                    x1: m.width(),
                    y0: 0.0,
                    y1: m.height(),
                });
            }
        }
        Ok(())
    }

    /// Bound the settled state of `pose` and judge it.
    ///
    /// The bounds of the whole envelope come first. A pose they call
    /// unsafe is bounded again at the tightest attitude level whose roll
    /// and pitch ranges hold the roll and pitch bounds, with that level's
    /// smaller wheel boxes and belly cover, and so on until no tighter
    /// level holds them. Each step is sound: the envelope's bounds hold for
    /// every state in the envelope, so a settled state in the envelope lies
    /// in the level's box, for which the level's bounds hold. A pose is
    /// judged by the last bounds.
    pub fn check(&self, terrain: &Terrain, maps: &AceMaps, pose: &PlanarPose) -> Result<AceReport> {
        self.map_check(terrain, pose)?;
        // The square boxes first: cheap, and enough on most poses of easy
        // ground. Their bounds hold for every state of the envelope, as the
        // oriented boxes' do, so either may call a pose safe.
        let rep = self.check_level(maps, pose, 0, true);
        if rep.verdict.safe {
            return Ok(rep);
        }
        let mut level = 0;
        let mut rep = self.check_level(maps, pose, 0, false);
        while let Some(b) = rep.bounds.filter(|_| !rep.verdict.safe) {
            let (roll, pitch) = (b.roll.abs_max(), b.pitch.abs_max());
            let next = (level + 1..self.levels.len())
                .rev()
                .find(|&k| roll <= self.levels[k].roll && pitch <= self.levels[k].pitch);
            let Some(k) = next else { break };
            level = k;
            rep = self.check_level(maps, pose, k, false);
        }
        Ok(rep)
    }

    /// ACE's first stage alone: the envelope's bounds over the square wheel
    /// boxes (one cache line a wheel). Sound as [`Ace::check`] is (the
    /// square boxes hold every wheel of every state in the envelope), but
    /// calls more safe poses unsafe; the cascade checker
    /// ([`crate::planner::AceObksChecker`]) hands those to OBKS.
    pub fn check_square(
        &self,
        terrain: &Terrain,
        maps: &AceMaps,
        pose: &PlanarPose,
    ) -> Result<AceReport> {
        self.map_check(terrain, pose)?;
        Ok(self.check_level(maps, pose, 0, true))
    }

    /// The bounds and verdict of attitude level `level` at `pose`.
    ///
    /// `square`: read each wheel's interval from the per-map square filters
    /// around its nominal centre (level 0 only: one cache line a wheel),
    /// instead of scanning its oriented box.
    fn check_level(
        &self,
        maps: &AceMaps,
        pose: &PlanarPose,
        level: usize,
        square: bool,
    ) -> AceReport {
        let rw = self.rover.wheel_radius();
        let slack = self.cfg.height_slack;
        let mut zw = [[0.0; 2]; 6];
        let mut drop: f64 = 0.0;
        if square {
            let xy = self.rover.nominal_wheel_xy(pose);
            for i in 0..6 {
                let w = maps.square_at(xy[i][0], xy[i][1]);
                zw[i] = [w[0] + rw - slack, w[1] + rw + slack];
                drop = drop.max(w[2]);
            }
        } else {
            let (s, c) = pose.yaw.sin_cos();
            for (i, b) in self.levels[level].boxes.iter().enumerate() {
                // The wheel's body-frame box, in the world.
                let q = [[b[0], b[2]], [b[1], b[2]], [b[1], b[3]], [b[0], b[3]]]
                    .map(|p| [pose.x + c * p[0] - s * p[1], pose.y + s * p[0] + c * p[1]]);
                let w = maps.scan(&q);
                zw[i] = [w[0] + rw - slack, w[1] + rw + slack];
                drop = drop.max(w[2]);
            }
        }
        let zmax = &self.levels[level].zmax;
        // Roll passes tighten the roll-coupling allowance without any
        // trigonometric call; one full pass then bounds everything.
        let mut s_bar = self.levels[level]
            .roll
            .min(std::f64::consts::FRAC_PI_2 - 1e-6)
            .sin();
        for _ in 1..self.cfg.roll_passes {
            match self.roll_sine_bound(&zw, zmax, s_bar) {
                None => {
                    return AceReport {
                        bounds: None,
                        verdict: Verdict::unsafe_because(UnsafeReason::TriangleInfeasible),
                        scanned: !square,
                    };
                }
                Some(s) => {
                    let improved = s < s_bar - 1e-3;
                    s_bar = s.min(s_bar);
                    if !improved {
                        break;
                    }
                }
            }
        }
        let out = self.pass(&zw, zmax, s_bar.asin());
        let Some(mut b) = out else {
            return AceReport {
                bounds: None,
                verdict: Verdict::unsafe_because(UnsafeReason::TriangleInfeasible),
                scanned: !square,
            };
        };
        // Belly: lowest point by interval arithmetic, highest terrain from
        // the covering discs.
        let zb = self.limits.belly_height - self.rover.geometry().middle_wheel[2];
        let (sp, cp) = b.pitch.sin_cos();
        let (sr, cr) = b.roll.sin_cos();
        let hw = self.limits.belly_half_width;
        let mut belly_lo = f64::INFINITY;
        for bx in [self.limits.belly_x_min, self.limits.belly_x_max] {
            for by in [-hw, hw] {
                let inner = sr.scale(by).add(cr.scale(zb));
                let v = b.z.add(sp.scale(-bx)).add(cp.mul(inner));
                belly_lo = belly_lo.min(v.lo);
            }
        }
        let (s, c) = pose.yaw.sin_cos();
        let mut terrain_hi = f64::NEG_INFINITY;
        for p in &self.cover {
            let (x, y) = (pose.x + c * p[0] - s * p[1], pose.y + s * p[0] + c * p[1]);
            terrain_hi = terrain_hi.max(maps.belly_at(level, x, y));
        }
        b.worst.clearance = belly_lo - terrain_hi;
        b.worst.wheel_drop = drop;
        AceReport {
            bounds: Some(b),
            verdict: self.limits.judge(&b.worst),
            scanned: !square,
        }
    }

    /// Per-side wheel intervals widened by the roll allowance for
    /// `|sin roll| <= s_bar`: `[front, middle, rear]`.
    #[inline]
    fn side_intervals(
        &self,
        zw: &[[f64; 2]; 6],
        zmax: &[f64; 3],
        side: usize,
        s_bar: f64,
    ) -> [[f64; 2]; 3] {
        let c_bar = (1.0 - s_bar * s_bar).max(0.0).sqrt();
        std::array::from_fn(|k| {
            let e = s_bar * (self.ywheel[k] - self.y_ref).abs() + (1.0 - c_bar) * zmax[k];
            [zw[3 * side + k][0] - e, zw[3 * side + k][1] + e]
        })
    }

    /// A tighter bound on `|sin roll|` given `|sin roll| <= s_bar`, from the
    /// rocker-pivot heights; `None` if no state in the envelope closes.
    fn roll_sine_bound(&self, zw: &[[f64; 2]; 6], zmax: &[f64; 3], s_bar: f64) -> Option<f64> {
        let (bl, rk) = (&self.bogie, &self.rocker);
        let mut zp = [[0.0; 2]; 2];
        let mut cmin: f64 = 1.0;
        for (side, zps) in zp.iter_mut().enumerate() {
            let [f, m, r] = self.side_intervals(zw, zmax, side, s_bar);
            if bl.infeasible(r, m) {
                return None;
            }
            let b_lo = bl.third_of(r[0], m[0]);
            let b_hi = bl.third_of(r[1], m[1]);
            if rk.infeasible([b_lo, b_hi], f) {
                return None;
            }
            *zps = [rk.third_of(b_lo, f[0]), rk.third_of(b_hi, f[1])];
            // |pitch| <= max |rocker inclination|, whose cosine is smallest
            // at an end of its interval.
            cmin = cmin.min(rk.cos_of(b_lo, f[1])).min(rk.cos_of(b_hi, f[0]));
        }
        let cmin = cmin.max(1e-6);
        let k = 1.0 / (2.0 * self.y_ref);
        let (dlo, dhi) = ((zp[0][0] - zp[1][1]) * k, (zp[0][1] - zp[1][0]) * k);
        let s_lo = dlo.min(dlo / cmin).max(-s_bar);
        let s_hi = dhi.max(dhi / cmin).min(s_bar);
        if s_lo > s_hi {
            return None;
        }
        Some(s_lo.abs().max(s_hi.abs()))
    }

    /// The full bounds for a roll bound.
    fn pass(&self, zw: &[[f64; 2]; 6], zmax: &[f64; 3], roll_bar: f64) -> Option<AceBounds> {
        let sr = roll_bar.sin();
        let mut theta_r = [[0.0; 2]; 2];
        let mut beta = [[0.0; 2]; 2];
        let mut zp = [[0.0; 2]; 2];
        for side in 0..2 {
            let [f, m, r] = self.side_intervals(zw, zmax, side, sr);
            if self.bogie.infeasible(r, m) {
                return None;
            }
            let (bl, rk) = (&self.bogie, &self.rocker);
            // Bogie pivot height rises with both wheel heights.
            let b_lo = bl.third_of(r[0], m[0]);
            let b_hi = bl.third_of(r[1], m[1]);
            if rk.infeasible([b_lo, b_hi], f) {
                return None;
            }
            // Rocker inclination falls with the front height, rises with the
            // bogie pivot; the rocker pivot rises with both.
            theta_r[side] = [rk.kappa(b_lo, f[1]), rk.kappa(b_hi, f[0])];
            zp[side] = [rk.third_of(b_lo, f[0]), rk.third_of(b_hi, f[1])];
            // bogie = kappa_b - kappa_r: falls with m, rises with r and f.
            let beta_lo = bl.kappa(r[0], m[1]) - rk.kappa(bl.third_of(r[0], m[1]), f[0]);
            let beta_hi = bl.kappa(r[1], m[0]) - rk.kappa(bl.third_of(r[1], m[0]), f[1]);
            beta[side] = [beta_lo, beta_hi];
        }
        let [l, rr] = theta_r;
        let pitch = Interval::new(0.5 * (l[0] + rr[0]), 0.5 * (l[1] + rr[1]));
        let delta = Interval::new(0.5 * (l[0] - rr[1]), 0.5 * (l[1] - rr[0]));
        let cmin = pitch
            .abs_max()
            .min(std::f64::consts::FRAC_PI_2 - 1e-6)
            .cos();
        let d = Interval::new(zp[0][0] - zp[1][1], zp[0][1] - zp[1][0]);
        let k = 1.0 / (2.0 * self.y_ref);
        let s_lo = (d.lo * k).min(d.lo * k / cmin).clamp(-1.0, 1.0);
        let s_hi = (d.hi * k).max(d.hi * k / cmin).clamp(-1.0, 1.0);
        if d.lo * k > 1.0 || d.hi * k < -1.0 {
            return None;
        }
        let roll = Interval::new(s_lo.asin().max(-roll_bar), s_hi.asin().min(roll_bar));
        if roll.lo > roll.hi {
            // No state inside the envelope closes: the settled state, if any,
            // is outside it and so unsafe.
            return None;
        }
        // z = mean pivot + sin(p) X_P - cos(p) Z_P.
        let (xp, zpn) = (self.pivot[0], self.pivot[2]);
        let g = |p: f64| p.sin() * xp - p.cos() * zpn;
        let crit = -(xp / zpn).atan();
        let mut gl = g(pitch.lo).min(g(pitch.hi));
        let mut gh = g(pitch.lo).max(g(pitch.hi));
        if pitch.lo < crit && crit < pitch.hi {
            gl = gl.min(g(crit));
            gh = gh.max(g(crit));
        }
        let z = Interval::new(
            0.5 * (zp[0][0] + zp[1][0]) + gl,
            0.5 * (zp[0][1] + zp[1][1]) + gh,
        );
        let bogie_left = Interval::new(beta[0][0], beta[0][1]);
        let bogie_right = Interval::new(beta[1][0], beta[1][1]);
        let tilt = (roll.abs_max().cos() * pitch.abs_max().cos())
            .clamp(-1.0, 1.0)
            .acos();
        Some(AceBounds {
            roll,
            pitch,
            delta,
            bogie_left,
            bogie_right,
            z,
            worst: SafetyQuantities {
                tilt,
                delta: delta.abs_max(),
                bogie: bogie_left.abs_max().max(bogie_right.abs_max()),
                clearance: f64::NEG_INFINITY,
                wheel_drop: f64::INFINITY,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::obks::Obks;
    use crate::terrain::HeightMap;

    #[test]
    fn flat_ground_bounds_contain_the_exact_state() {
        let cfg = RoverConfig::default();
        let raw = HeightMap::flat(161, 161, 0.05, 0.4).unwrap();
        let t = Terrain::from_height_map(raw, 0.2).unwrap();
        let ace = Ace::new(&cfg).unwrap();
        let maps = ace.prepare(&t);
        let rep = ace
            .check(&t, &maps, &PlanarPose::new(4.0, 4.0, 0.4))
            .unwrap();
        assert!(rep.verdict.safe, "{rep:?}");
        let b = rep.bounds.unwrap();
        for iv in [b.roll, b.pitch, b.delta, b.bogie_left, b.bogie_right] {
            assert!(
                iv.lo <= 1e-12 && iv.hi >= -1e-12 && iv.abs_max() < 0.05,
                "{iv:?}"
            );
        }
        assert!(b.z.lo <= 0.4 + 0.263 && b.z.hi >= 0.4 + 0.263);
        let o = Obks::new(&cfg).unwrap();
        let s = o.check(&t, &PlanarPose::new(4.0, 4.0, 0.4), None).unwrap();
        assert!(s.verdict.safe);
        assert!(ace.margin() > 0.1 && ace.margin() < 0.7, "{}", ace.margin());
    }

    #[test]
    fn oriented_boxes_hold_every_wheel_of_their_level() {
        // Random states inside each level (roll, pitch within the level,
        // differential and bogies within the envelope): every wheel centre
        // lies in its body-frame box, and each box is narrower across the
        // body than the envelope's square.
        let cfg = RoverConfig::default();
        let ace = Ace::new(&cfg).unwrap();
        let rover = ace.rover().clone();
        let mut rng = caaps_core::rng::rng(3);
        use rand::RngExt;
        let (dm, bm) = (
            cfg.safety.max_delta_deg.to_radians(),
            cfg.safety.max_bogie_deg.to_radians(),
        );
        let pose = PlanarPose::new(0.0, 0.0, 0.0);
        for level in &ace.levels {
            for _ in 0..2000 {
                let u = [
                    0.0,
                    rng.random_range(-level.roll..=level.roll),
                    rng.random_range(-level.pitch..=level.pitch),
                    rng.random_range(-dm..=dm),
                    rng.random_range(-bm..=bm),
                    rng.random_range(-bm..=bm),
                ];
                if crate::rover::tilt(u[1], u[2]) > cfg.safety.max_tilt_deg.to_radians() {
                    continue;
                }
                let wc = rover.wheel_centres(&pose, &u);
                for (i, b) in level.boxes.iter().enumerate() {
                    let (x, y) = (wc[i][0], wc[i][1]);
                    assert!(
                        b[0] <= x && x <= b[1] && b[2] <= y && y <= b[3],
                        "wheel {i} at ({x}, {y}) outside {b:?} for {u:?}"
                    );
                }
            }
            for b in &level.boxes {
                assert!(b[3] - b[2] < 2.0 * ace.margin(), "{b:?}");
            }
        }
    }
}
