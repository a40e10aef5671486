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
use caaps::experiment::{ExperimentConfig, ExperimentError, Study, StudyEvent, StudyObserver};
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
    /// The model zoo: list the sets under FOLDER (default `models`) with
    /// their manifests' numbers, checking every file's sha256; or `zoo add
    /// STUDY DEST`, ship an evaluated study's models as sets.
    Zoo {
        /// `add`: ship a study's models.
        #[command(subcommand)]
        action: Option<ZooAction>,
        /// A zoo folder, or one set's folder, to list.
        folder: Option<PathBuf>,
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

/// What `caaps zoo` does besides listing.
#[derive(Subcommand)]
enum ZooAction {
    /// Ship an evaluated study's single policies and selectors as zoo sets
    /// (one per training seed), with manifests written from the files and
    /// from evaluation.json.
    Add {
        /// The study's folder (`runs/NAME`).
        study: PathBuf,
        /// Where the set goes (`models/NAME`); must not hold a set yet.
        dest: PathBuf,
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

/// Prints a study's events, one line each (stdout; the folder's lock taken
/// over and torn files set aside on stderr), and draws the trainers'
/// progress bars unless `--quiet`.
struct Printer {
    progress: bool,
}

impl StudyObserver for Printer {
    fn event(&mut self, event: &StudyEvent<'_>) {
        use StudyEvent as E;
        match event {
            E::LockTakenOver { lock, holder } => eprintln!(
                "[lock] {}: the run that held it ({holder}) is gone; taking it over",
                lock.display()
            ),
            E::SetAside {
                file,
                reason,
                moved_to,
            } => eprintln!(
                "caaps: {} is corrupt ({reason}); moved to {}, its stage is redone",
                file.display(),
                moved_to.display()
            ),
            E::SeedStarted { seed, dir } => {
                println!("[seeds] training seed {seed}: {}", dir.display())
            }
            E::ZooSeeded {
                set,
                copied,
                shipped,
            } => println!(
                "[zoo] {}: {shipped} files match the manifest, {copied} copied in",
                set.display()
            ),
            E::PolicyFilesChecked { count } => {
                println!("[policies] {count} given model files checked")
            }
            E::Distilled {
                name,
                teacher,
                states,
                final_mse,
            } => println!(
                "[policies] {name}: DAgger from {teacher} ({states} states, final MSE {final_mse:.5})"
            ),
            E::FineTuned { name, frames, kept } => println!(
                "[policies] {name} fine-tuned by PPO for {frames} frames{}",
                kept.map_or(String::new(), |(update, ret)| format!(
                    " (kept update {update}, evaluation return {ret:.1})"
                ))
            ),
            E::PoliciesDone {
                trained,
                reused,
                seconds,
                dir,
            } => println!(
                "[policies] {trained} trained, {reused} already there ({seconds:.1} s) in {}",
                dir.display()
            ),
            E::SelectorReused { kind, w, path } => println!(
                "{} already trained: {}",
                selector_label(kind, *w),
                path.display()
            ),
            E::SelectorTrained {
                kind,
                w,
                trainer,
                seconds,
                path,
            } => println!(
                "{} trained with {trainer} in {seconds:.1} s: {}",
                selector_label(kind, *w),
                path.display()
            ),
            E::EvaluationReused { path } => {
                println!("[evaluate] already done: {}", path.display())
            }
            E::SinglePolicyEvaluated(b) => println!(
                "[evaluate] {:<18} test return {:9.2} ± {:7.2} (validation {:9.2})  {:6} FLOPs/step  {:7.1} ns/step",
                b.name,
                b.report.task_return.mean,
                b.report.task_return.ci95,
                b.validation.task_return.mean,
                b.flops,
                b.ns_per_step
            ),
            E::MetaPolicyEvaluated { eval: c, budget } => {
                let label = if *budget { "budget" } else { "w" };
                println!(
                    "[evaluate] CAAPS {label}={:<6} test return {:9.2} ± {:7.2} (validation {:9.2})  {:8.1} FLOPs/step (+{:.0} selector)  {:7.1} ns/step  usage {:?}",
                    c.w,
                    c.report.task_return.mean,
                    c.report.task_return.ci95,
                    c.validation.task_return.mean,
                    c.report.policy_flops_per_step,
                    c.report.selector_flops_per_step,
                    c.ns_per_step,
                    c.report
                        .usage
                        .iter()
                        .map(|u| (u * 1000.0).round() / 1000.0)
                        .collect::<Vec<_>>()
                );
            }
            E::EvaluationDone { seconds, path } => {
                println!("[evaluate] done in {seconds:.1} s: {}", path.display())
            }
            E::ReportWritten { path } => println!("[report] {}", path.display()),
            E::StudyFinished {
                name,
                seconds,
                report,
            } => println!("study {name} done in {seconds:.1} s: {}", report.display()),
            _ => {}
        }
    }

    fn progress_bars(&self) -> bool {
        self.progress
    }
}

/// How a selector's lines start: `[selector w=2]`, `[cascade w=2]`,
/// `[budget selector]`.
fn selector_label(kind: &str, w: f64) -> String {
    match kind {
        "cascade" => format!("[cascade w={w}]"),
        "budget" => "[budget selector]".into(),
        _ => format!("[selector w={w}]"),
    }
}

/// The study of `args`, opened (its folder claimed and checked), with the
/// printer of its events.
fn study(args: &StudyArgs) -> Result<(Study, Printer)> {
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
    let mut printer = Printer {
        progress: !args.quiet,
    };
    s.open(&mut printer)?;
    Ok((s, printer))
}

/// `caaps zoo`: every set under `folder`, with its files' numbers and
/// sha256 checks; fails if any file does not match its manifest.
fn zoo(folder: &std::path::Path) -> Result<()> {
    use caaps::experiment::zoo::ZooSet;
    let sets = ZooSet::find(folder)?;
    if sets.is_empty() {
        anyhow::bail!(
            "{}: no model zoo set (a folder with a MANIFEST.toml) under it",
            folder.display()
        );
    }
    let mut bad = 0;
    for set in &sets {
        print!("{}", set.describe());
        if set.verify().is_err() {
            bad += 1;
        }
    }
    if bad > 0 {
        anyhow::bail!(
            "{bad} of {} sets have files that do not match their manifest",
            sets.len()
        );
    }
    println!("{} sets, every file as its manifest says", sets.len());
    Ok(())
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
        let env = match (spec.make)() {
            Ok(env) => env,
            Err(e) => {
                println!("{:<26} cannot be built here: {e}", spec.id);
                continue;
            }
        };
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
    if let Some(t) = &i.meta.trained_with {
        let fields = [
            ("trainer", t.trainer.clone()),
            ("env", t.env_id.clone()),
            ("seed", t.seed.map(|s| s.to_string())),
            ("teacher", t.teacher.clone()),
            (
                "settings",
                (!t.settings.is_null()).then(|| t.settings.to_string()),
            ),
        ];
        println!("trained with:");
        for (k, v) in fields {
            if let Some(v) = v {
                println!("  {k}: {v}");
            }
        }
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
        Err(e) => match caaps::core::stop::requested().or_else(|| {
            e.downcast_ref::<ExperimentError>()
                .and_then(ExperimentError::interrupted)
        }) {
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
        Some(Command::Zoo {
            action: Some(ZooAction::Add { study, dest }),
            ..
        }) => {
            for set in caaps::experiment::zoo::ship(&study, &dest)? {
                print!("{}", set.describe());
            }
            Ok(())
        }
        Some(Command::Zoo {
            action: None,
            folder,
        }) => zoo(folder.as_deref().unwrap_or("models".as_ref())),
        Some(Command::Run(a)) => {
            let (s, mut p) = study(&a)?;
            Ok(s.run(&mut p)?)
        }
        Some(Command::TrainPolicies(a)) => {
            let (s, mut p) = study(&a)?;
            s.train_policies(&mut p)?;
            Ok(())
        }
        Some(Command::TrainSelector(a)) => {
            let (s, mut p) = study(&a)?;
            Ok(s.train_selectors(&mut p)?)
        }
        Some(Command::Evaluate(a)) => {
            let (s, mut p) = study(&a)?;
            s.evaluate(&mut p)?;
            Ok(())
        }
        Some(Command::Report(a)) => {
            let (s, mut p) = study(&a)?;
            Ok(s.report(&mut p)?)
        }
        Some(Command::Rover {
            experiment,
            config,
            out,
        }) => rover(&experiment, config.as_deref(), &out),
        None => {
            println!(
                "caaps: no command given, running the main job (the embedded Pendulum study; `caaps --help` lists the commands)"
            );
            let (s, mut p) = study(&StudyArgs {
                config: None,
                force: false,
                out: None,
                quiet: false,
            })?;
            Ok(s.run(&mut p)?)
        }
    }
}
