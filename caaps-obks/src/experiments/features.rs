//! The per-map features every placement and traverse record carries
//! ([`MapFeatures`], [`map_features`]): rock counts and the roughness of the
//! planner's coarse cost map, what a checker selector could learn from.
//! (The selector experiment's own, richer inputs are
//! [`crate::select::SelectorFeatures`].)

use serde::{Deserialize, Serialize};

use crate::planner::CostMap;
use crate::terrain::Terrain;

/// Per-map features a checker selector can learn from.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapFeatures {
    /// CFA the map was generated with.
    pub cfa: f64,
    /// Rocks per 100 m^2.
    pub rocks_per_100m2: f64,
    /// Rocks >= 0.3 m per 100 m^2.
    pub rocks_ge_30cm_per_100m2: f64,
    /// Tallest rock (m).
    pub max_rock_height: f64,
    /// Mean per-cell height range of the coarse cost map (m).
    pub mean_roughness: f64,
    /// 90th percentile of that range (m).
    pub p90_roughness: f64,
    /// Fraction of coarse cells with a range above 0.1 m.
    pub frac_rough_cells: f64,
}

/// Features of a terrain (coarse cells of `cell` m).
pub fn map_features(terrain: &Terrain, cell: f64) -> MapFeatures {
    let raw = terrain.raw();
    let area = raw.width() * raw.height();
    let rocks = terrain.rocks();
    let per100 = |n: usize| 100.0 * n as f64 / area.max(1e-9);
    let cm = CostMap::new(terrain, cell);
    let mut r = Vec::new();
    let mut y = 0.0;
    while y < raw.height() {
        let mut x = 0.0;
        while x < raw.width() {
            if let Some(v) = cm.at(x, y) {
                r.push(v);
            }
            x += cell;
        }
        y += cell;
    }
    r.sort_by(f64::total_cmp);
    let n = r.len().max(1) as f64;
    MapFeatures {
        cfa: terrain.cfa(),
        rocks_per_100m2: per100(rocks.len()),
        rocks_ge_30cm_per_100m2: per100(rocks.iter().filter(|k| k.diameter >= 0.3).count()),
        max_rock_height: rocks.iter().map(|k| k.height).fold(0.0, f64::max),
        mean_roughness: r.iter().sum::<f64>() / n,
        p90_roughness: r
            .get((0.9 * r.len() as f64) as usize)
            .copied()
            .unwrap_or(0.0),
        frac_rough_cells: r.iter().filter(|&&v| v > 0.1).count() as f64 / n,
    }
}
