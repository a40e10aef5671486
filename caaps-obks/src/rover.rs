//! Rocker-bogie geometry, forward kinematics of the six wheel centres, their
//! analytic Jacobian, and the safety criteria.
//!
//! # Frames and unknowns
//!
//! The body frame has x forward, y left, z up, and its origin at the
//! nominal midpoint of the two middle-wheel centres (so on flat ground at
//! height `h` the settled body height is exactly `h + wheel_radius`). A pose
//! query gives `(x, y, yaw)`; the settling unknowns are
//! `u = (z, roll, pitch, delta, bogie_left, bogie_right)` ([`U_Z`] ...).
//!
//! Body rotation `R = Rz(yaw) Ry(pitch) Rx(roll)` (positive pitch lowers the
//! nose, positive roll raises the left side). A wheel centre is
//! `t + R q` with `t = (x, y, z)` and, on side `s` with sign `sigma` (+1
//! left, -1 right, so the differential gives the rockers `+delta` and
//! `-delta`):
//!
//! - front: `q = P + Ry(sigma delta) (F - P)`,
//! - middle / rear: `q = P + Ry(sigma delta) ((B - P) + Ry(bogie_s) (W - B))`,
//!
//! with `P` the rocker pivot and `B` the bogie pivot.

// Index loops are the clearest form of these small dense kernels.
#![allow(clippy::needless_range_loop)]

use serde::{Deserialize, Serialize};

use crate::config::{RoverGeometry, SafetyLimits};
use crate::error::{ObksError, Result};
use crate::terrain::Terrain;

/// Index of the body height in `u`.
pub const U_Z: usize = 0;
/// Index of roll in `u`.
pub const U_ROLL: usize = 1;
/// Index of pitch in `u`.
pub const U_PITCH: usize = 2;
/// Index of the differential (rocker) angle in `u`.
pub const U_DELTA: usize = 3;
/// Index of the left bogie angle in `u`.
pub const U_BOGIE_L: usize = 4;
/// Index of the right bogie angle in `u`.
pub const U_BOGIE_R: usize = 5;

/// Wheel names in index order: left front, middle, rear, then right.
pub const WHEEL_NAMES: [&str; 6] = ["FL", "ML", "RL", "FR", "MR", "RR"];

/// A pose query: planar position and heading.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanarPose {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading (rad, from +x).
    pub yaw: f64,
}

impl PlanarPose {
    /// A pose.
    pub fn new(x: f64, y: f64, yaw: f64) -> Self {
        Self { x, y, yaw }
    }

    /// Typed error on NaN or infinite components.
    pub fn check_finite(&self) -> Result<()> {
        for (name, value) in [("x", self.x), ("y", self.y), ("yaw", self.yaw)] {
            if !value.is_finite() {
                return Err(ObksError::NonFinitePose { name, value });
            }
        }
        Ok(())
    }
}

type V3 = [f64; 3];
type M3 = [[f64; 3]; 3];

#[inline]
fn mv(m: &M3, v: &V3) -> V3 {
    [
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    ]
}

#[inline]
fn mm(a: &M3, b: &M3) -> M3 {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    c
}

#[inline]
fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline]
fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// `Ry(t) v` (rotation about the lateral axis).
#[inline]
fn ry(c: f64, s: f64, v: V3) -> V3 {
    [c * v[0] + s * v[2], v[1], -s * v[0] + c * v[2]]
}

/// `d/dt Ry(t) v`.
#[inline]
fn dry(c: f64, s: f64, v: V3) -> V3 {
    [-s * v[0] + c * v[2], 0.0, -c * v[0] - s * v[2]]
}

/// The three rotation factors and their derivatives, for one attitude.
struct Rot {
    r: M3,
    d_roll: M3,
    d_pitch: M3,
}

fn rotation(yaw: f64, roll: f64, pitch: f64) -> Rot {
    let (sy, cy) = yaw.sin_cos();
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let rz = [[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]];
    let ryp = [[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]];
    let dryp = [[-sp, 0.0, cp], [0.0, 0.0, 0.0], [-cp, 0.0, -sp]];
    let rx = [[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]];
    let drx = [[0.0, 0.0, 0.0], [0.0, -sr, -cr], [0.0, cr, -sr]];
    let rzy = mm(&rz, &ryp);
    Rot {
        r: mm(&rzy, &rx),
        d_roll: mm(&rzy, &drx),
        d_pitch: mm(&mm(&rz, &dryp), &rx),
    }
}

/// Wheel centres and, optionally, `d(centre)/du` (per wheel, 3 x 6).
pub type WheelJacobian = [[[f64; 6]; 3]; 6];

/// The rover: geometry in the body frame plus the derived constants the
/// checkers need.
#[derive(Clone, Debug)]
pub struct Rover {
    geometry: RoverGeometry,
    /// Rocker pivot, left side, body frame.
    pivot: V3,
    /// Bogie pivot, left side, body frame.
    bogie: V3,
    /// Wheel centres, left side (front, middle, rear), body frame.
    wheels: [V3; 3],
}

impl Rover {
    /// Build from a validated geometry.
    pub fn new(geometry: RoverGeometry) -> Result<Self> {
        geometry.validate()?;
        let z0 = geometry.middle_wheel[2];
        let to_body = |p: [f64; 3]| [p[0], p[1], p[2] - z0];
        Ok(Self {
            pivot: to_body(geometry.rocker_pivot),
            bogie: to_body(geometry.bogie_pivot),
            wheels: [
                to_body(geometry.front_wheel),
                to_body(geometry.middle_wheel),
                to_body(geometry.rear_wheel),
            ],
            geometry,
        })
    }

    /// The geometry this rover was built from.
    pub fn geometry(&self) -> &RoverGeometry {
        &self.geometry
    }

    /// Wheel radius (m).
    pub fn wheel_radius(&self) -> f64 {
        self.geometry.wheel_radius
    }

    /// Rocker pivot of the left side, body frame.
    pub fn rocker_pivot_body(&self) -> [f64; 3] {
        self.pivot
    }
    /// Bogie pivot of the left side, body frame.
    pub fn bogie_pivot_body(&self) -> [f64; 3] {
        self.bogie
    }
    /// Nominal wheel centres of the left side (front, middle, rear), body frame.
    pub fn wheels_body(&self) -> [[f64; 3]; 3] {
        self.wheels
    }

    fn mirror(v: V3, sigma: f64) -> V3 {
        [v[0], sigma * v[1], v[2]]
    }

    /// Body-frame wheel centre `i` for suspension state `(delta, bogie_l,
    /// bogie_r)`.
    pub fn wheel_body(&self, i: usize, delta: f64, bogie_l: f64, bogie_r: f64) -> [f64; 3] {
        let (sigma, beta) = if i < 3 {
            (1.0, bogie_l)
        } else {
            (-1.0, bogie_r)
        };
        let p = Self::mirror(self.pivot, sigma);
        let (sa, ca) = (sigma * delta).sin_cos();
        let w = Self::mirror(self.wheels[i % 3], sigma);
        if i.is_multiple_of(3) {
            add(p, ry(ca, sa, sub(w, p)))
        } else {
            let b = Self::mirror(self.bogie, sigma);
            let (sb, cb) = beta.sin_cos();
            add(p, ry(ca, sa, add(sub(b, p), ry(cb, sb, sub(w, b)))))
        }
    }

    /// World wheel centres for `pose` and `u`.
    pub fn wheel_centres(&self, pose: &PlanarPose, u: &[f64; 6]) -> [[f64; 3]; 6] {
        let rot = rotation(pose.yaw, u[U_ROLL], u[U_PITCH]);
        let t = [pose.x, pose.y, u[U_Z]];
        std::array::from_fn(|i| {
            add(
                t,
                mv(
                    &rot.r,
                    &self.wheel_body(i, u[U_DELTA], u[U_BOGIE_L], u[U_BOGIE_R]),
                ),
            )
        })
    }

    /// World wheel centres and their analytic Jacobian w.r.t. `u`.
    pub fn wheel_centres_jacobian(
        &self,
        pose: &PlanarPose,
        u: &[f64; 6],
    ) -> ([[f64; 3]; 6], WheelJacobian) {
        let rot = rotation(pose.yaw, u[U_ROLL], u[U_PITCH]);
        let t = [pose.x, pose.y, u[U_Z]];
        let mut pos = [[0.0; 3]; 6];
        let mut jac = [[[0.0; 6]; 3]; 6];
        for i in 0..6 {
            let (sigma, beta, ub) = if i < 3 {
                (1.0, u[U_BOGIE_L], U_BOGIE_L)
            } else {
                (-1.0, u[U_BOGIE_R], U_BOGIE_R)
            };
            let p = Self::mirror(self.pivot, sigma);
            let (sa, ca) = (sigma * u[U_DELTA]).sin_cos();
            let w = Self::mirror(self.wheels[i % 3], sigma);
            let (q, dq_delta, dq_beta) = if i % 3 == 0 {
                let v = sub(w, p);
                let dq = dry(ca, sa, v);
                (
                    add(p, ry(ca, sa, v)),
                    [sigma * dq[0], sigma * dq[1], sigma * dq[2]],
                    [0.0; 3],
                )
            } else {
                let b = Self::mirror(self.bogie, sigma);
                let (sb, cb) = beta.sin_cos();
                let wb = sub(w, b);
                let inner = add(sub(b, p), ry(cb, sb, wb));
                let dq = dry(ca, sa, inner);
                (
                    add(p, ry(ca, sa, inner)),
                    [sigma * dq[0], sigma * dq[1], sigma * dq[2]],
                    ry(ca, sa, dry(cb, sb, wb)),
                )
            };
            pos[i] = add(t, mv(&rot.r, &q));
            let c_roll = mv(&rot.d_roll, &q);
            let c_pitch = mv(&rot.d_pitch, &q);
            let c_delta = mv(&rot.r, &dq_delta);
            let c_beta = mv(&rot.r, &dq_beta);
            for k in 0..3 {
                jac[i][k][U_Z] = if k == 2 { 1.0 } else { 0.0 };
                jac[i][k][U_ROLL] = c_roll[k];
                jac[i][k][U_PITCH] = c_pitch[k];
                jac[i][k][U_DELTA] = c_delta[k];
                jac[i][k][ub] = c_beta[k];
            }
        }
        (pos, jac)
    }

    /// Nominal (zero attitude and suspension) world wheel positions.
    pub fn nominal_wheel_xy(&self, pose: &PlanarPose) -> [[f64; 2]; 6] {
        let (s, c) = pose.yaw.sin_cos();
        std::array::from_fn(|i| {
            let w = Self::mirror(self.wheels[i % 3], if i < 3 { 1.0 } else { -1.0 });
            [pose.x + c * w[0] - s * w[1], pose.y + s * w[0] + c * w[1]]
        })
    }

    /// Largest horizontal distance of a nominal wheel centre from the body
    /// origin (m).
    pub fn reach(&self) -> f64 {
        self.wheels
            .iter()
            .map(|w| w[0].hypot(w[1]))
            .fold(0.0, f64::max)
    }

    /// Initial guess: a least-squares plane `h = a + b x' + c y'` (body-frame
    /// x', y') through the contact heights under the six nominal wheel
    /// points; zero suspension angles.
    pub fn plane_fit_guess(&self, terrain: &Terrain, pose: &PlanarPose) -> Result<[f64; 6]> {
        let xy = self.nominal_wheel_xy(pose);
        // Normal equations of a 3-parameter fit; the design is fixed by the
        // geometry, so this is a tiny symmetric 3x3 solve.
        let mut ata = [[0.0; 3]; 3];
        let mut atb = [0.0; 3];
        for (i, p) in xy.iter().enumerate() {
            let h = terrain.contact().interpolate(p[0], p[1])?;
            let w = Self::mirror(self.wheels[i % 3], if i < 3 { 1.0 } else { -1.0 });
            let row = [1.0, w[0], w[1]];
            for a in 0..3 {
                atb[a] += row[a] * h;
                for b in 0..3 {
                    ata[a][b] += row[a] * row[b];
                }
            }
        }
        let sol = solve3(ata, atb);
        let pitch = -sol[1].atan();
        let roll = sol[2].atan();
        let z = sol[0] + self.wheel_radius() / (roll.cos() * pitch.cos());
        Ok([z, roll, pitch, 0.0, 0.0, 0.0])
    }

    /// World belly corners `[(x, y, z); 4]` for the settled pose.
    fn body_rotation(pose: &PlanarPose, u: &[f64; 6]) -> M3 {
        rotation(pose.yaw, u[U_ROLL], u[U_PITCH]).r
    }

    /// Minimum over the belly footprint of (belly bottom - raw terrain) for
    /// the pose, over every grid cell under the (tilted) belly rectangle.
    pub fn belly_clearance(
        &self,
        terrain: &Terrain,
        limits: &SafetyLimits,
        pose: &PlanarPose,
        u: &[f64; 6],
    ) -> Result<f64> {
        let r = Self::body_rotation(pose, u);
        let zb = limits.belly_height - self.geometry.middle_wheel[2];
        let t = [pose.x, pose.y, u[U_Z]];
        let corners = [
            [limits.belly_x_min, -limits.belly_half_width],
            [limits.belly_x_min, limits.belly_half_width],
            [limits.belly_x_max, -limits.belly_half_width],
            [limits.belly_x_max, limits.belly_half_width],
        ];
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for c in corners {
            let w = add(t, mv(&r, &[c[0], c[1], zb]));
            if !terrain.raw().contains(w[0], w[1]) {
                return Err(ObksError::OffMap {
                    x: w[0],
                    y: w[1],
                    x0: 0.0,
                    x1: terrain.raw().width(),
                    y0: 0.0,
                    y1: terrain.raw().height(),
                });
            }
            x0 = x0.min(w[0]);
            x1 = x1.max(w[0]);
            y0 = y0.min(w[1]);
            y1 = y1.max(w[1]);
        }
        // Cell (gx, gy) lies under belly point (bx, by) where the horizontal
        // part of t + R (bx, by, zb) equals (gx, gy): a 2x2 solve.
        let (a, b, c, d) = (r[0][0], r[0][1], r[1][0], r[1][1]);
        let det = a * d - b * c;
        let ox = t[0] + r[0][2] * zb;
        let oy = t[1] + r[1][2] * zb;
        let oz = t[2] + r[2][2] * zb;
        let raw = terrain.raw();
        let res = raw.resolution();
        let i0 = (x0 / res).ceil() as usize;
        let i1 = ((x1 / res).floor() as usize).min(raw.nx() - 1);
        let j0 = (y0 / res).ceil() as usize;
        let j1 = ((y1 / res).floor() as usize).min(raw.ny() - 1);
        let mut best = f64::INFINITY;
        for j in j0..=j1 {
            let gy = j as f64 * res - oy;
            for i in i0..=i1 {
                let gx = i as f64 * res - ox;
                let bx = (d * gx - b * gy) / det;
                let by = (-c * gx + a * gy) / det;
                if bx >= limits.belly_x_min
                    && bx <= limits.belly_x_max
                    && by.abs() <= limits.belly_half_width
                {
                    let zc = oz + r[2][0] * bx + r[2][1] * by - raw.get(i, j);
                    if zc < best {
                        best = zc;
                    }
                }
            }
        }
        if best.is_infinite() {
            // A footprint smaller than a cell: use the centre.
            let h = raw.interpolate(ox, oy)?;
            best = oz - h;
        }
        Ok(best)
    }

    /// Largest raw-terrain height range under any wheel's contact patch at
    /// the given wheel centres.
    pub fn wheel_drop(&self, terrain: &Terrain, centres: &[[f64; 3]; 6]) -> Result<f64> {
        let r = terrain.patch_radius().max(terrain.raw().resolution());
        let mut worst: f64 = 0.0;
        for c in centres {
            let (lo, hi) = terrain.raw().disk_range(c[0], c[1], r)?;
            worst = worst.max(hi - lo);
        }
        Ok(worst)
    }
}

fn solve3(mut a: [[f64; 3]; 3], mut b: [f64; 3]) -> [f64; 3] {
    for k in 0..3 {
        let p = (k..3)
            .max_by(|&i, &j| a[i][k].abs().total_cmp(&a[j][k].abs()))
            .unwrap_or(k);
        a.swap(k, p);
        b.swap(k, p);
        for i in k + 1..3 {
            let f = a[i][k] / a[k][k];
            for j in k..3 {
                a[i][j] -= f * a[k][j];
            }
            b[i] -= f * b[k];
        }
    }
    let mut x = [0.0; 3];
    for k in (0..3).rev() {
        let s: f64 = (k + 1..3).map(|j| a[k][j] * x[j]).sum();
        x[k] = (b[k] - s) / a[k][k];
    }
    x
}

/// Why a pose is unsafe.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum UnsafeReason {
    /// Tilt above the limit.
    Tilt,
    /// |differential angle| above the limit.
    Rocker,
    /// |bogie angle| above the limit.
    Bogie,
    /// Belly clearance below the limit.
    Clearance,
    /// Terrain height range under a wheel above the limit.
    WheelDrop,
    /// OBKS: a wheel could not be brought to the terrain (a joint pinned at
    /// its bound, or no settled state).
    Unsupported {
        /// Index of the wheel with the largest residual.
        wheel: usize,
    },
    /// ACE: a suspension triangle cannot close.
    TriangleInfeasible,
    /// The checked footprint leaves the map.
    OffMap,
}

/// A checker's answer for one pose.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    /// Safe to occupy.
    pub safe: bool,
    /// The first failed criterion when unsafe.
    pub reason: Option<UnsafeReason>,
}

impl Verdict {
    /// Safe.
    pub const SAFE: Verdict = Verdict {
        safe: true,
        reason: None,
    };

    /// Unsafe for `reason`.
    pub fn unsafe_because(reason: UnsafeReason) -> Self {
        Self {
            safe: false,
            reason: Some(reason),
        }
    }
}

/// The quantities the safety criteria look at (for OBKS exact values, for
/// ACE the worst end of each bound).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SafetyQuantities {
    /// Tilt `acos(cos roll cos pitch)` (rad).
    pub tilt: f64,
    /// |delta| (rad).
    pub delta: f64,
    /// Largest |bogie| (rad).
    pub bogie: f64,
    /// Belly clearance (m).
    pub clearance: f64,
    /// Largest terrain range under a wheel (m).
    pub wheel_drop: f64,
}

impl SafetyLimits {
    /// The first criterion `q` violates, in the order tilt, rocker, bogie,
    /// clearance, wheel drop.
    pub fn judge(&self, q: &SafetyQuantities) -> Verdict {
        if q.tilt > self.max_tilt_deg.to_radians() {
            Verdict::unsafe_because(UnsafeReason::Tilt)
        } else if q.delta > self.max_delta_deg.to_radians() {
            Verdict::unsafe_because(UnsafeReason::Rocker)
        } else if q.bogie > self.max_bogie_deg.to_radians() {
            Verdict::unsafe_because(UnsafeReason::Bogie)
        } else if q.clearance < self.min_clearance {
            Verdict::unsafe_because(UnsafeReason::Clearance)
        } else if q.wheel_drop > self.max_wheel_drop {
            Verdict::unsafe_because(UnsafeReason::WheelDrop)
        } else {
            Verdict::SAFE
        }
    }
}

/// Tilt of an attitude: `acos(cos roll cos pitch)`.
pub fn tilt(roll: f64, pitch: f64) -> f64 {
    (roll.cos() * pitch.cos()).clamp(-1.0, 1.0).acos()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rover() -> Rover {
        Rover::new(RoverGeometry::default()).unwrap()
    }

    #[test]
    fn nominal_pose_matches_table() {
        let r = rover();
        let pose = PlanarPose::new(0.0, 0.0, 0.0);
        let w = r.wheel_centres(&pose, &[0.263, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let g = RoverGeometry::default();
        let table = [g.front_wheel, g.middle_wheel, g.rear_wheel];
        for i in 0..6 {
            let s = if i < 3 { 1.0 } else { -1.0 };
            let t = table[i % 3];
            assert!((w[i][0] - t[0]).abs() < 1e-12);
            assert!((w[i][1] - s * t[1]).abs() < 1e-12);
            assert!((w[i][2] - t[2]).abs() < 1e-12);
        }
    }

    #[test]
    fn analytic_jacobian_matches_finite_differences() {
        let r = rover();
        let pose = PlanarPose::new(3.0, -2.0, 0.7);
        for u in [
            [0.4, 0.1, -0.2, 0.15, -0.3, 0.25],
            [1.0, -0.5, 0.6, -0.3, 0.5, -0.1],
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ] {
            let (_, jac) = r.wheel_centres_jacobian(&pose, &u);
            for k in 0..6 {
                let h = 1e-6;
                let (mut up, mut dn) = (u, u);
                up[k] += h;
                dn[k] -= h;
                let (a, b) = (r.wheel_centres(&pose, &up), r.wheel_centres(&pose, &dn));
                for i in 0..6 {
                    for c in 0..3 {
                        let fd = (a[i][c] - b[i][c]) / (2.0 * h);
                        assert!(
                            (fd - jac[i][c][k]).abs() < 1e-7,
                            "wheel {i} coord {c} var {k}: fd {fd} vs {}",
                            jac[i][c][k]
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn sign_conventions() {
        let r = rover();
        let pose = PlanarPose::new(0.0, 0.0, 0.0);
        // Positive pitch lowers the nose; positive roll raises the left.
        let w = r.wheel_centres(&pose, &[0.0, 0.0, 0.1, 0.0, 0.0, 0.0]);
        assert!(w[0][2] < w[2][2]);
        let w = r.wheel_centres(&pose, &[0.0, 0.1, 0.0, 0.0, 0.0, 0.0]);
        assert!(w[1][2] > w[4][2]);
    }

    #[test]
    fn judge_orders_criteria() {
        let l = SafetyLimits::default();
        let ok = SafetyQuantities {
            tilt: 0.1,
            delta: 0.05,
            bogie: 0.1,
            clearance: 0.3,
            wheel_drop: 0.1,
        };
        assert!(l.judge(&ok).safe);
        let v = l.judge(&SafetyQuantities { tilt: 0.6, ..ok });
        assert_eq!(v.reason, Some(UnsafeReason::Tilt));
        let v = l.judge(&SafetyQuantities {
            clearance: 0.0,
            ..ok
        });
        assert_eq!(v.reason, Some(UnsafeReason::Clearance));
    }
}
