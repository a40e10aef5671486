//! What `caaps rover placement|traverse|select [CONFIG] --out DIR` does:
//! run one experiment of the rover study from a TOML config (or the
//! defaults) and write its tables, plots and (for `select`) model file.
//!
//! ```text
//! cargo run --release -p caaps-obks --example rover_study -- select OUT_DIR [CONFIG.toml]
//! ```

use caaps_obks::experiments::{Progress, run_experiment_from_file};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let which = args.next().unwrap_or_else(|| "select".into());
    let out = std::path::PathBuf::from(args.next().unwrap_or_else(|| "rover_out".into()));
    let config = args.next().map(std::path::PathBuf::from);
    let t0 = std::time::Instant::now();
    let files = run_experiment_from_file(&which, config.as_deref(), &out, &mut |p: Progress| {
        eprint!("\r{} {}/{}   ", p.stage, p.done, p.total);
    })?;
    eprintln!("\n{which} done in {:.1} s", t0.elapsed().as_secs_f64());
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}
