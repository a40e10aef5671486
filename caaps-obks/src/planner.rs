//! An ENav-style arc-primitive planner (after Abcouwer et al., arXiv
//! 2011.06022) with the pose checker behind [`SafetyChecker`].
//!
//! Each cycle: enumerate turn-in-place headings x first-arc curvatures x
//! second-arc curvatures (ENav: 14 x 11 x 11 = 1694), rank by cost
//! (`w_length` * length + `w_turn` * |turn| + `w_roughness` * roughness from a
//! coarse map integrated along the path + `w_goal` * straight-line
//! cost-to-go), then check the best-ranked path every `check_spacing` m with
//! the checker, falling to the next until one passes. Drive the first
//! `drive_step` m, replan. Checks of a shared first arc are memoised per
//! cycle, and the checker's warm start follows each path.

use std::collections::HashMap;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::ace::{Ace, AceMaps};
use crate::config::{PlannerConfig, RoverConfig};
use crate::error::{ObksError, Result};
use crate::obks::{Obks, Vec6};
use crate::rover::{PlanarPose, Verdict};
use crate::terrain::{HeightMap, Terrain};

/// A pose safety checker the planner can use. ACE and OBKS implement it; a
/// third (a learned checker, a selector over the two) plugs in the same way.
pub trait SafetyChecker {
    /// Short name (`"ace"`, `"obks"`).
    fn name(&self) -> &str;
    /// Per-map preprocessing; call whenever the terrain changes.
    fn prepare(&mut self, terrain: &Terrain) -> Result<()>;
    /// A new path starts: drop any warm start.
    fn begin_path(&mut self) {}
    /// Checks since the last `prepare` that took the checker's costlier
    /// path (ACE: poses bounded again over the oriented wheel boxes), which
    /// the cost models price apart. Default 0.
    fn scans(&self) -> usize {
        0
    }
    /// Judge one pose. A footprint off the map is an `Err(OffMap)`; the
    /// planner counts it as unsafe.
    fn check(&mut self, terrain: &Terrain, pose: &PlanarPose) -> Result<Verdict>;
}

/// ACE behind [`SafetyChecker`].
#[derive(Clone, Debug)]
pub struct AceChecker {
    ace: Ace,
    maps: Option<AceMaps>,
    scans: usize,
}

impl AceChecker {
    /// Build from a rover config.
    pub fn new(cfg: &RoverConfig) -> Result<Self> {
        Ok(Self {
            ace: Ace::new(cfg)?,
            maps: None,
            scans: 0,
        })
    }
    /// The inner ACE.
    pub fn ace(&self) -> &Ace {
        &self.ace
    }

    /// Prepare the per-map filters of `terrain` if no map is prepared.
    fn ensure_prepared(&mut self, terrain: &Terrain) -> Result<()> {
        if self.maps.is_none() {
            self.prepare(terrain)?;
        }
        Ok(())
    }

    /// ACE's first stage alone ([`Ace::check_square`]); not counted in
    /// [`SafetyChecker::scans`].
    pub fn check_square(&mut self, terrain: &Terrain, pose: &PlanarPose) -> Result<Verdict> {
        self.ensure_prepared(terrain)?;
        let maps = self.maps.as_ref().expect("prepared above");
        Ok(self.ace.check_square(terrain, maps, pose)?.verdict)
    }
}

impl SafetyChecker for AceChecker {
    fn name(&self) -> &str {
        "ace"
    }
    fn prepare(&mut self, terrain: &Terrain) -> Result<()> {
        self.maps = Some(self.ace.prepare(terrain));
        self.scans = 0;
        Ok(())
    }
    fn scans(&self) -> usize {
        self.scans
    }
    fn check(&mut self, terrain: &Terrain, pose: &PlanarPose) -> Result<Verdict> {
        self.ensure_prepared(terrain)?;
        let maps = self.maps.as_ref().expect("prepared above");
        let rep = self.ace.check(terrain, maps, pose)?;
        self.scans += rep.scanned as usize;
        Ok(rep.verdict)
    }
}

/// OBKS behind [`SafetyChecker`], warm-started along a path.
#[derive(Clone, Debug)]
pub struct ObksChecker {
    obks: Obks,
    warm: Option<Vec6>,
}

impl ObksChecker {
    /// Build from a rover config.
    pub fn new(cfg: &RoverConfig) -> Result<Self> {
        Ok(Self {
            obks: Obks::new(cfg)?,
            warm: None,
        })
    }
    /// The inner OBKS.
    pub fn obks(&self) -> &Obks {
        &self.obks
    }
}

impl SafetyChecker for ObksChecker {
    fn name(&self) -> &str {
        "obks"
    }
    fn prepare(&mut self, _terrain: &Terrain) -> Result<()> {
        self.warm = None;
        Ok(())
    }
    fn begin_path(&mut self) {
        self.warm = None;
    }
    fn check(&mut self, terrain: &Terrain, pose: &PlanarPose) -> Result<Verdict> {
        let rep = self.obks.check(terrain, pose, self.warm)?;
        self.warm = rep.settled.converged.then_some(rep.settled.u);
        Ok(rep.verdict)
    }
}

/// The cascade behind [`SafetyChecker`]: ACE's square-box stage
/// ([`Ace::check_square`]) first, and OBKS (warm-started along the path)
/// on every pose that stage does not call safe, or whose ACE footprint
/// leaves the map. A pose the first stage calls safe is OBKS-safe (ACE is
/// sound), so the cascade judges as OBKS does and costs an ACE check where
/// ACE is sure. Why not ACE's oriented-box stage before OBKS: it costs
/// about 0.8 of an OBKS check (`MEASURED_ACE_SCAN_US`), so running it
/// first only pays where it settles most of the poses the square boxes
/// reject, which it does not on the ground where the cascade matters.
/// [`SafetyChecker::scans`] counts the poses handed to OBKS.
#[derive(Clone, Debug)]
pub struct AceObksChecker {
    ace: AceChecker,
    obks: ObksChecker,
    fallbacks: usize,
}

impl AceObksChecker {
    /// Build from a rover config.
    pub fn new(cfg: &RoverConfig) -> Result<Self> {
        Ok(Self {
            ace: AceChecker::new(cfg)?,
            obks: ObksChecker::new(cfg)?,
            fallbacks: 0,
        })
    }
}

impl SafetyChecker for AceObksChecker {
    fn name(&self) -> &str {
        "ace_obks"
    }
    fn prepare(&mut self, terrain: &Terrain) -> Result<()> {
        self.ace.prepare(terrain)?;
        self.obks.prepare(terrain)?;
        self.fallbacks = 0;
        Ok(())
    }
    fn begin_path(&mut self) {
        self.obks.begin_path();
    }
    fn scans(&self) -> usize {
        self.fallbacks
    }
    fn check(&mut self, terrain: &Terrain, pose: &PlanarPose) -> Result<Verdict> {
        match self.ace.check_square(terrain, pose) {
            Ok(v) if v.safe => return Ok(v),
            Ok(_) | Err(ObksError::OffMap { .. }) => {}
            Err(e) => return Err(e),
        }
        self.fallbacks += 1;
        self.obks.check(terrain, pose)
    }
}

/// Arc end pose from `p` with curvature `k` over length `s`.
pub fn arc(p: &PlanarPose, k: f64, s: f64) -> PlanarPose {
    if k.abs() < 1e-9 {
        PlanarPose::new(p.x + s * p.yaw.cos(), p.y + s * p.yaw.sin(), p.yaw)
    } else {
        let th = p.yaw + k * s;
        PlanarPose::new(
            p.x + (th.sin() - p.yaw.sin()) / k,
            p.y - (th.cos() - p.yaw.cos()) / k,
            th,
        )
    }
}

fn linspace(n: usize, a: f64) -> Vec<f64> {
    if n == 1 {
        return vec![0.0];
    }
    (0..n)
        .map(|i| -a + 2.0 * a * i as f64 / (n - 1) as f64)
        .collect()
}

/// Coarse roughness map: height range of the raw terrain per cell.
#[derive(Clone, Debug)]
pub struct CostMap {
    cell: f64,
    nx: usize,
    ny: usize,
    rough: Vec<f64>,
}

impl CostMap {
    /// Build from a terrain with cells of `cell` m.
    pub fn new(terrain: &Terrain, cell: f64) -> Self {
        let raw: &HeightMap = terrain.raw();
        let per = ((cell / raw.resolution()).round() as usize).max(1);
        let nx = raw.nx().div_ceil(per);
        let ny = raw.ny().div_ceil(per);
        let mut rough = vec![0.0; nx * ny];
        for cy in 0..ny {
            for cx in 0..nx {
                let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
                for j in cy * per..((cy + 1) * per).min(raw.ny()) {
                    for i in cx * per..((cx + 1) * per).min(raw.nx()) {
                        let h = raw.get(i, j);
                        lo = lo.min(h);
                        hi = hi.max(h);
                    }
                }
                rough[cy * nx + cx] = hi - lo;
            }
        }
        Self {
            cell: per as f64 * raw.resolution(),
            nx,
            ny,
            rough,
        }
    }

    /// Roughness at `(x, y)`; `None` off the map.
    pub fn at(&self, x: f64, y: f64) -> Option<f64> {
        if x < 0.0 || y < 0.0 {
            return None;
        }
        let (i, j) = ((x / self.cell) as usize, (y / self.cell) as usize);
        (i < self.nx && j < self.ny).then(|| self.rough[j * self.nx + i])
    }
}

#[derive(Clone, Debug)]
struct Candidate {
    heading: usize,
    c1: usize,
    cost: f64,
    samples: Vec<PlanarPose>,
}

/// One planning cycle's record.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CycleRecord {
    /// Pose at the start of the cycle.
    pub pose: PlanarPose,
    /// Wall time of the cycle's planning (s).
    pub time_s: f64,
    /// Candidates whose check was started.
    pub candidates_checked: usize,
    /// Pose checks run (after memoisation).
    pub pose_checks: usize,
    /// Of them, checks that took the checker's costlier path
    /// ([`SafetyChecker::scans`] over the cycle).
    #[serde(default)]
    pub scans: usize,
    /// A path passed.
    pub found: bool,
}

/// How a traversal ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TraverseEnd {
    /// Within the goal tolerance.
    Reached,
    /// No candidate passed.
    NoPath,
    /// Drove more than `max_driven`.
    TooFar,
    /// More than `max_cycles` cycles.
    TooManyCycles,
}

/// A traversal's outcome.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TraverseOutcome {
    /// Checker name.
    pub checker: String,
    /// Reached the goal.
    pub success: bool,
    /// Why it ended.
    pub end: TraverseEnd,
    /// Driven length (m).
    pub driven: f64,
    /// Straight-line start-goal distance (m).
    pub straight_line: f64,
    /// Driven length over the straight-line distance from the start to the
    /// final pose (meaningful when `success`).
    pub inefficiency: f64,
    /// Total planning time of the cycles (s, measured wall time).
    pub planning_time_s: f64,
    /// Checks that took the checker's costlier path
    /// ([`SafetyChecker::scans`]).
    pub scans: usize,
    /// Wall time of the checker's per-map preparation (s; ACE's filters,
    /// nothing for OBKS).
    pub prepare_time_s: f64,
    /// Wall time of building the coarse cost map (s).
    pub cost_map_time_s: f64,
    /// Per-cycle records.
    pub cycles: Vec<CycleRecord>,
    /// Driven poses, start first.
    pub path: Vec<PlanarPose>,
}

impl TraverseOutcome {
    /// Mean planning time per cycle (s).
    pub fn mean_cycle_time_s(&self) -> f64 {
        if self.cycles.is_empty() {
            0.0
        } else {
            self.planning_time_s / self.cycles.len() as f64
        }
    }
}

/// The planner.
#[derive(Clone, Debug)]
pub struct Planner {
    cfg: PlannerConfig,
    headings: Vec<f64>,
    curvatures: Vec<f64>,
    local: Vec<(usize, usize, f64, Vec<PlanarPose>)>,
}

impl Planner {
    /// Build from a validated config.
    pub fn new(cfg: &PlannerConfig) -> Result<Self> {
        cfg.validate()?;
        let mut p = Self {
            headings: linspace(cfg.headings, cfg.max_turn_deg.to_radians()),
            curvatures: linspace(cfg.curvatures, cfg.max_curvature),
            cfg: cfg.clone(),
            local: Vec::new(),
        };
        p.local = p.local_paths();
        Ok(p)
    }

    /// The config.
    pub fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    /// Candidate count per cycle.
    pub fn candidate_count(&self) -> usize {
        self.headings.len() * self.curvatures.len() * self.curvatures.len()
    }

    fn samples_per_arc(&self) -> usize {
        (self.cfg.arc_length / self.cfg.check_spacing)
            .round()
            .max(1.0) as usize
    }

    /// Candidate paths in the rover's frame (start at the origin, heading
    /// 0), computed once: each cycle only transforms them.
    fn local_paths(&self) -> Vec<(usize, usize, f64, Vec<PlanarPose>)> {
        let n = self.samples_per_arc();
        let ds = self.cfg.arc_length / n as f64;
        let mut out = Vec::with_capacity(self.candidate_count());
        for (h, &turn) in self.headings.iter().enumerate() {
            let start = PlanarPose::new(0.0, 0.0, turn);
            for (a, &k1) in self.curvatures.iter().enumerate() {
                let mid = arc(&start, k1, self.cfg.arc_length);
                for &k2 in &self.curvatures {
                    let mut samples = Vec::with_capacity(2 * n + 1);
                    samples.push(start);
                    for i in 1..=2 * n {
                        samples.push(if i <= n {
                            arc(&start, k1, i as f64 * ds)
                        } else {
                            arc(&mid, k2, (i - n) as f64 * ds)
                        });
                    }
                    out.push((h, a, turn, samples));
                }
            }
        }
        out
    }

    fn candidates(&self, pose: &PlanarPose, goal: [f64; 2], costs: &CostMap) -> Vec<Candidate> {
        let ds = self.cfg.arc_length / self.samples_per_arc() as f64;
        let (s, c) = pose.yaw.sin_cos();
        let mut out = Vec::with_capacity(self.local.len());
        for (h, a, turn, local) in &self.local {
            let mut samples = Vec::with_capacity(local.len());
            let mut rough = 0.0;
            let mut off = false;
            let mut reached = false;
            for (i, l) in local.iter().enumerate() {
                let p = PlanarPose::new(
                    pose.x + c * l.x - s * l.y,
                    pose.y + s * l.x + c * l.y,
                    pose.yaw + l.yaw,
                );
                if i > 0 {
                    match costs.at(p.x, p.y) {
                        Some(r) => rough += r * ds,
                        None => {
                            off = true;
                            break;
                        }
                    }
                }
                samples.push(p);
                if i > 0 && (p.x - goal[0]).hypot(p.y - goal[1]) <= self.cfg.goal_tolerance {
                    reached = true;
                    break;
                }
            }
            if off {
                continue;
            }
            let end = samples.last().expect("non-empty");
            let length = (samples.len() - 1) as f64 * ds;
            let to_go = if reached {
                0.0
            } else {
                (end.x - goal[0]).hypot(end.y - goal[1])
            };
            // A path that reaches the goal outranks every one that does not.
            let cost = self.cfg.w_length * length
                + self.cfg.w_turn * turn.abs()
                + self.cfg.w_roughness * rough
                + self.cfg.w_goal * to_go
                - if reached { 1e3 } else { 0.0 };
            out.push(Candidate {
                heading: *h,
                c1: *a,
                cost,
                samples,
            });
        }
        out.sort_by(|x, y| x.cost.total_cmp(&y.cost));
        out
    }

    /// One planning cycle: the first-ranked candidate that passes, as its
    /// checked poses, plus the cycle record.
    pub fn plan_once(
        &self,
        terrain: &Terrain,
        costs: &CostMap,
        checker: &mut dyn SafetyChecker,
        pose: &PlanarPose,
        goal: [f64; 2],
    ) -> Result<(Option<Vec<PlanarPose>>, CycleRecord)> {
        let t0 = Instant::now();
        let scans0 = checker.scans();
        let n = self.samples_per_arc();
        let cands = self.candidates(pose, goal, costs);
        // Memo of shared prefixes: (heading, c1, sample index) for samples on
        // the first arc (index <= n).
        let mut memo: HashMap<(usize, usize, usize), bool> = HashMap::new();
        let mut checks = 0;
        let mut tried = 0;
        let mut found = None;
        for c in &cands {
            if self.cfg.max_candidates > 0 && tried >= self.cfg.max_candidates {
                break;
            }
            tried += 1;
            checker.begin_path();
            let mut ok = true;
            for (i, p) in c.samples.iter().enumerate() {
                // The turn-in-place pose is shared by every arc of a heading.
                let key = (c.heading, if i == 0 { usize::MAX } else { c.c1 }, i);
                let shared = i <= n;
                let safe = match shared.then(|| memo.get(&key).copied()).flatten() {
                    Some(v) => v,
                    None => {
                        checks += 1;
                        let v = match checker.check(terrain, p) {
                            Ok(v) => v.safe,
                            Err(ObksError::OffMap { .. }) => false,
                            Err(e) => return Err(e),
                        };
                        if shared {
                            memo.insert(key, v);
                        }
                        v
                    }
                };
                if !safe {
                    ok = false;
                    break;
                }
            }
            if ok {
                found = Some(c.samples.clone());
                break;
            }
        }
        let rec = CycleRecord {
            pose: *pose,
            time_s: t0.elapsed().as_secs_f64(),
            candidates_checked: tried,
            pose_checks: checks,
            scans: checker.scans() - scans0,
            found: found.is_some(),
        };
        Ok((found, rec))
    }

    /// Drive from `start` to `goal`: plan, drive `drive_step`, replan.
    pub fn traverse(
        &self,
        terrain: &Terrain,
        checker: &mut dyn SafetyChecker,
        start: PlanarPose,
        goal: [f64; 2],
    ) -> Result<TraverseOutcome> {
        let t0 = Instant::now();
        checker.prepare(terrain)?;
        let t1 = Instant::now();
        let costs = CostMap::new(terrain, self.cfg.cost_cell);
        let (prepare_time_s, cost_map_time_s) =
            ((t1 - t0).as_secs_f64(), t1.elapsed().as_secs_f64());
        let straight = (goal[0] - start.x).hypot(goal[1] - start.y);
        let mut pose = start;
        let mut driven = 0.0;
        let mut cycles = Vec::new();
        let mut path = vec![start];
        let mut time = 0.0;
        let end = loop {
            if (pose.x - goal[0]).hypot(pose.y - goal[1]) <= self.cfg.goal_tolerance {
                break TraverseEnd::Reached;
            }
            if cycles.len() >= self.cfg.max_cycles {
                break TraverseEnd::TooManyCycles;
            }
            if driven > self.cfg.max_driven {
                break TraverseEnd::TooFar;
            }
            let (found, rec) = self.plan_once(terrain, &costs, checker, &pose, goal)?;
            time += rec.time_s;
            cycles.push(rec);
            let Some(samples) = found else {
                break TraverseEnd::NoPath;
            };
            // Drive along the samples up to drive_step (or the goal).
            let mut d = 0.0;
            let mut prev = samples[0];
            for p in samples.iter().skip(1) {
                let seg = (p.x - prev.x).hypot(p.y - prev.y);
                d += seg;
                prev = *p;
                path.push(*p);
                if d >= self.cfg.drive_step - 1e-9
                    || (p.x - goal[0]).hypot(p.y - goal[1]) <= self.cfg.goal_tolerance
                {
                    break;
                }
            }
            driven += d;
            pose = prev;
        };
        let success = end == TraverseEnd::Reached;
        Ok(TraverseOutcome {
            checker: checker.name().to_string(),
            success,
            end,
            driven,
            straight_line: straight,
            // Against the straight line to where the run stopped (the goal
            // tolerance ends runs short of the goal itself).
            inefficiency: {
                let d = (pose.x - start.x).hypot(pose.y - start.y);
                if d > 0.0 { driven / d } else { 1.0 }
            },
            planning_time_s: time,
            scans: checker.scans(),
            prepare_time_s,
            cost_map_time_s,
            cycles,
            path,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arcs_have_the_right_length_and_heading() {
        let p = PlanarPose::new(1.0, 2.0, 0.3);
        let q = arc(&p, 0.5, 2.0 * std::f64::consts::PI);
        assert!((q.yaw - (0.3 + std::f64::consts::PI)).abs() < 1e-12);
        // Half circle of radius 2: chord 4.
        assert!(((q.x - p.x).hypot(q.y - p.y) - 4.0).abs() < 1e-9);
        let s = arc(&p, 0.0, 2.0);
        assert!((s.x - (1.0 + 2.0 * 0.3f64.cos())).abs() < 1e-12);
    }

    #[test]
    fn flat_map_traverse_is_straight() {
        let raw = HeightMap::flat(241, 121, 0.05, 0.0).unwrap();
        let t = Terrain::from_height_map(raw, 0.2).unwrap();
        let cfg = PlannerConfig {
            headings: 3,
            curvatures: 3,
            goal_distance: 6.0,
            ..PlannerConfig::default()
        };
        let p = Planner::new(&cfg).unwrap();
        for mut checker in [
            Box::new(AceChecker::new(&RoverConfig::default()).unwrap()) as Box<dyn SafetyChecker>,
            Box::new(ObksChecker::new(&RoverConfig::default()).unwrap()),
        ] {
            let out = p
                .traverse(
                    &t,
                    checker.as_mut(),
                    PlanarPose::new(3.0, 3.0, 0.0),
                    [9.0, 3.0],
                )
                .unwrap();
            assert!(out.success, "{:?}", out.end);
            assert!(out.inefficiency < 1.05, "{}", out.inefficiency);
        }
    }
}
