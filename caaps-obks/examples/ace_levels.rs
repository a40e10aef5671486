//! Prints ACE's attitude levels: each level's roll and pitch bounds and
//! every wheel's body-frame box (what a query scans), for the default
//! rover.
//!
//! ```text
//! cargo run --release -p caaps-obks --example ace_levels
//! ```

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let ace = caaps_obks::ace::Ace::new(&caaps_obks::config::RoverConfig::default())?;
    println!("envelope margin {:.3} m", ace.margin());
    for (roll, pitch, boxes) in ace.level_boxes() {
        println!(
            "level |roll| <= {:.1} deg, |pitch| <= {:.1} deg",
            roll.to_degrees(),
            pitch.to_degrees()
        );
        for (i, b) in boxes.iter().enumerate() {
            println!(
                "  wheel {i}: x [{:+.3}, {:+.3}] ({:.3} m), y [{:+.3}, {:+.3}] ({:.3} m)",
                b[0],
                b[1],
                b[1] - b[0],
                b[2],
                b[3],
                b[3] - b[2]
            );
        }
    }
    Ok(())
}
