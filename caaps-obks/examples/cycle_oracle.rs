//! What choosing the checker per planning cycle could add to choosing it
//! per map, between OBKS and the ACE>OBKS cascade, under the flight cost
//! model, on the selector experiment's held-out maps.
//!
//! The two checkers judge a pose alike (the cascade calls safe exactly what
//! OBKS does, up to the rare pose OBKS cannot settle), so they drive the
//! same path, cycle for cycle, and a switch between them at a cycle
//! boundary changes only what the cycle costs. The per-cycle oracle is an
//! estimate on the cascade's own traversal: each cycle priced as the
//! cheaper of its ACE-first checks (an ACE check per pose plus an OBKS
//! check per pose handed on) and an OBKS check per pose, ACE's filters paid
//! once if any cycle takes the cascade. Each map is driven by both
//! checkers; the per-map oracle is the faster one that reaches the goal
//! whenever the other does (the select experiment's oracle over the pair).
//!
//! ```text
//! cargo run --release -p caaps-obks --example cycle_oracle -- [SELECT_CONFIG]
//! ```

use caaps_obks::config::{CheckerKind, CostModelKind, StudyConfig};
use caaps_obks::experiments::{select_terrain, test_map_seed};
use caaps_obks::planner::{AceObksChecker, ObksChecker, Planner, TraverseOutcome};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args().nth(1).map(std::path::PathBuf::from);
    let cfg = StudyConfig::load(path.as_deref())?.select;
    cfg.validate()?;
    let planner = Planner::new(&cfg.planner)?;
    let costs = cfg.planner.costs.model(CostModelKind::Flight);
    let price = |kind: CheckerKind, out: &TraverseOutcome| {
        let checks = out.cycles.iter().map(|c| c.pose_checks).sum();
        costs.time_s(kind, out.cycles.len(), checks, out.scans)
    };
    println!(
        "| CFA % | always OBKS (s) | always ACE>OBKS | per-map oracle | per-cycle oracle (estimate) | cycles to the cascade |"
    );
    println!("|---:|---:|---:|---:|---:|---:|");
    let mut total = [0.0f64; 4];
    let mut differ = 0;
    for (ci, &cfa) in cfg.test_cfas.iter().enumerate() {
        let mut level = [0.0f64; 4];
        let (mut to_cascade, mut cycles) = (0usize, 0usize);
        for m in 0..cfg.test_maps_per_cfa {
            let (terrain, start, goal) = select_terrain(&cfg, cfa, test_map_seed(&cfg, ci, m))?;
            let obks =
                planner.traverse(&terrain, &mut ObksChecker::new(&cfg.rover)?, start, goal)?;
            let cascade =
                planner.traverse(&terrain, &mut AceObksChecker::new(&cfg.rover)?, start, goal)?;
            let (t_obks, t_cascade) = (
                price(CheckerKind::Obks, &obks),
                price(CheckerKind::AceObks, &cascade),
            );
            differ += (obks.success != cascade.success || obks.cycles.len() != cascade.cycles.len())
                as usize;
            let per_map = if cascade.success >= obks.success {
                t_obks.min(t_cascade)
            } else {
                t_obks
            };
            let per_cycle = if cascade.success >= obks.success {
                let mut t =
                    1e-6 * (costs.cost_map_us + cascade.cycles.len() as f64 * costs.cycle_us);
                let mut any = false;
                for c in &cascade.cycles {
                    let ace_first = c.pose_checks as f64 * costs.ace_check_us
                        + c.scans as f64 * costs.obks_check_us;
                    let obks_only = c.pose_checks as f64 * costs.obks_check_us;
                    any |= ace_first < obks_only;
                    to_cascade += (ace_first < obks_only) as usize;
                    t += 1e-6 * ace_first.min(obks_only);
                }
                cycles += cascade.cycles.len();
                if any {
                    t += 1e-6 * costs.ace_prepare_us;
                }
                t.min(per_map)
            } else {
                per_map
            };
            for (l, t) in level
                .iter_mut()
                .zip([t_obks, t_cascade, per_map, per_cycle])
            {
                *l += t / cfg.test_maps_per_cfa as f64;
            }
        }
        println!(
            "| {:.0} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} |",
            100.0 * cfa,
            level[0],
            level[1],
            level[2],
            level[3],
            to_cascade as f64 / cycles.max(1) as f64
        );
        for (t, l) in total.iter_mut().zip(level) {
            *t += l / cfg.test_cfas.len() as f64;
        }
    }
    let rel = |t: f64| 100.0 * (t / total[0] - 1.0);
    println!(
        "| all | {:.2} | {:.2} ({:+.1} %) | {:.2} ({:+.1} %) | {:.2} ({:+.1} %) | |",
        total[0],
        total[1],
        rel(total[1]),
        total[2],
        rel(total[2]),
        total[3],
        rel(total[3])
    );
    println!("maps where the two checkers' traversals differ in outcome or cycle count: {differ}");
    Ok(())
}
