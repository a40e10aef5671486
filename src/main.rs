//! The `caaps` command line.
//!
//! ```text
//! caaps                         the main job: the embedded Pendulum study
//! caaps run CONFIG.toml         the whole study (skips stages already done)
//! caaps train-policies CONFIG   stage 1: the candidate policy set
//! caaps train-selector CONFIG   stage 2: one selector per w
//! caaps evaluate CONFIG         stage 3: baselines and meta-policies
//! caaps report CONFIG           stage 4: report.md, report.json, plots
//! caaps rover EXPERIMENT [CONFIG] the rover study: placement, traverse, select
//! caaps envs                    the environment registry, with spaces
//! caaps info FILE               a model file's architecture, parameters and FLOPs
//! ```

use std::path::PathBuf;

use anyhow::{Context, Result};
use caaps::experiment::{ExperimentConfig, Study};
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "caaps",
    version,
    about = "Context-Aware Adaptive Policy Selection"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// List the registered environments with their spaces and time limits.
    Envs,
    /// The whole study of CONFIG: train (or load) the candidates, train a
    /// selector per w, evaluate, report. Stages already done are skipped.
    Run(StudyArgs),
    /// Stage 1: train (or check) the candidate policy set.
    TrainPolicies(StudyArgs),
    /// Stage 2: train one selector per w.
    TrainSelector(StudyArgs),
    /// Stage 3: evaluate baselines and meta-policies on the same seeds.
    Evaluate(StudyArgs),
    /// Stage 4: write report.md, report.json and the plots.
    Report(StudyArgs),
    /// The rover study (thesis chapter 4): ACE vs OBKS in an arc planner.
    Rover {
        /// `placement` (Fig. 4.1), `traverse` (Fig. 4.2) or `select`
        /// (the learned checker selector, Fig. 4.3).
        experiment: String,
        /// A TOML config (default: the built-in defaults of caaps-obks).
        config: Option<PathBuf>,
        /// Output folder.
        #[arg(long, default_value = "runs/rover")]
        out: PathBuf,
    },
    /// Show a model file's architecture, parameter count and FLOPs.
    Info {
        /// A `.safetensors` policy or selector file.
        file: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

/// Arguments of the study commands.
#[derive(clap::Args)]
struct StudyArgs {
    /// The study's TOML config (default: the embedded Pendulum study,
    /// examples/configs/pendulum.toml).
    config: Option<PathBuf>,
    /// Redo the stage(s) even when their results exist.
    #[arg(long)]
    force: bool,
    /// Write to this folder instead of the config's `out_dir`.
    #[arg(long)]
    out: Option<PathBuf>,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

/// The main job's config, embedded so that `cargo run --release` needs no
/// file.
const DEFAULT_CONFIG: &str = include_str!("../examples/configs/pendulum.toml");

fn study(args: &StudyArgs) -> Result<Study> {
    let mut cfg = match &args.config {
        Some(p) => ExperimentConfig::from_file(p)?,
        None => ExperimentConfig::from_toml(
            DEFAULT_CONFIG,
            "examples/configs/pendulum.toml (embedded)",
        )?,
    };
    if let Some(o) = &args.out {
        cfg.out_dir = Some(o.clone());
    }
    let mut s = Study::new(cfg, args.force)?;
    s.progress = !args.quiet;
    Ok(s)
}

fn rover(experiment: &str, config: Option<&std::path::Path>, out: &std::path::Path) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{elapsed_precise}] {bar:30} {pos}/{len} eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut progress = |p: caaps::obks::experiments::Progress| {
        bar.set_length(p.total as u64);
        bar.set_position(p.done as u64);
        bar.set_message(p.stage.to_string());
    };
    let t = std::time::Instant::now();
    let files =
        caaps::obks::experiments::run_experiment_from_file(experiment, config, out, &mut progress)?;
    bar.finish_and_clear();
    println!(
        "[rover {experiment}] done in {:.1} s",
        t.elapsed().as_secs_f64()
    );
    for f in files {
        println!("  {}", f.display());
    }
    Ok(())
}

fn envs() -> Result<()> {
    let reg = caaps::envs::registry();
    println!(
        "{:<26} {:>6}  {:<40} action space",
        "id", "limit", "observation space"
    );
    for spec in reg.specs() {
        let env = (spec.make)();
        let limit = env
            .max_episode_steps()
            .map(|l| l.to_string())
            .unwrap_or_else(|| "-".into());
        println!(
            "{:<26} {:>6}  {:<40} {}",
            spec.id,
            limit,
            format!("Box({})", env.observation_space().flat_dim()),
            env.action_space()
        );
    }
    Ok(())
}

fn info(file: &std::path::Path, json: bool) -> Result<()> {
    let i =
        caaps::core::model::inspect(file).with_context(|| format!("reading {}", file.display()))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&i)?);
        return Ok(());
    }
    println!("file:        {}", file.display());
    println!("kind:        {:?}", i.kind);
    println!(
        "shape:       {} -> {:?} -> {}",
        i.obs_dim, i.hidden, i.out_dim
    );
    println!("activation:  {}", i.activation);
    println!("head:        {}", i.head);
    println!("normaliser:  {}", i.normalizer);
    println!("parameters:  {}", i.num_params);
    println!("FLOPs/pass:  {}", i.flops);
    if let Some(e) = &i.meta.env_id {
        println!("env:         {e}");
    }
    if let Some(n) = &i.meta.name {
        println!("name:        {n}");
    }
    if let Some(c) = &i.meta.candidates {
        println!("candidates:  {}", c.join(", "));
    }
    for (k, v) in &i.meta.extra {
        println!("{k}: {v}");
    }
    Ok(())
}

/// Ctrl-C (SIGINT) and SIGTERM ask the run to stop: the trainer in
/// progress writes its checkpoint and the command exits with 128 + the
/// signal's number, telling how to resume. A second signal ends the process
/// at once.
fn install_stop_handlers() -> Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;
    let again = Arc::new(AtomicBool::new(false));
    for sig in [SIGINT, SIGTERM] {
        // Registered first, so it sees `again` as the previous signal left it.
        signal_hook::flag::register_conditional_shutdown(sig, 128 + sig, Arc::clone(&again))?;
        signal_hook::flag::register(sig, Arc::clone(&again))?;
        signal_hook::flag::register_usize(sig, caaps::core::stop::flag(), sig as usize)?;
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    // A closed stdout (`caaps run ... | head`) ends the process quietly, as
    // it ends `cat`, instead of a panic in `println!`.
    sigpipe::reset();
    let result = install_stop_handlers().and_then(|()| command(Cli::parse()));
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => match caaps::core::stop::requested() {
            Some(sig) => {
                eprintln!("caaps: {e:#}");
                eprintln!(
                    "caaps: stopped by {}; everything finished so far is kept. Run the same command again to resume.",
                    caaps::core::stop::signal_name(sig)
                );
                std::process::ExitCode::from((128 + sig).min(255) as u8)
            }
            None => {
                eprintln!("Error: {e:?}");
                std::process::ExitCode::FAILURE
            }
        },
    }
}

fn command(cli: Cli) -> Result<()> {
    match cli.command {
        Some(Command::Envs) => envs(),
        Some(Command::Info { file, json }) => info(&file, json),
        Some(Command::Run(a)) => study(&a)?.run(),
        Some(Command::TrainPolicies(a)) => study(&a)?.train_policies().map(|_| ()),
        Some(Command::TrainSelector(a)) => study(&a)?.train_selectors(),
        Some(Command::Evaluate(a)) => study(&a)?.evaluate().map(|_| ()),
        Some(Command::Report(a)) => study(&a)?.report(),
        Some(Command::Rover {
            experiment,
            config,
            out,
        }) => rover(&experiment, config.as_deref(), &out),
        None => {
            println!(
                "caaps: no command given, running the main job (the embedded Pendulum study; `caaps --help` lists the commands)"
            );
            study(&StudyArgs {
                config: None,
                force: false,
                out: None,
                quiet: false,
            })?
            .run()
        }
    }
}
