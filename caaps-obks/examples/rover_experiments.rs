//! Run the placement and traversal experiments and write their tables and
//! figures (what `caaps rover placement|traverse` will call).
//!
//! ```text
//! cargo run --release -p caaps-obks --example rover_experiments -- OUT_DIR [maps_per_cfa]
//! ```

use caaps_obks::experiments::{
    PlacementConfig, TraverseConfig, run_placement, run_traverse, write_placement, write_traverse,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = std::path::PathBuf::from(args.next().unwrap_or_else(|| "rover_out".into()));
    let maps: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(2);
    let mut report = |p: caaps_obks::experiments::Progress| {
        eprint!("\r{} {}/{}   ", p.stage, p.done, p.total);
    };
    let t0 = std::time::Instant::now();
    let placement = run_placement(
        &PlacementConfig {
            maps_per_cfa: maps,
            ..PlacementConfig::default()
        },
        &mut report,
    )?;
    eprintln!("placement done in {:.1} s", t0.elapsed().as_secs_f64());
    for f in write_placement(&placement, &out)? {
        println!("wrote {}", f.display());
    }
    let t0 = std::time::Instant::now();
    let traverse = run_traverse(
        &TraverseConfig {
            maps_per_cfa: maps,
            ..TraverseConfig::default()
        },
        &mut report,
    )?;
    eprintln!("traverse done in {:.1} s", t0.elapsed().as_secs_f64());
    for f in write_traverse(&traverse, &out)? {
        println!("wrote {}", f.display());
    }
    Ok(())
}
